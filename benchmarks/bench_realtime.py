"""Real-time mode and lockstep over a bus: jitter, overruns, real-time factors.

Printed, measured in one run:

0. **The machine's floor**: how often a bare Python spin loop is stalled for over 200 µs
   (preemption, hypervisor steal): no paced loop can do better than that.
1. **Real-time mode**, one process, the embedded virtual bus: the ballscrew job of
   ``cosim cnc --in-process --realtime`` (bring-up, then moves forward and back under the
   CNC position loop) for ``--seconds`` (default 60) at the 1 kHz bus cycle. The cycle start
   jitter (median, p99, max) and the overruns, from :class:`cosim.realtime.RealtimePacer`.
   Goal: p99 ≤ 200 µs and 0 overruns on a 2-core machine.
2. **Lockstep real-time factors** of the same job, not paced (``--lockstep-seconds``):
   in one process (the reference); CNC and machine in two threads over the virtual bus
   (the serving loop of ``cosim machine``); and, when a SocketCAN ``vcan0`` works here, in
   two processes over vcan0 (``cosim machine`` + ``cosim cnc``).

Run from the repository root::

    .venv/bin/python benchmarks/bench_realtime.py [--seconds 60] [--lockstep-seconds 10]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.machine import VirtualMachine
from cosim.machine_server import MachineServer
from cosim.machines import load_machine
from cosim.machines import run_cnc as run_cnc_job

QUIET = ["output.rerun=false", "output.bus_log=false"]


def _vcan0_works() -> bool:
    try:
        import can

        bus = can.Bus(interface="socketcan", channel="vcan0", ignore_config=True)
        bus.shutdown()
        return True
    except Exception:  # noqa: BLE001 - any failure means: no vcan0 here
        return False


def machine_stalls(seconds: float) -> None:
    """The machine's own floor: gaps a bare Python spin loop sees (preemption, steal)."""
    import numpy as np

    gaps = []
    end = time.monotonic_ns() + int(seconds * 1e9)
    last = time.monotonic_ns()
    while (now := time.monotonic_ns()) < end:
        if now - last > 200_000:
            gaps.append(now - last)
        last = now
    g = np.array(gaps) * 1e-3
    print(f"machine floor: a bare spin loop over {seconds:g} s was stalled {g.size} times "
          f"> 200 µs (max {g.max() if g.size else 0:.0f} µs, {g.sum() * 1e-3:.1f} ms in all)")


def realtime(seconds: float, out: Path) -> None:
    sc = load_machine("ballscrew", ['bus.spec="virtual:bench-rt"', *QUIET])
    r = run_cnc_job(sc, out / "rt", in_process=True, realtime=True, duration_s=seconds)
    rt = r.summary["realtime"]
    print(f"real-time, one process, virtual bus, {seconds:g} s at 1 kHz "
          f"({rt['cycles']} cycles, job {'ok' if r.ok else r.summary['error']}):")
    print(f"  start jitter median {rt['jitter_median_us']:.1f} µs, p99 "
          f"{rt['jitter_p99_us']:.1f} µs, max {rt['jitter_max_us']:.1f} µs; "
          f"overruns {rt['overruns']}; longest cycle {rt['work_max_us']:.1f} µs")
    goal = rt["jitter_p99_us"] <= 200.0 and rt["overruns"] == 0
    print(f"  goal p99 <= 200 µs and 0 overruns: {'met' if goal else 'NOT met'}")


def lockstep(seconds: float, out: Path) -> None:
    sc = load_machine("ballscrew", ['bus.spec="virtual:bench-ls"', *QUIET])
    ref = run_cnc_job(sc, out / "in", in_process=True, duration_s=seconds)
    rows = [("one process (LockstepMaster)", ref.summary["realtime_factor"])]
    with VirtualMachine(sc) as vm, MachineServer(vm):
        thr = run_cnc_job(sc, out / "thr", duration_s=seconds)
    rows.append(("two threads over the virtual bus", thr.summary["realtime_factor"]))
    if _vcan0_works():
        sets = [a for s in QUIET for a in ("--set", s)]
        machine = subprocess.Popen(
            [sys.executable, "-m", "cosim.cli", "machine", "ballscrew", "--bus",
             "socketcan:vcan0", "--out", str(out / "m"), *sets],
            stdout=subprocess.PIPE, text=True)
        try:
            assert machine.stdout is not None
            machine.stdout.readline()  # "serving ..."
            subprocess.run(
                [sys.executable, "-m", "cosim.cli", "cnc", "ballscrew", "--bus",
                 "socketcan:vcan0", "--duration", str(seconds), "--no-progress", "--out",
                 str(out / "p"), *sets], check=False, timeout=3600)
        finally:
            machine.terminate()
            machine.wait(30)
        s = json.loads((out / "p" / "summary.json").read_text())
        rows.append(("two processes over SocketCAN vcan0", s["realtime_factor"]))
    else:
        rows.append(("two processes over SocketCAN vcan0", float("nan")))
        print("(no vcan0 here: the two-process row needs one; see tests/vcan)")
    print(f"lockstep, {seconds:g} s of the ballscrew move job (wall time includes bring-up):")
    for name, rtf in rows:
        print(f"  {name:40s} real-time factor {rtf:6.2f}  ({rtf / rows[0][1]:.2f} of one "
              "process)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="real-time run, s (0: skip it)")
    ap.add_argument("--lockstep-seconds", type=float, default=10.0, help="lockstep runs, s")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-rt-") as tmp:
        t = time.perf_counter()
        if args.seconds > 0:  # 0: the lockstep rows only (e.g. inside an emulated VM)
            machine_stalls(min(10.0, args.seconds))
            realtime(args.seconds, Path(tmp))
        lockstep(args.lockstep_seconds, Path(tmp))
        print(f"benchmark wall time {time.perf_counter() - t:.1f} s")


if __name__ == "__main__":
    main()
