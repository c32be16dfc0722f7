"""What the stack benchmarks share: a "no observers" row with nothing listening on the bus.

A commissioning session opens its bus trace as one more bus on the virtual channel (the
sniffer of :class:`cosim.observers.BusTrace`), so every frame is also delivered to it, and
the bus-load meter reads it. Taking the observers out of the master's list leaves that
delivery in place; :func:`nothing_listening` takes the sniffer's receive queue off the
channel for the timed loop, so the row measures the nodes and the plant alone, and puts it
back afterwards (the frames of that stretch are then missing from the trace, which the
benchmark does not keep).
"""

from __future__ import annotations

import contextlib
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import can


@contextmanager
def nothing_listening(sniffer: can.BusABC) -> Iterator[None]:
    """Detach ``sniffer`` (a virtual bus peer) from its channel for the ``with`` block.

    Raises
    ------
    TypeError
        If ``sniffer`` is not an in-process virtual bus (its queue is not on a channel).
    """
    channel = getattr(sniffer, "channel", None)
    queue = getattr(sniffer, "queue", None)
    if not isinstance(channel, list) or queue not in channel:
        raise TypeError(f"{sniffer!r} is not a virtual bus peer on a channel")
    channel.remove(queue)
    try:
        yield
    finally:
        channel.append(queue)


#: Runs of each row; the fastest is shown (other load on the machine only slows a run down).
REPEAT = 3
#: The stack rows every machine's benchmark prints: (key, label).
STACK_ROWS = (
    ("none", "stack, observers: none, nothing on the bus"),
    ("no-rerun", "stack, observers: recorder, trace, bus load (all but Rerun)"),
    ("all", "stack, observers: every one of cosim run (with Rerun)"),
)


def plant_alone_s(session: Any, cycles: int) -> float:
    """Wall seconds of ``cycles`` bus cycles of the session's plant alone: the same FMU and
    firmware as the stack, stepped one cycle at a time with the drives' last commands held
    (no CNC, no drive logic, no bus): the floor the stack is measured against."""
    plant = session.machine.plant
    walls = []
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        for _ in range(cycles):
            plant.step_cycle()
        walls.append(time.perf_counter() - t0)
    return min(walls)


def stack_s(session: Any, cycles: int, observers: str) -> float:
    """Wall seconds of ``cycles`` lockstep cycles of a running session with the observers of
    ``observers`` (a key of :data:`STACK_ROWS`); nothing listens on the bus unless the trace
    is one of them."""
    master = session.master
    kept = list(master.observers)
    keep = {
        "none": [],
        "no-rerun": [o for o in kept if type(o).__name__ != "RerunObserver"],
        "all": kept,
    }[observers]
    master.observers = keep
    listening = (contextlib.nullcontext() if session.bus_trace in keep
                 else nothing_listening(session.bus_trace.sniffer))
    try:
        with listening:
            walls = []
            for _ in range(REPEAT):
                t0 = time.perf_counter()
                master.run_cycles(cycles)
                walls.append(time.perf_counter() - t0)
            return min(walls)
    finally:
        master.observers = kept


def print_rows(title: str, sim_s: float, rows: list[tuple[str, float]]) -> None:
    """One table: µs per 1 ms cycle, real-time factor, and the ratio to the first row."""
    from drivers import compiled

    print(f"{title}, {sim_s:g} s simulated per row, hot path: {compiled.active()[0]}, "
          f"best of {REPEAT}")
    floor = rows[0][1]
    print(f"  {'case':<62} {'µs/cycle':>9} {'RTF':>7} {'× plant':>8}")
    for name, wall in rows:
        print(f"  {name:<62} {1e6 * wall / (sim_s * 1000):9.1f} {sim_s / wall:7.1f} "
              f"{wall / floor:8.2f}")


def plant_fmu_calls(session: Any) -> list[tuple[str, str, list[int], list[Any]]]:
    """The FMU calls one bus cycle of the session's plant makes, as it makes them: a list of
    ``("set" | "get", fmi_type, value references, values)`` and ``("step", "", [], [h_ns])``,
    recorded by wrapping the plant's :class:`cosim.fmu.FmuSlave` for one
    :meth:`~cosim.plant.PlantStepper.step_cycle` (the values of a set are those of that
    cycle)."""
    plant = session.machine.plant
    slave = plant.slave
    calls: list[tuple[str, str, list[int], list[Any]]] = []
    set_port, get_port, do_step = slave.set_port, slave.get_port, slave.do_step

    def rec_set(port: Any) -> None:
        calls.append(("set", port.fmi_type, list(port._vr), list(port.values)))
        set_port(port)

    def rec_get(port: Any) -> Any:
        calls.append(("get", port.fmi_type, list(port._vr), []))
        return get_port(port)

    def rec_step(step_ns: int) -> None:
        calls.append(("step", "", [], [step_ns]))
        do_step(step_ns)

    slave.set_port, slave.get_port, slave.do_step = rec_set, rec_get, rec_step
    try:
        plant.step_cycle()
    finally:
        del slave.set_port, slave.get_port, slave.do_step
    return calls


def bare_fmpy_s(session: Any, cycles: int) -> float:
    """Wall seconds of ``cycles`` bus cycles of a bare fmpy loop making the same FMU calls
    as the session's plant (:func:`plant_fmu_calls`), through fmpy's own
    :class:`~fmpy.fmi2.FMU2Slave` wrappers, on a second instance of the same FMU with the
    same parameter values (read from the running one before its initialization is
    repeated)."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    slave = session.machine.plant.slave
    md = slave.model_description
    calls = plant_fmu_calls(session)
    params = [v for v in md.modelVariables if v.causality == "parameter"]
    values = {v.name: slave.get(v.name) for v in params}
    unzip = extract(str(slave.path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                    modelIdentifier=md.coSimulation.modelIdentifier)
    setters = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean}
    getters = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}
    try:
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        for v in params:
            setters[v.type]([v.valueReference], [values[v.name]])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        # the calls in their order; a step is (None, h_s)
        plan: list[tuple[Any, Any]] = []
        for kind, fmi_type, vrs, vals in calls:
            if kind == "set":
                plan.append((setters[fmi_type], (vrs, vals)))
            elif kind == "get":
                plan.append((getters[fmi_type], (vrs,)))
            else:
                plan.append((None, vals[0] * 1e-9))
        walls = []
        t = 0.0
        for _ in range(REPEAT):
            t0 = time.perf_counter()
            for _ in range(cycles):
                for fn, args in plan:
                    if fn is None:
                        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=args)
                        t += args
                    else:
                        fn(*args)
            walls.append(time.perf_counter() - t0)
        return min(walls)
    finally:
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
