"""Measure the plant stepping paths of the ballscrew FMU (docs/architecture.md "Speed").

Prints, for a closed velocity loop (CSV) on the ballscrew with the default gains:

* the bare fmpy loop: fmpy's own ``setReal`` + ``doStep`` + ``getReal`` wrappers once per
  125 µs drive tick (torque in, sensors out), the baseline any Python-stepped loop pays;
* the same loop through :class:`cosim.fmu.FmuSlave` ports (raw ctypes, preallocated);
* the fast path: firmware in C, one ``doStep`` per 1 ms bus cycle (:class:`PlantStepper`);
* the Python path: firmware in Python, one ``doStep`` per drive tick (:class:`PlantStepper`).

The real-time factor is simulated time over wall time. Run from the repository root::

    .venv/bin/python benchmarks/bench_plant.py [--seconds 2.0]
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from cosim.clock import BUS_CYCLE_NS, DRIVE_TICK_NS
from cosim.fmu import FmuSlave
from cosim.plant import PlantStepper
from drivers.firmware_api import FirmwareMode
from fmus.build import ensure_fmu

TICK_S = DRIVE_TICK_NS / 1e9
SENSORS = ["theta_m", "omega_m", "x_table", "v_table", "a_table", "x_scale"]


def bench_bare_fmpy(fmu_path: Path, sim_s: float) -> float:
    """fmpy wrappers, one setReal + doStep + getReal per tick; returns wall seconds."""
    md = read_model_description(str(fmu_path))
    unzip = tempfile.mkdtemp(prefix="bench-fmpy-")
    try:
        extract(str(fmu_path), unzip)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                        modelIdentifier=md.coSimulation.modelIdentifier)  # fmt: skip
        vr = {v.name: v.valueReference for v in md.modelVariables}
        vr_in = [vr["T_m"]]
        vr_out = [vr[n] for n in SENSORS]
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        n = round(sim_s / TICK_S)
        t0 = time.perf_counter()
        for k in range(n):
            fmu.setReal(vr_in, [0.01 * math.sin(k * 1e-3)])
            fmu.doStep(currentCommunicationPoint=k * DRIVE_TICK_NS / 1e9,
                       communicationStepSize=TICK_S)  # fmt: skip
            fmu.getReal(vr_out)
        wall = time.perf_counter() - t0
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return wall


def bench_raw_ports(fmu_path: Path, sim_s: float) -> float:
    """FmuSlave ports (raw ctypes), same per-tick work; returns wall seconds."""
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        pin = fmu.real_port(["T_m"])
        pout = fmu.real_port(SENSORS)
        buf = pin.buffer
        n = round(sim_s / TICK_S)
        t0 = time.perf_counter()
        for k in range(n):
            buf[0] = 0.01 * math.sin(k * 1e-3)
            fmu.set_port(pin)
            fmu.do_step(DRIVE_TICK_NS)
            fmu.get_port(pout)
        return time.perf_counter() - t0


def bench_stepper(fmu_path: Path, sim_s: float, python_path: bool) -> float:
    """Closed velocity loop through PlantStepper; returns wall seconds."""
    with PlantStepper(fmu_path, python_path=python_path) as plant:
        ch = plant.channel()
        n = round(sim_s * 1e9 / BUS_CYCLE_NS)
        t0 = time.perf_counter()
        for c in range(n):
            ch.set_command(FirmwareMode.CSV, velocity_target=0.01 * math.sin(c * 1e-2))
            plant.step_cycle()
            _ = ch.actual.v_load_m_s
        return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per case")
    parser.add_argument("--repeat", type=int, default=3, help="runs per case; the best is shown")
    args = parser.parse_args(argv)
    fmu_path = ensure_fmu("ballscrew")
    sim_s = args.seconds
    ticks = sim_s / TICK_S
    cycles = sim_s * 1e9 / BUS_CYCLE_NS
    cases = [
        ("bare fmpy loop (setReal+doStep+getReal per tick)", lambda: bench_bare_fmpy(fmu_path, sim_s)),
        ("FmuSlave ports, same per-tick loop (raw ctypes)", lambda: bench_raw_ports(fmu_path, sim_s)),
        ("fast path: C firmware, 1 doStep per 1 ms cycle", lambda: bench_stepper(fmu_path, sim_s, False)),
        ("Python path: Python firmware, 1 doStep per tick", lambda: bench_stepper(fmu_path, sim_s, True)),
    ]  # fmt: skip
    print(f"ballscrew FMU, {sim_s:g} s simulated ({ticks:.0f} ticks, {cycles:.0f} cycles), "
          f"best of {args.repeat}")  # fmt: skip
    print(f"{'case':52s} {'wall s':>8s} {'us/tick':>8s} {'us/cycle':>9s} {'RTF':>8s}")
    for label, fn in cases:
        wall = min(fn() for _ in range(args.repeat))
        print(f"{label:52s} {wall:8.3f} {wall / ticks * 1e6:8.2f} {wall / cycles * 1e6:9.2f} "
              f"{sim_s / wall:8.1f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
