"""Real-time factor of the press-brake bending cycle in lockstep.

Runs ``cosim run pressbrake`` (two hydraulic axis drives on the virtual bus, 1 kHz SYNC, the
axis controllers at 8 kHz in C inside the plant FMU, the CNC bending cycle) with and without
the Rerun recording and prints the real-time factor of each, measured in one run.

    .venv/bin/python benchmarks/bench_pressbrake.py
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.machines import run_commissioning
from cosim.scenario import load_scenario


def main() -> None:
    warnings.simplefilter("ignore")
    out = Path(tempfile.mkdtemp(prefix="bench-pressbrake-"))
    try:
        for label, sets in (
            ("every observer of cosim run", []),
            ("no Rerun recording, no report", ["output.rerun=false", "output.report=false"]),
        ):
            res = run_commissioning(load_scenario("pressbrake", sets), out / str(len(sets)),
                                    progress=False)
            s = res.summary
            print(f"bending cycle, {label:<32} simulated {s['simulated_time_s']:5.2f} s, "
                  f"real-time factor {s['realtime_factor']:5.1f}")
    finally:
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
