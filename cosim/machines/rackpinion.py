"""The ``rackpinion`` machine type: the master–slave rack-and-pinion axis with electronic
preload (:mod:`cosim.commissioning.rackpinion`): the paper's controller settings become the
drives' gains and the torque equalisation's parameters; ``cosim cnc`` writes the tension
torque M_T by SDO before it moves the axis."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.cnc.plan import CncPlan, JobOperations
from cosim.machine import OBJ_TENSION_TORQUE
from cosim.machines.registry import MachineType, register
from cosim.scenario import Scenario
from drivers.cia402 import OperationMode

if TYPE_CHECKING:
    from cosim.commissioning.result import CommissioningResult
    from cosim.rerun_layouts import RecordingLayout

# The job and its settings live in cosim.commissioning.rackpinion, loaded when they are
# used (its analysis is heavy), so that every other command starts fast.


def _effective(scenario: Scenario) -> Scenario:
    from cosim.commissioning.rackpinion import drive_scenario

    return drive_scenario(scenario)


class RackPinionPlan(CncPlan):
    """CSV moves of the master–slave axis, with the preload M_T written first (CSV only: the
    slave's preload controller follows the master's velocity loop)."""

    modes = (OperationMode.CSV,)

    def start(self, job: JobOperations, scenario: Scenario) -> None:
        """Write M_T (% of the rated torque) to the master by SDO 0x2300.1 (our virtual
        drive's object: skipped for a real drive without manufacturer objects)."""
        if scenario.drive.manufacturer_objects:
            pct = scenario.rackpinion.preload_percent
            job.sdo_write((OBJ_TENSION_TORQUE, 1, pct))
            job.event(f"preload M_T = {pct} % by SDO 0x2300.1")


def _planned_time_s(scenario: Scenario) -> float:
    from cosim.commissioning.rackpinion import planned_simulated_time_s

    return planned_simulated_time_s(scenario)


def _commission(scenario: Scenario, out_dir: Path, progress: bool) -> CommissioningResult:
    from cosim.commissioning.rackpinion import run_rackpinion

    return run_rackpinion(scenario, out_dir, progress=progress)


def _tune(scenario: Scenario, out_dir: Path, options: Any, progress: bool
          ) -> CommissioningResult:
    from cosim.commissioning.rackpinion_tuning import run_rackpinion_tune  # loaded when it runs

    return run_rackpinion_tune(scenario, out_dir, options, progress=progress)


def _layout(scenario: Scenario, axes: list[str], images: list[str]) -> RecordingLayout:
    from cosim.rerun_layouts import rackpinion_layout  # rerun is loaded when a recording is made

    return rackpinion_layout(scenario, axes, images)


MACHINE_TYPE = register(MachineType(
    name="rackpinion",
    description="rack-and-pinion axis, two motors in master-slave with electronic preload and "
                "a flexible ram: tool-tip FRF, identification, LFT prediction",
    commission=_commission,
    effective=_effective,
    cnc_plan=RackPinionPlan(),
    experiments=("shaker", "move"),
    planned_time_s=_planned_time_s,
    layout=_layout,
    tune=_tune,
    run_modes=(OperationMode.CSV,),  # the shaker test and the identification, in CSV
    derived={
        "drive.gains.Kp": "rackpinion.Kp_Nms_rad / plant.r_pinion",
        "drive.gains.Ki": "rackpinion.Kp_Nms_rad / (rackpinion.Ti_s × plant.r_pinion)",
        "drive.gains.torque_limit_Nm": "from rackpinion.torque_limit_Nm",
    },
    firmware_paths=("fast",),
    firmware_path_reasons={
        "python": "the torque equalisation that couples the two drives runs in the FMU; the "
                  "Python path would run both drives without it",
    },
))
