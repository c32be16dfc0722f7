"""Real-time factor of the ballscrew closed loop through the whole stack.

One axis: CNC (CiA 402 master, raw frames) and virtual drive on the embedded virtual bus in
lockstep, 1 kHz SYNC, drive firmware at 8 kHz in C inside the plant FMU (fast path) or in
Python (Python path). The drive is in CSV with a sinusoidal velocity command.

Printed, measured in one run:

* the plant alone: the same FMU with its C firmware, one ``doStep`` per bus cycle
  (``bench_plant.bench_stepper``), the floor of the fast path;
* the real-time factor (simulated s per wall s) of the bare lockstep loop (no observers and
  nothing listening on the bus: the trace's sniffer is taken off the channel,
  :func:`bench_common.nothing_listening`), with the per-cycle signal recorder alone (nothing
  on the bus either), with every observer but the Rerun recording (recorder, bus trace to
  bus.log, bus load meter), and with every observer of ``cosim run``;
* a bare fmpy loop that makes the same FMU calls per cycle (those one plant cycle makes: set
  the firmware inputs, one doStep of 1 ms, get the outputs and the traces) with fmpy's
  wrappers (:func:`bench_common.bare_fmpy_s`), and the overhead ratio of the full stack over
  it.

The hot path runs compiled when ``cosim build-compiled`` built it (:mod:`drivers.compiled`);
``FEEDDRIVE_COMPILED=0`` measures the Python source. ``benchmarks/bench_all.py`` runs every
benchmark both ways.

Run from the repository root::

    .venv/bin/python benchmarks/bench_ballscrew.py [--seconds 5] [--path fast|python]
"""

from __future__ import annotations

import argparse
import contextlib
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_common import bare_fmpy_s, nothing_listening
from bench_plant import bench_stepper

from cosim.commissioning.session import CommissioningSession
from cosim.scenario import load_scenario
from drivers import compiled
from drivers.cia402 import OperationMode
from fmus.build import ensure_fmu


def program(t_ns: int, actual: object) -> float:
    """20 mm/s amplitude, 5 Hz velocity command, m/s."""
    return 0.02 * math.sin(2 * math.pi * 5.0 * t_ns * 1e-9)


def bench_stack(path: str, seconds: float, observers: str, out: Path) -> float:
    """Wall seconds for ``seconds`` of simulated closed loop."""
    sc = load_scenario("ballscrew", [f'machine.firmware_path="{path}"'])
    s = CommissioningSession(sc, out, entity="/ballscrew/x", blueprint_images=[],
                             total_sim_s=seconds, progress=False)
    with s:
        s.configure(OperationMode.CSV)
        s.enable()
        keep = {
            "none": (),
            "recorder": (s.signals,),
            "no-rerun": tuple(o for o in s.master.observers
                              if type(o).__name__ != "RerunObserver"),
            "all": tuple(s.master.observers),
        }[observers]
        s.master.observers = [o for o in s.master.observers if o in keep]
        n = round(seconds * 1000)
        s.cnc.program = program
        # Without the trace among the observers its sniffer would still fill its queue.
        listening = (nothing_listening(s.bus_trace.sniffer) if s.bus_trace not in keep
                     else contextlib.nullcontext())
        with listening:
            t0 = time.perf_counter()
            s.master.run_cycles(n)
            wall = time.perf_counter() - t0
        s.master.observers = list(keep)
        s.stop()
    return wall


def bench_bare_fmpy(seconds: float, out: Path) -> float:
    """Wall seconds of a bare fmpy loop making the FMU calls of one bus cycle of the CSV
    closed loop (:func:`bench_common.bare_fmpy_s`, best of its runs)."""
    sc = load_scenario("ballscrew", ['machine.firmware_path="fast"'])
    s = CommissioningSession(sc, out, entity="/ballscrew/x", blueprint_images=[],
                             total_sim_s=1.0, progress=False)
    with s:
        s.configure(OperationMode.CSV)
        s.enable()
        s.cnc.program = program
        s.master.run_cycles(10)  # the firmware inputs of a running loop
        wall = bare_fmpy_s(s, round(seconds * 1000))
        s.stop()
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per case")
    ap.add_argument("--path", choices=["fast", "python"], default="fast")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs per row; the fastest is shown (the machine's other load only "
                    "ever slows a run down)")
    args = ap.parse_args()
    sim = args.seconds
    out = Path(tempfile.mkdtemp(prefix="bench-ballscrew-"))
    try:
        best = args.repeat
        bare = bench_bare_fmpy(sim, out / "bare")
        rows = [("plant alone: FMU + C firmware, PlantStepper (fast path)",
                 min(bench_stepper(ensure_fmu("ballscrew"), sim, python_path=False)
                     for _ in range(best))),
                ("bare fmpy loop, same FMU calls (no bus, no controller)", bare)]
        for obs, what in (("none", "none, nothing on the bus"),
                          ("recorder", "recorder alone, nothing on the bus"),
                          ("no-rerun", "recorder, trace, bus load (all but Rerun)"),
                          ("all", "every one of cosim run (with Rerun)")):
            wall = min(bench_stack(args.path, sim, obs, out / f"{obs}{k}") for k in range(best))
            rows.append((f"stack, observers: {what}", wall))
    finally:
        shutil.rmtree(out, ignore_errors=True)
    print(f"ballscrew closed loop, {sim:g} s simulated, 8 kHz drive tick, 1 kHz SYNC lockstep, "
          f"one axis, virtual bus, firmware {args.path} path, hot path: {compiled.active()[0]}, "
          f"best of {args.repeat}")
    plant = rows[0][1]
    print(f"{'case':<64} {'µs/cycle':>9} {'RTF':>7} {'× bare':>7} {'× plant':>8}")
    for name, wall in rows:
        print(f"{name:<64} {1e6 * wall / (sim * 1000):9.1f} {sim / wall:7.1f} "
              f"{wall / bare:7.2f} {wall / plant:8.2f}")


if __name__ == "__main__":
    main()
