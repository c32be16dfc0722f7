"""The registry of machine types: what ``cosim run`` and ``cosim cnc`` do on each.

A machine is data: its machine file (:mod:`cosim.scenario`) says which plant FMU, which drives
on the bus and which FMU variables are their ports. What is truly one machine type's code
(a commissioning job, a bending cycle, an identification, an analytic model) is one
:class:`MachineType`, registered here under the name that ``machine.type`` gives. No other
module compares machine names.

The shipped types are registered by :mod:`cosim.machines`; other packages add their own
through the entry-point group ``feeddrive_cosim.machines`` (each entry point names a
:class:`MachineType`), loaded the first time an unknown type is asked for.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.cnc.plan import CncPlan
from cosim.errors import ScenarioError
from cosim.scenario import Scenario
from drivers.cia402 import OperationMode

if TYPE_CHECKING:
    from cosim.commissioning.result import CommissioningResult
    from cosim.rerun_layouts import RecordingLayout

#: Entry-point group of machine types from other packages.
ENTRY_POINT_GROUP = "feeddrive_cosim.machines"

#: ``cosim run``: (machine file, output folder, progress bar) -> result.
CommissioningJob = Callable[[Scenario, Path, bool], "CommissioningResult"]
#: ``cosim tune``: (machine file, output folder, options, progress bar) -> result; options
#: are a :class:`cosim.commissioning.tuning.TuneOptions`.
TuneJob = Callable[[Scenario, Path, Any, bool], "CommissioningResult"]
#: The layout of a recording: (machine file, axis entities ``/{machine}/{axis}``, report
#: image entities) -> :class:`cosim.rerun_layouts.RecordingLayout`.
LayoutHook = Callable[[Scenario, list[str], list[str]], "RecordingLayout"]


def _unchanged(scenario: Scenario) -> Scenario:
    return scenario


def _no_check(scenario: Scenario) -> None:
    return None


def reversing_move_s(scenario: Scenario) -> float:
    """Simulated time of one move of ``cosim cnc``'s default program (the jerk-limited
    profile of ``[experiments.move]`` and its dwell, in whole bus cycles), s."""
    from cosim.cnc.plan import ReversingMoves

    cycle_ns = scenario.timing.bus_cycle_us * 1000
    return ReversingMoves(scenario, 0.0, 0, cycle_ns).move_ns * 1e-9


#: The ``[experiments.*]`` of the torque-axes commissioning (and the move of ``cosim cnc``).
TORQUE_AXES_EXPERIMENTS = ("mechanics", "velocity_loop", "active_damping", "move")


@dataclass(frozen=True)
class MachineType:
    """One machine type: the code that is truly its own.

    Attributes
    ----------
    name : str
        The ``machine.type`` it is registered under.
    description : str
        One line for ``cosim list``.
    commission : callable
        ``cosim run``: ``commission(scenario, out_dir, progress)`` runs the commissioning job
        and writes its results.
    effective : callable
        The machine file as the machine runs it (settings given in the machine type's own
        units turned into drive gains and plant parameters). Idempotent; applied by
        :func:`load_machine`, so both sides of the bus (the virtual machine and our CNC) get
        the same drives.
    check : callable
        Refuses a machine file this type cannot run (raises ScenarioError naming the key);
        called by :func:`load_machine`.
    cnc_plan : CncPlan
        What ``cosim cnc`` does on this type.
    firmware_paths : tuple of str
        The ``machine.firmware_path`` values it runs.
    drive_types : tuple of str
        The ``machine.drive_type`` values it runs.
    experiments : tuple of str
        The ``[experiments.*]`` sections its commissioning and its ``cosim cnc`` program run
        (``shaker``: the tool-tip FRF that ``cosim sweep`` tabulates).
    planned_time_s : callable, optional
        ``planned_time_s(scenario)``: the simulated time of its commissioning, s, checked
        against ``limits.max_simulated_time_s`` before ``cosim run`` (None: not checked).
    cnc_move_s : callable, optional
        ``cnc_move_s(scenario)``: the simulated time of one move (one program cycle) of
        ``cosim cnc``, s (None: not checked).
    derived : mapping of str to str
        The keys :attr:`effective` sets from the type's own settings -> where from, for the
        messages that refuse such a value.
    tune : callable, optional
        ``cosim tune``: ``tune(scenario, out_dir, options, progress)`` measures its loops,
        proposes gains and confirms them (None: the type has no tuner, and ``cosim tune``
        says so).
    run_modes : tuple of OperationMode
        The cyclic modes its commissioning runs the drives in (the default: the torque-axes
        job's CST and CSV). Its bring-up gives each an RPDO of its own; ``cosim dbc`` writes
        the DBC of these unless ``--mode`` picks one.
    layout : callable, optional
        ``layout(scenario, axes, images)``: the layout of its commissioning recording
        (blueprint, display series in engineering units, limit lines,
        :mod:`cosim.rerun_layouts`); None: the generic one
        (:func:`cosim.rerun_layouts.generic_layout`). Import rerun inside it, when called.
    """

    name: str
    description: str
    commission: CommissioningJob
    effective: Callable[[Scenario], Scenario] = _unchanged
    check: Callable[[Scenario], None] = _no_check
    cnc_plan: CncPlan = field(default_factory=CncPlan)
    firmware_paths: tuple[str, ...] = ("fast", "python")
    drive_types: tuple[str, ...] = ("servo",)
    firmware_path_reasons: dict[str, str] = field(default_factory=dict)
    experiments: tuple[str, ...] = TORQUE_AXES_EXPERIMENTS
    planned_time_s: Callable[[Scenario], float] | None = None
    cnc_move_s: Callable[[Scenario], float] | None = reversing_move_s
    derived: Mapping[str, str] = field(default_factory=dict)
    layout: LayoutHook | None = None
    tune: TuneJob | None = None
    run_modes: tuple[OperationMode, ...] = (OperationMode.CST, OperationMode.CSV)


_REGISTRY: dict[str, MachineType] = {}
_entry_points_loaded = False


def register(machine_type: MachineType) -> MachineType:
    """Register ``machine_type`` under its name (a second registration of a name replaces the
    first); returns it, so a module can write ``MACHINE_TYPE = register(MachineType(...))``."""
    _REGISTRY[machine_type.name] = machine_type
    return machine_type


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            obj = ep.load()
        except Exception as err:
            raise ScenarioError(f"machine type plug-in {ep.name!r} ({ep.value}) does not "
                                f"load: {err}") from err
        if not isinstance(obj, MachineType):
            raise ScenarioError(f"machine type plug-in {ep.name!r} ({ep.value}) is a "
                                f"{type(obj).__name__}, not a MachineType")
        _REGISTRY.setdefault(obj.name, obj)


def machine_types() -> dict[str, MachineType]:
    """Every registered machine type by name (the shipped ones and the plug-ins)."""
    _load_entry_points()
    return dict(sorted(_REGISTRY.items()))


def machine_type(name: str) -> MachineType:
    """The machine type registered as ``name``.

    Raises
    ------
    ScenarioError
        For an unknown name (the message lists the known types).
    """
    if name not in _REGISTRY:
        _load_entry_points()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ScenarioError(
            f"machine.type = {name!r} is no registered machine type; known: "
            f"{', '.join(machine_types())}"
        ) from None


def check_machine(scenario: Scenario) -> MachineType:
    """The machine file's type, after checking that the type runs this file.

    Raises
    ------
    ScenarioError
        For an unknown type, a firmware path or drive type it does not run (the message
        says why), or anything the type's own check refuses.
    """
    mt = machine_type(scenario.machine.type)
    m = scenario.machine
    if m.firmware_path not in mt.firmware_paths:
        why = mt.firmware_path_reasons.get(m.firmware_path, "")
        raise ScenarioError(
            f"machine.firmware_path = {m.firmware_path!r}: machine type {mt.name!r} runs "
            f"{' or '.join(repr(p) for p in mt.firmware_paths)} only" + (f" ({why})" if why
                                                                          else "")
        )
    if m.drive_type not in mt.drive_types:
        raise ScenarioError(
            f"machine.drive_type = {m.drive_type!r}: machine type {mt.name!r} runs "
            f"{' or '.join(repr(t) for t in mt.drive_types)} drives"
        )
    mt.check(scenario)
    return mt
