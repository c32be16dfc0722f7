"""Machine types and the machine-file loader.

A machine file (TOML, :mod:`cosim.scenario`) describes the whole machine: its plant FMU, its
drives on the bus and their FMU ports, and its experiments. :func:`load_machine` reads one,
checks it against its machine type (:mod:`cosim.machines.registry`) and its plant FMU
(:mod:`cosim.plant_check`), and returns it as the machine runs it. The shipped types:

* ``torque_axes``: any torque-in plant with one or more independent servo axes (a user's own
  FMU): bring-up, open-loop mechanics FRF, closed velocity-loop FRF with and without
  acceleration feedback, and a move per axis, measured figures only;
* ``ballscrew``: the same sequence on the textbook ballscrew, beside its analytic model;
* ``rackpinion``: the master–slave rack-and-pinion axis, its tool-tip FRF by a shaker, the
  identification and the LFT prediction;
* ``pressbrake``: the two-cylinder press brake and its CNC bending cycle.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.errors import ScenarioError
from cosim.machines import ballscrew, pressbrake, rackpinion, torque_axes
from cosim.machines.registry import (
    ENTRY_POINT_GROUP,
    MachineType,
    check_machine,
    machine_type,
    machine_types,
    register,
)
from cosim.plant_check import check_plant, feed_constant_m, plant_fmu_path, read_plant_fmu
from cosim.scenario import Scenario, load_scenario
from cosim.scenario_limits import check_drive_values, check_simulated_time

if TYPE_CHECKING:
    from cosim.cnc.job import CncJobResult
    from cosim.cnc.plan import CncPlan
    from cosim.commissioning.result import CommissioningResult

#: The shipped machine types' modules (each registers its type on import).
SHIPPED_TYPES = (torque_axes, ballscrew, rackpinion, pressbrake)


def load_machine(
    name_or_path: str, overrides: list[str] | None = None, *, check_fmu: bool = True
) -> Scenario:
    """Load a machine file as the machine runs it.

    Parameters
    ----------
    name_or_path : str
        A shipped machine (``ballscrew``) or the path of a machine file.
    overrides : list of str, optional
        ``KEY=VALUE`` items (``--set``) applied before validation.
    check_fmu : bool
        Also check the plant FMU against the file (every port, parameter and disturbance;
        a shipped plant is built first). ``cosim cnc`` against drives on a bus has no plant.

    Returns
    -------
    Scenario
        Validated, with the machine type's settings applied (:attr:`MachineType.effective`).

    Raises
    ------
    ScenarioError
        For a bad file, key or value, an unknown machine type, a firmware path or drive type
        the type does not run, a value the drives cannot hold
        (:func:`cosim.scenario_limits.check_drive_values`);
        :class:`cosim.plant_check.PlantFmuError` and
        :class:`cosim.plant_check.PlantShapeError` (both ScenarioErrors) for a plant FMU that
        is no FMI 2.0 co-simulation FMU or does not fit the file.
    """
    sc = load_scenario(name_or_path, overrides)
    mt = check_machine(sc)
    sc = mt.effective(sc)
    feeds: list[float] | None = None
    if check_fmu:
        md = read_plant_fmu(plant_fmu_path(sc))
        check_plant(md, sc, drive_kind=sc.machine.drive_type)
        feeds = [feed_constant_m(md, sc, i) for i in range(len(sc.axes))]
    elif all(ax.feed_constant_m > 0 for ax in sc.axes):
        feeds = [ax.feed_constant_m for ax in sc.axes]
    check_drive_values(sc, feeds, derived=mt.derived, experiments=mt.experiments)
    return sc


def check_run_time(scenario: Scenario) -> None:
    """Refuse a ``cosim run`` whose commissioning would simulate more than
    ``limits.max_simulated_time_s`` (:attr:`MachineType.planned_time_s`).

    Raises
    ------
    ScenarioError
        Naming the planned time and the key that raises the limit.
    """
    mt = machine_type(scenario.machine.type)
    if mt.planned_time_s is not None:
        check_simulated_time(scenario, mt.planned_time_s(scenario),
                             f"the commissioning of machine type {mt.name!r} (its "
                             f"[experiments] or [{mt.name}] settings: durations × repeats, "
                             "settling, moves and dwells)")


def check_cnc_time(scenario: Scenario, moves: int, duration_s: float | None) -> None:
    """Refuse a ``cosim cnc`` run of ``moves`` moves (or ``duration_s``) that would simulate
    more than ``limits.max_simulated_time_s`` (:attr:`MachineType.cnc_move_s`).

    Raises
    ------
    ScenarioError
        Naming the planned time and the key that raises the limit.
    """
    if duration_s is not None:
        if math.isfinite(duration_s) and duration_s > 0:  # else refused by the job
            check_simulated_time(scenario, duration_s, f"cosim cnc --duration {duration_s:g}")
        return
    mt = machine_type(scenario.machine.type)
    if mt.cnc_move_s is not None and moves >= 1:
        move_s = mt.cnc_move_s(scenario)
        check_simulated_time(scenario, moves * move_s,
                             f"cosim cnc --moves {moves} ({move_s:g} s each: "
                             "experiments.move's profile and dwell_s)")


def run_tuning(scenario: Scenario, out_dir: Path, options: Any = None, *,
               progress: bool = True) -> CommissioningResult:
    """``cosim tune``: the tuner of the machine file's type
    (:func:`cosim.commissioning.tuning.run_tune` for torque-in servo axes).

    Raises
    ------
    ScenarioError
        For a machine type without a tuner (the message names the types that have one), or
        what the type's tuner refuses before it runs.
    """
    mt = machine_type(scenario.machine.type)
    if mt.tune is None:
        have = [t.name for t in machine_types().values() if t.tune is not None]
        raise ScenarioError(
            f"machine.type = {mt.name!r} has no tuner: cosim tune tunes the velocity and "
            f"position loops of servo axes (machine types {', '.join(have)})")
    return mt.tune(scenario, out_dir, options, progress)


def run_commissioning(
    scenario: Scenario, out_dir: Path, *, progress: bool = True
) -> CommissioningResult:
    """``cosim run``: the commissioning job of the machine file's type.

    Parameters
    ----------
    scenario : Scenario
        The machine, as :func:`load_machine` gives it.
    out_dir : Path
        Where ``summary.json``, ``report.md``, ``recording.rrd`` and the bus trace go.
    progress : bool
        Show a progress bar.

    Returns
    -------
    CommissioningResult

    Raises
    ------
    ScenarioError
        For an unknown machine type, or a commissioning longer than
        ``limits.max_simulated_time_s`` (:func:`check_run_time`).
    """
    check_run_time(scenario)
    return machine_type(scenario.machine.type).commission(scenario, out_dir, progress)


def cnc_plan_for(scenario: Scenario, program: Path | None = None) -> CncPlan:
    """The plan of ``cosim cnc`` on this machine: its type's, or with ``program`` that
    plan running the part program (:class:`cosim.cnc.part_program_plan.PartProgramPlan`,
    which reads and checks the program now).

    Raises
    ------
    ScenarioError
        For a program that cannot be read or is bad (naming its line).
    """
    plan = machine_type(scenario.machine.type).cnc_plan
    if program is None:
        return plan
    from cosim.cnc.part_program_plan import PartProgramPlan

    return PartProgramPlan(plan, program, scenario)


def run_cnc(scenario: Scenario, out_dir: Path, *, plan: CncPlan | None = None,
            **kwargs: Any) -> CncJobResult:
    """``cosim cnc``: our CNC's job with ``plan``, by default the plan of the machine file's
    type (:func:`cosim.cnc.job.run_cnc_job`; ``kwargs`` are its keyword arguments)."""
    from cosim.cnc.job import run_cnc_job  # loaded when it runs: other commands start fast

    if plan is None:
        check_cnc_time(scenario, kwargs.get("moves", 2), kwargs.get("duration_s"))
    return run_cnc_job(scenario, out_dir, plan=plan or cnc_plan_for(scenario), **kwargs)


__all__ = [
    "ENTRY_POINT_GROUP",
    "SHIPPED_TYPES",
    "MachineType",
    "check_cnc_time",
    "check_machine",
    "check_run_time",
    "cnc_plan_for",
    "load_machine",
    "machine_type",
    "machine_types",
    "register",
    "run_cnc",
    "run_commissioning",
    "run_tuning",
]
