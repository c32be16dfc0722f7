"""What our CNC's job does on one machine type: mode, bring-up, program (``cosim cnc``).

:class:`~cosim.cnc.job.CncJob` is the same for every machine: it opens the bus, brings the
drives up, runs a program under the position loop, records and reports. What differs
between machine types is said by a :class:`CncPlan`, which the machine type hands to the job
(:mod:`cosim.machines`); the job itself never asks which machine it runs.

The default plan is that of a torque-in servo axis: jerk-limited moves forward and back
(:class:`ReversingMoves`), active damping on where the axis has an acceleration signal and
the machine was commissioned with it. The mode is ``[cnc] mode``:

* CSV (cyclic synchronous velocity): the CNC closes the position loop, P with velocity
  feed-forward, and sends a velocity each cycle;
* CSP (cyclic synchronous position) and IP (interpolated position, mode 7, for drives
  without a cyclic synchronous mode): the drive closes the position loop on the CNC's
  interpolated demand, sent each cycle as the position the axis is to reach one cycle later
  (its velocity feed-forward is the drive's own, e.g. ``drive.position_feedforward`` of a
  virtual drive);
* ``"auto"`` (the default): the first of CSV, CSP, IP that every drive's EDS offers
  (0x6502), so a drive with interpolated position only is moved in IP.

CST (cyclic synchronous torque) needs the velocity loop in the CNC, which the move program
does not close: it is refused with the modes that would run.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

from cosim.cnc.cyclic import AxisActuals
from cosim.cnc.position_loop import PositionLoop
from cosim.cnc.profile import JerkLimitedProfile
from cosim.errors import CommissioningError, ScenarioError
from cosim.scenario import Scenario
from drivers.cia402 import MODE_NAMES, POSITION_MODES, OperationMode, modes_from_bits

if TYPE_CHECKING:
    from cosim.cnc.axis_node import CncAxisNode


class JobOperations(Protocol):
    """The operations of a CNC job a plan may use (those of
    :class:`~cosim.cnc.job.CncJob` and of the commissioning session alike)."""

    cnc: CncAxisNode
    #: The mode the drives run the program in (:meth:`CncPlan.mode_for`).
    mode: OperationMode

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
    mode : OperationMode
        CSV: each cycle a velocity command of the CNC's position loop, m/s. CSP or
        interpolated position: each cycle the demand position one cycle ahead, m (the drive
        reaches it at the end of the interpolation period).
    """

    def __init__(self, scenario: Scenario, start_m: float, t0_ns: int, cycle_ns: int,
                 mode: OperationMode = OperationMode.CSV) -> None:
        mv = scenario.experiments.move
        self._mv = mv
        self._position_mode = mode in POSITION_MODES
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
        if self._position_mode:
            loop = self._loop
            at = loop.profile.at
            t0_s = loop.t0_ns * 1e-9
            self.demand_m = at(actual.time_s - t0_s)[0] if math.isfinite(actual.time_s) \
                else self.demand_m
            return at((t_ns + self.cycle_ns) * 1e-9 - t0_s)[0]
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

    #: The CiA 402 modes the plan's program runs, in the order ``cnc.mode = "auto"`` tries
    #: them against the drives' EDS (0x6502).
    modes: tuple[OperationMode, ...] = (OperationMode.CSV, OperationMode.CSP,
                                        OperationMode.INTERPOLATED_POSITION)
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

    def mode_for(self, scenario: Scenario) -> OperationMode:
        """The mode the drives run the program in: ``[cnc] mode``, or with ``"auto"`` the
        first of :attr:`modes` that every drive's EDS offers (0x6502; a drive whose EDS has
        no 0x6502 offers all).

        Raises
        ------
        ScenarioError
            Naming ``cnc.mode``, the modes the drives have and those the program runs.
        """
        offered = _drive_modes(scenario)
        runs = ", ".join(_MODE_KEYS[m] for m in self.modes)
        requested = scenario.cnc.mode
        if requested != "auto":
            mode = MODE_NAMES.get(requested)
            if mode is None:
                keys = ", ".join(repr(k) for k in _MODE_KEYS.values())
                raise ScenarioError(f"cnc.mode = {requested!r}: must be 'auto' or one of {keys}")
            if mode not in self.modes:
                raise ScenarioError(
                    f"cnc.mode = {requested!r}: this machine's CNC program runs {runs}"
                    + (" (CST needs the velocity loop in the CNC)"
                       if mode is OperationMode.CST else ""))
            lacking = [(where, modes) for where, modes in offered if mode not in modes]
            if lacking:
                where, modes = lacking[0]
                raise ScenarioError(
                    f"cnc.mode = {requested!r}: {where} offers {_names(modes)} (0x6502)")
            return mode
        for mode in self.modes:
            if all(mode in modes for _, modes in offered):
                return mode
        where, modes = next((w, m) for w, m in offered if not set(self.modes) & set(m))
        raise ScenarioError(
            f"cnc.mode = 'auto': {where} offers {_names(modes)} (0x6502); the CNC program "
            f"runs {runs}")

    def acc_gain_s(self, scenario: Scenario) -> float:
        """The acceleration-feedback gain the drives are brought up with, s."""
        if self.active_damping and scenario.axes[0].ports.a_load:
            return 1.0 / scenario.experiments.active_damping.omega0_rad_s
        return 0.0

    def bring_up(self, job: JobOperations, scenario: Scenario) -> None:
        """Configure every drive for :attr:`mode` and enable it."""
        job.configure(job.mode)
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
        what = (f"{_MODE_KEYS.get(job.mode, job.mode.name)} moves of {mv.distance_m} m from "
                f"{start:.6f} m")
        return ReversingMoves(scenario, start, t0_ns, cycle_ns, job.mode), what


#: ``[cnc] mode`` values of the modes.
_MODE_KEYS: dict[OperationMode, str] = {mode: key for key, mode in MODE_NAMES.items()}


def _names(modes: tuple[OperationMode, ...]) -> str:
    return ", ".join(m.name for m in modes) or "no mode"


def _drive_modes(scenario: Scenario) -> list[tuple[str, tuple[OperationMode, ...]]]:
    """``(where, modes)`` of every axis: its EDS and the modes of its 0x6502 (all modes
    where the EDS has none)."""
    from cosim.cnc.scenario_drives import eds_path_of
    from drivers.od import ObjectDictionary

    result = []
    for i, ax in enumerate(scenario.axes):
        path = eds_path_of(scenario, i)
        od = ObjectDictionary.from_eds(path, ax.node_id)
        bits = od.get(0x6502) if (0x6502, 0) in od else 0
        modes = modes_from_bits(bits) if isinstance(bits, int) and bits else tuple(OperationMode)
        result.append((f"axes[{i}] (node {ax.node_id}, {path.name})", modes))
    return result


__all__ = ["CncPlan", "CncProgram", "JobOperations", "ReversingMoves"]
