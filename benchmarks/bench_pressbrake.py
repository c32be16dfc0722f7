"""Real-time factor of the press-brake bending cycle in lockstep.

Printed, measured in one run:

* the two hydraulic axis drives in CSP holding the ram (1 kHz SYNC, the axis controllers at
  8 kHz in C inside the plant FMU): the plant alone (the same FMU stepped with the commands
  held), a bare fmpy loop making the same FMU calls, then the stack without observers
  (nothing on the bus), with every observer but Rerun, and with every observer of ``cosim
  run``;
* ``cosim run pressbrake`` (the bending cycle and the plant-level FRF) with and without the
  Rerun recording.

    .venv/bin/python benchmarks/bench_pressbrake.py
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_common import STACK_ROWS, bare_fmpy_s, plant_alone_s, print_rows, stack_s

from cosim.commissioning.pressbrake import bring_up, drive_scenario
from cosim.commissioning.session import CommissioningSession
from cosim.machines import run_commissioning
from cosim.scenario import load_scenario

SECONDS = 5.0


def bench_hold(seconds: float, out: Path) -> list[tuple[str, float]]:
    """The rows of both cylinders held in CSP where they are."""
    sc = load_scenario("pressbrake")
    s = CommissioningSession(drive_scenario(sc), out, entity="/pressbrake/y",
                             blueprint_images=[], total_sim_s=13 * seconds, progress=False)
    with s:
        bring_up(s, sc)
        hold = [ax.actual.position_m for ax in s.cnc.axes]
        s.cnc.program = lambda t_ns, actual: hold
        n = round(seconds * 1000)
        rows = [("plant alone: FMU with both hydraulic axis controllers", plant_alone_s(s, n)),
                ("bare fmpy loop, same FMU calls (no bus, no controller)", bare_fmpy_s(s, n))]
        rows += [(label, stack_s(s, n, key)) for key, label in STACK_ROWS]
        s.stop()
    return rows


def main() -> None:
    warnings.simplefilter("ignore")
    out = Path(tempfile.mkdtemp(prefix="bench-pressbrake-"))
    try:
        print_rows("press brake, two hydraulic axes held in CSP, lockstep, virtual bus",
                   SECONDS, bench_hold(SECONDS, out / "hold"))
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
