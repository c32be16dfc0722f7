"""Rack-and-pinion master–slave axis: real-time factor and sweep wall times.

Printed, measured in one run:

* the two-drive axis in lockstep (two CiA 402 drives on the virtual bus, 1 kHz SYNC, both
  firmwares and the torque equalisation at 8 kHz in C inside the plant FMU, the CNC's
  position loop on the scale): the plant alone (the same FMU stepped with the commands
  held), a bare fmpy loop making the same FMU calls, then the stack without observers
  (nothing on the bus), with every observer but Rerun, and with every observer of ``cosim
  run``;
* the wall time of the paper's four-point Kp sweep (``cosim sweep rackpinion --param
  Kp=0.5,1,2.5,5``), serial and on the local cores.

Run from the repository root::

    .venv/bin/python benchmarks/bench_rackpinion.py [--seconds 5] [--no-sweep]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_common import STACK_ROWS, bare_fmpy_s, plant_alone_s, print_rows, stack_s

from cosim.commissioning.rackpinion import KV_UNIT_1_S, PositionHold, drive_scenario
from cosim.commissioning.session import CommissioningSession
from cosim.scenario import load_scenario
from cosim.sweep import parse_param, run_sweep
from drivers.cia402 import OperationMode


def bench_axis(seconds: float, out: Path) -> list[tuple[str, float]]:
    """The rows of the held axis with preload: plant alone, then the stack rows."""
    sc = drive_scenario(load_scenario("rackpinion"))
    s = CommissioningSession(sc, out, entity="/rackpinion/x", blueprint_images=[],
                             total_sim_s=13 * seconds, progress=False)
    with s:
        s.configure(OperationMode.CSV)
        s.enable()
        s.sdo_write((0x2300, 1, 10.0))
        s.cnc.program = PositionHold(s.cnc.axis.actual.scale_position_m, KV_UNIT_1_S, s)
        n = round(seconds * 1000)
        rows = [("plant alone: FMU with both firmwares and the equalisation",
                 plant_alone_s(s, n)),
                ("bare fmpy loop, same FMU calls (no bus, no controller)", bare_fmpy_s(s, n))]
        rows += [(label, stack_s(s, n, key)) for key, label in STACK_ROWS]
        s.stop()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per case")
    ap.add_argument("--no-sweep", action="store_true", help="skip the sweep timings")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="bench-rackpinion-"))
    try:
        print_rows("rack-and-pinion axis, two drives, held with preload, lockstep, virtual bus",
                   args.seconds, bench_axis(args.seconds, out / "axis"))
        if not args.no_sweep:
            params = [parse_param("Kp=0.5,1,2.5,5")]
            for jobs in (1, os.cpu_count() or 1):
                t0 = time.perf_counter()
                res = run_sweep("rackpinion", params, out / f"sweep{jobs}", jobs=jobs)
                wall = time.perf_counter() - t0
                print(f"  four-point Kp sweep, {res.workers} worker(s): {wall:6.1f} s wall "
                      f"({4 * 81:.0f} s simulated)")
    finally:
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
