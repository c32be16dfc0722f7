"""The ``pressbrake`` machine type: the electrohydraulic press brake with two servo-valve
cylinders (:mod:`cosim.commissioning.pressbrake`); ``cosim cnc`` runs its bending cycle in
CSP on the two hydraulic axis drives, with the Y1/Y2 parallelism watch."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.cnc.axis_node import CncAxisNode
from cosim.cnc.cyclic import AxisActuals
from cosim.cnc.plan import CncPlan, CncProgram, JobOperations
from cosim.machines.registry import MachineType, register
from cosim.scenario import Scenario
from drivers.cia402 import OperationMode

if TYPE_CHECKING:
    from cosim.commissioning.pressbrake import BendCycle
    from cosim.commissioning.result import CommissioningResult
    from cosim.rerun_layouts import RecordingLayout

# The bending cycle, the checks and the job live in cosim.commissioning.pressbrake, loaded
# when they are used (its analysis is heavy), so that every other command starts fast.


class BendPrograms:
    """The press brake's program: ``moves`` bending cycles back to back (each a
    :class:`~cosim.commissioning.pressbrake.BendCycle` from the ram's position at its start,
    with the Y1/Y2 parallelism watch), on the CNC's actual values only.

    Parameters
    ----------
    scenario : Scenario
        The (effective) press-brake scenario.
    cnc : CncAxisNode
        The CNC node with the two drives enabled in CSP.
    t0_ns, cycle_ns : int
        Simulation time of the first cycle and the bus cycle, ns.
    """

    def __init__(self, scenario: Scenario, cnc: CncAxisNode, t0_ns: int, cycle_ns: int) -> None:
        from cosim.commissioning.pressbrake import bend_targets, plant_value

        self._targets = bend_targets(scenario.pressbrake, plant_value(scenario, "sheet_top"),
                                     cnc.axes[0].actual.position_m)
        self._sc = scenario
        self._cnc = cnc
        self.t0_ns = t0_ns
        self.cycle_ns = cycle_ns
        self.cycle_len = self._targets.y1_m.size
        self.move_ns = self.cycle_len * cycle_ns
        self.moves_done = 0
        self.demand_m = float(self._targets.y1_m[0])
        self._i = 0
        self._bend = self._new_bend()

    def _new_bend(self) -> BendCycle:
        from cosim.commissioning.pressbrake import BendCycle

        return BendCycle(self._cnc, self._targets, self._sc.pressbrake.deviation_limit_m)

    def cycles_for(self, moves: int) -> int:
        """Bus cycles of ``moves`` bending cycles."""
        return moves * self.cycle_len

    def __call__(self, t_ns: int, actual: AxisActuals) -> tuple[float, float]:
        i = (t_ns - self.t0_ns) // self.move_ns
        if i != self._i:  # the next bending cycle, with a fresh parallelism watch
            self._i = i
            self.moves_done = i
            self._bend = self._new_bend()
        y1, y2 = self._bend(t_ns, actual)
        self.demand_m = y1
        return y1, y2

    def demand_at(self, t_s: float) -> float:
        """Y1's target at simulation time ``t_s`` (the latch time of the actual value), m."""
        if not math.isfinite(t_s):
            return self.demand_m
        k = round((t_s * 1e9 - self.t0_ns) / self.cycle_ns) - 1  # the target it answers
        return float(self._targets.y1_m[min(max(k, 0) % self.cycle_len, self.cycle_len - 1)])

    @property
    def target_m(self) -> float:
        """Y1's end position of the bending cycle, m."""
        return float(self._targets.y1_m[-1])

    @property
    def tripped(self) -> str | None:
        """The parallelism watch's stop message, if it stopped the axes."""
        return self._bend.tripped


class PressBrakePlan(CncPlan):
    """Bending cycles in CSP on both cylinders, each held at its own position."""

    modes = (OperationMode.CSP,)
    per_drive_hold = True

    def bring_up(self, job: JobOperations, scenario: Scenario) -> None:
        """CSP, maximum speed and quick-stop deceleration by SDO, enable."""
        from cosim.commissioning.pressbrake import bring_up

        bring_up(job, scenario)  # type: ignore[arg-type]  # the session's operations

    def program(
        self, job: JobOperations, scenario: Scenario, t0_ns: int, cycle_ns: int
    ) -> tuple[CncProgram, str]:
        """The bending cycles from the ram's position now."""
        return BendPrograms(scenario, job.cnc, t0_ns, cycle_ns), "bending cycles"


def _commission(scenario: Scenario, out_dir: Path, progress: bool) -> CommissioningResult:
    from cosim.commissioning.pressbrake import run_pressbrake

    return run_pressbrake(scenario, out_dir, progress=progress)


def _effective(scenario: Scenario) -> Scenario:
    from cosim.commissioning.pressbrake import drive_scenario

    return drive_scenario(scenario)


def _planned_time_s(scenario: Scenario) -> float:
    from cosim.commissioning.pressbrake import planned_simulated_time_s

    return planned_simulated_time_s(scenario)


def _check(scenario: Scenario) -> None:
    from cosim.commissioning.pressbrake import check_pressbrake

    check_pressbrake(scenario)


def _layout(scenario: Scenario, axes: list[str], images: list[str]) -> RecordingLayout:
    from cosim.commissioning.pressbrake import SUPPLY_BAND, plant_value
    from cosim.rerun_layouts import pressbrake_layout  # rerun is loaded when a recording is made

    return pressbrake_layout(scenario, axes, images, supply_Pa=plant_value(scenario, "p_s"),
                             supply_band=SUPPLY_BAND)


MACHINE_TYPE = register(MachineType(
    name="pressbrake",
    description="electrohydraulic press brake, two servo-valve cylinders: the CNC bending "
                "cycle with the Y1/Y2 parallelism watch",
    commission=_commission,
    effective=_effective,
    check=_check,
    cnc_plan=PressBrakePlan(),
    experiments=(),
    planned_time_s=_planned_time_s,
    cnc_move_s=_planned_time_s,  # one bending cycle
    layout=_layout,
    run_modes=(OperationMode.CSP,),  # the bending cycle
    derived={
        "drive.gains.torque_limit_Nm": "from pressbrake.force_limit_N",
        "drive.rated_torque_Nm": "1.25 × pressbrake.force_limit_N",
        "drive.scale_resolution_m": "from plant.encoder_resolution",
    },
    firmware_paths=("fast",),
    drive_types=("hydraulic",),
    firmware_path_reasons={"python": "its hydraulic axis controllers run in the FMU only"},
))
