"""What our CNC's job does on one machine type: mode, bring-up, program (``cosim cnc``).

:class:`~cosim.cnc.job.CncJob` is the same for every machine: it opens the bus, brings the
drives up, runs a program under the position loop, records and reports. What differs
between machine types is said by a :class:`CncPlan`, which the machine type hands to the job
(:mod:`cosim.machines`); the job itself never asks which machine it runs.

The default plan is that of a torque-in servo axis: every drive in cyclic synchronous
velocity, jerk-limited moves forward and back under the CNC position loop with velocity
feed-forward (:class:`ReversingMoves`), active damping on where the axis has an acceleration
signal and the machine was commissioned with it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

from cosim.cnc.cyclic import AxisActuals
from cosim.cnc.position_loop import PositionLoop
from cosim.cnc.profile import JerkLimitedProfile
from cosim.errors import CommissioningError
from cosim.scenario import Scenario
from drivers.cia402 import OperationMode

if TYPE_CHECKING:
    from cosim.cnc.axis_node import CncAxisNode


class JobOperations(Protocol):
    """The operations of a CNC job a plan may use (those of
    :class:`~cosim.cnc.job.CncJob` and of the commissioning session alike)."""

    cnc: CncAxisNode

    def configure(self, mode: OperationMode) -> object:
        """Bring every drive up for ``mode`` by SDO."""

    def enable(self, max_cycles: int = 100) -> int:
        """Walk every drive to Operation enabled."""

    def sdo_write(self, *items: tuple[int, int, float | int], node: int = 0) -> None:
        """Expedited SDO writes to drive number ``node`` within the cyclic exchange."""

    def event(self, text: str, level: str = "INFO") -> None:
        """Record an event at the current simulation time."""


class CncProgram(Protocol):
    """A program the job runs: targets per cycle, and what the report needs of it."""

    moves_done: int
    move_ns: int
    demand_m: float

    def __call__(self, t_ns: int, actual: AxisActuals) -> float | tuple[float, ...]:
        """The target(s) of this cycle."""

    def cycles_for(self, moves: int) -> int:
        """Bus cycles that ``moves`` moves take."""

    def demand_at(self, t_s: float) -> float:
        """The demand at simulation time ``t_s``, m."""

    @property
    def target_m(self) -> float:
        """The end position of the move in progress, m."""


class ReversingMoves:
    """The move program: forward and back over ``distance_m``, each move a jerk-limited
    profile under a :class:`PositionLoop`, each followed by a dwell.

    Parameters
    ----------
    scenario : Scenario
        ``[experiments.move]`` gives the profile, the gains and the dwell.
    start_m : float
        Position of the axis when the program starts, m.
    t0_ns : int
        Simulation time of the program's first cycle, ns.
    cycle_ns : int
        Bus cycle, ns.
    """

    def __init__(self, scenario: Scenario, start_m: float, t0_ns: int, cycle_ns: int) -> None:
        mv = scenario.experiments.move
        self._mv = mv
        self.cycle_ns = cycle_ns
        self.demand_m = start_m
        self.moves_done = 0
        profile = JerkLimitedProfile(start_m, start_m + mv.distance_m, mv.v_max_m_s,
                                     mv.a_max_m_s2, mv.j_max_m_s3)
        self.move_ns = math.ceil((profile.duration_s + mv.dwell_s) * 1e9 / cycle_ns) * cycle_ns
        self._profiles = (
            profile,
            JerkLimitedProfile(start_m + mv.distance_m, start_m, mv.v_max_m_s, mv.a_max_m_s2,
                               mv.j_max_m_s3),
        )
        self._t0_ns = t0_ns
        self._k = -1
        self._loop: PositionLoop | None = None

    def cycles_for(self, moves: int) -> int:
        """Bus cycles that ``moves`` moves with their dwells take."""
        return moves * self.move_ns // self.cycle_ns

    def __call__(self, t_ns: int, actual: AxisActuals) -> float:
        k = (t_ns - self._t0_ns) // self.move_ns
        if k != self._k:
            self.moves_done = max(self.moves_done, k)
            mv = self._mv
            self._k = k
            self._loop = PositionLoop(
                self._profiles[k % 2], self._t0_ns + k * self.move_ns, mv.Kv_1_s,
                mv.feedforward, lead_s=1.5 * self.cycle_ns * 1e-9, feedback=mv.position_feedback,
            )
        assert self._loop is not None
        v = self._loop(t_ns, actual)
        self.demand_m = self._loop.demand_m
        return v

    def demand_at(self, t_s: float) -> float:
        """The demand of the move in progress at simulation time ``t_s`` (e.g. the latch time
        of the actual position just received), m."""
        loop = self._loop
        if loop is None or not math.isfinite(t_s):
            return self.demand_m
        return loop.profile.at(t_s - loop.t0_ns * 1e-9)[0]

    @property
    def target_m(self) -> float:
        """The end position of the move in progress, m."""
        return float(self._profiles[max(self._k, 0) % 2].end_m)


class CncPlan:
    """The default plan: CSV moves forward and back on the first axis (see the module
    docstring). Machine types subclass it for what is truly theirs.

    Parameters
    ----------
    active_damping : bool
        Bring the drives up with the acceleration feedback 1/ω0 of
        ``[experiments.active_damping]`` (the axis runs as it was commissioned), when the
        first axis has an acceleration port.
    """

    #: The CiA 402 mode the drives run the program in.
    mode: OperationMode = OperationMode.CSV
    #: Hold each drive at its own position when no program runs (independent axes, two
    #: cylinders) instead of sending every drive the master's hold target (master–slave).
    per_drive_hold: bool = False

    def __init__(self, active_damping: bool = False) -> None:
        self.active_damping = active_damping

    def check(self, scenario: Scenario) -> None:
        """Refuse a scenario this plan cannot run, before anything is sent.

        Raises
        ------
        ScenarioError
            Naming the offending key. (The default plan runs any servo axis.)
        """

    def acc_gain_s(self, scenario: Scenario) -> float:
        """The acceleration-feedback gain the drives are brought up with, s."""
        if self.active_damping and scenario.axes[0].ports.a_load:
            return 1.0 / scenario.experiments.active_damping.omega0_rad_s
        return 0.0

    def bring_up(self, job: JobOperations, scenario: Scenario) -> None:
        """Configure every drive for :attr:`mode` and enable it."""
        job.configure(self.mode)
        job.enable()

    def start(self, job: JobOperations, scenario: Scenario) -> None:
        """What runs once the drives are enabled, before the program (default: nothing)."""

    def program(
        self, job: JobOperations, scenario: Scenario, t0_ns: int, cycle_ns: int
    ) -> tuple[CncProgram, str]:
        """The program and a line saying what it does.

        Raises
        ------
        CommissioningError
            If the axis reports no position to start from.
        """
        mv = scenario.experiments.move
        a = job.cnc.axis.actual
        start = a.scale_position_m if mv.position_feedback == "scale" else a.position_m
        if not math.isfinite(start):
            raise CommissioningError(f"no position from drive node {job.cnc.axis.node_id}")
        return (ReversingMoves(scenario, start, t0_ns, cycle_ns),
                f"moves of {mv.distance_m} m from {start:.6f} m")


__all__ = ["CncPlan", "CncProgram", "JobOperations", "ReversingMoves"]
