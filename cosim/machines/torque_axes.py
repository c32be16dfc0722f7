"""The ``torque_axes`` machine type: any torque-in plant FMU with one or more independent
servo axes, e.g. a user's own machine (:mod:`cosim.commissioning.torque_axes`)."""

from __future__ import annotations

from pathlib import Path

from cosim.cnc.plan import CncPlan
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.torque_axes import run_torque_axes
from cosim.machines.registry import MachineType, register
from cosim.scenario import Scenario


def _commission(scenario: Scenario, out_dir: Path, progress: bool) -> CommissioningResult:
    return run_torque_axes(scenario, out_dir, progress=progress)


MACHINE_TYPE = register(MachineType(
    name="torque_axes",
    description="any torque-in plant FMU with independent servo axes (your own machine): "
                "mechanics and velocity-loop FRFs, active damping, a move per axis",
    commission=_commission,
    cnc_plan=CncPlan(active_damping=True),
))
