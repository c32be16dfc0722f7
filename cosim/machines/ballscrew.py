"""The ``ballscrew`` machine type: the textbook ballscrew feed drive, commissioned beside its
analytic model (:mod:`cosim.commissioning.ballscrew`); ``cosim cnc`` runs it with the active
damping it was commissioned with."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.cnc.plan import CncPlan
from cosim.machines.registry import MachineType, register
from cosim.machines.torque_axes import planned_time_s
from cosim.scenario import Scenario

if TYPE_CHECKING:
    from cosim.commissioning.result import CommissioningResult
    from cosim.rerun_layouts import RecordingLayout


def _commission(scenario: Scenario, out_dir: Path, progress: bool) -> CommissioningResult:
    # The job (and its analysis: python-control, SciPy, matplotlib, Rerun) is loaded when it
    # runs, so that every other command starts fast.
    from cosim.commissioning.ballscrew import run_ballscrew

    return run_ballscrew(scenario, out_dir, progress=progress)


def _tune(scenario: Scenario, out_dir: Path, options: Any, progress: bool
          ) -> CommissioningResult:
    from cosim.commissioning.tuning import run_tune  # loaded when it runs

    return run_tune(scenario, out_dir, options, progress=progress)


def _layout(scenario: Scenario, axes: list[str], images: list[str]) -> RecordingLayout:
    from cosim.rerun_layouts import servo_axes_layout  # rerun is loaded when a recording is made

    return servo_axes_layout(scenario, axes, images)


MACHINE_TYPE = register(MachineType(
    name="ballscrew",
    description="ballscrew feed drive (torsional-axial two-inertia plant, active damping), "
                "beside its analytic model",
    commission=_commission,
    cnc_plan=CncPlan(active_damping=True),
    planned_time_s=planned_time_s,
    layout=_layout,
    tune=_tune,
))
