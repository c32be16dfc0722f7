"""The ``torque_axes`` machine type: any torque-in plant FMU with one or more independent
servo axes, e.g. a user's own machine (:mod:`cosim.commissioning.torque_axes`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.cnc.plan import CncPlan
from cosim.machines.registry import MachineType, register
from cosim.scenario import Scenario

if TYPE_CHECKING:
    from cosim.commissioning.result import CommissioningResult
    from cosim.rerun_layouts import RecordingLayout


def _check(scenario: Scenario) -> None:
    from cosim.commissioning.torque_axes import check_torque_axes

    check_torque_axes(scenario)


def planned_time_s(scenario: Scenario) -> float:
    """The commissioning's simulated time (loaded when asked: the job is heavy)."""
    from cosim.commissioning.torque_axes import planned_simulated_time_s

    return planned_simulated_time_s(scenario)


def _commission(scenario: Scenario, out_dir: Path, progress: bool) -> CommissioningResult:
    # loaded when it runs (the job's analysis is heavy): every other command starts fast
    from cosim.commissioning.torque_axes import run_torque_axes

    return run_torque_axes(scenario, out_dir, progress=progress)


def _tune(scenario: Scenario, out_dir: Path, options: Any, progress: bool
          ) -> CommissioningResult:
    from cosim.commissioning.tuning import run_tune  # loaded when it runs

    return run_tune(scenario, out_dir, options, progress=progress)


def _layout(scenario: Scenario, axes: list[str], images: list[str]) -> RecordingLayout:
    from cosim.rerun_layouts import servo_axes_layout  # rerun is loaded when a recording is made

    return servo_axes_layout(scenario, axes, images)


MACHINE_TYPE = register(MachineType(
    name="torque_axes",
    description="any torque-in plant FMU with independent servo axes (your own machine): "
                "mechanics and velocity-loop FRFs, active damping, a move per axis",
    commission=_commission,
    check=_check,
    cnc_plan=CncPlan(active_damping=True),
    planned_time_s=planned_time_s,
    layout=_layout,
    tune=_tune,
))
