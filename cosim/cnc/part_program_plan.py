"""``cosim cnc --program part.nc``: our CNC runs a part program on the X and Y axes.

:class:`PartProgramPlan` wraps the machine type's :class:`~cosim.cnc.plan.CncPlan`: the
bring-up and the start are the type's, the program is the part program. It is read and
checked (:func:`cosim.cnc.part_program.parse_program`: every word, every arc, every feed,
the axes' ``travel_m``) when the plan is made, before anything moves; a bad program is a
:class:`~cosim.cnc.part_program.PartProgramError` naming its line. The program's
coordinates are the axes' positions (m, the drives' position feedback): the path starts
where the axes stand when the program starts, and absolute moves go to machine positions.
The CNC interpolates the path at the bus cycle and closes each axis's P position loop with
velocity feed-forward (``[experiments.move]``: ``Kv_1_s``, ``feedforward``, the limits
``v_max_m_s``, ``a_max_m_s2``, ``j_max_m_s3`` per axis), sent as CSV targets.
"""

from __future__ import annotations

import math
from pathlib import Path

from cosim.cnc.plan import CncPlan, CncProgram, JobOperations
from cosim.errors import CommissioningError, ScenarioError
from cosim.scenario import Scenario
from drivers.cia402 import OperationMode

#: The delay of the CNC's position loop over the bus, in bus cycles (the position was
#: latched at the last SYNC; the velocity is held over the next cycle): the feed-forward
#: velocity is taken this far ahead.
LOOP_DELAY_CYCLES = 1.5


def xy_axes(scenario: Scenario) -> tuple[int, int]:
    """The drive numbers of the axes named ``x`` and ``y`` (else the first two axes).

    Raises
    ------
    ScenarioError
        If the machine has fewer than two axes.
    """
    names = [ax.name.lower() for ax in scenario.axes]
    if len(names) < 2:
        raise ScenarioError(
            f"machine {scenario.machine.name!r} has {len(names)} axis; an X–Y path needs "
            "two ([[axes]] x and y)")
    if "x" in names and "y" in names:
        return names.index("x"), names.index("y")
    return 0, 1


class PartProgramPlan(CncPlan):
    """The machine type's plan with a part program as its program.

    Parameters
    ----------
    base : CncPlan
        The machine type's plan (bring-up, start, acceleration feedback).
    program : Path
        The part program file (G-code, UTF-8).
    scenario : Scenario
        The machine: its X and Y axes, their ``travel_m`` and ``[experiments.move]``.

    Raises
    ------
    ScenarioError
        If the file cannot be read, the machine has no two axes, or the program is bad
        (a :class:`~cosim.cnc.part_program.PartProgramError` naming the line).
    """

    modes = (OperationMode.CSV,)
    per_drive_hold = True

    def __init__(self, base: CncPlan, program: Path, scenario: Scenario) -> None:
        from cosim.cnc.part_program import PartProgramError, parse_program

        super().__init__(base.active_damping)
        self.base = base
        self.path = Path(program)
        try:
            self.text = self.path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ScenarioError(f"--program {str(program)!r}: cannot be read "
                                f"({getattr(err, 'strerror', None) or err})") from None
        self.axes = xy_axes(scenario)
        self.limits: dict[str, tuple[float, float]] = {}
        for word, i in zip(("X", "Y"), self.axes, strict=True):
            travel = scenario.axes[i].travel_m
            if travel:
                self.limits[word] = (float(travel[0]), float(travel[1]))
        self.rapid_m_s = scenario.experiments.move.v_max_m_s
        # checked now, from the axes' rest position, before anything moves
        try:
            self.segments = parse_program(self.text, rapid_feed_m_s=self.rapid_m_s,
                                          limits_m=self.limits or None)
        except PartProgramError as err:
            raise ScenarioError(f"--program {self.path.name}: {err}") from None

    def check(self, scenario: Scenario) -> None:
        """The machine type's checks."""
        self.base.check(scenario)

    def acc_gain_s(self, scenario: Scenario) -> float:
        """The machine type's acceleration feedback."""
        return self.base.acc_gain_s(scenario)

    def bring_up(self, job: JobOperations, scenario: Scenario) -> None:
        """The machine type's bring-up."""
        self.base.bring_up(job, scenario)

    def start(self, job: JobOperations, scenario: Scenario) -> None:
        """The machine type's start."""
        self.base.start(job, scenario)

    def program(
        self, job: JobOperations, scenario: Scenario, t0_ns: int, cycle_ns: int
    ) -> tuple[CncProgram, str]:
        """The part program from where the axes stand.

        Raises
        ------
        CommissioningError
            If a drive reports no position to start from.
        ScenarioError
            If the program leaves the axes' travel from there.
        """
        from cosim.cnc.interpolation import PathInterpolator
        from cosim.cnc.part_program import parse_program
        from cosim.cnc.path_follower import PartProgramRun, PathFollower

        mv = scenario.experiments.move
        ix, iy = self.axes
        start = (job.cnc.axes[ix].actual.feedback_position_m,
                 job.cnc.axes[iy].actual.feedback_position_m)
        if not all(math.isfinite(v) for v in start):
            raise CommissioningError("no position from the X and Y drives to start the part "
                                     "program from")
        segments = parse_program(self.text, rapid_feed_m_s=self.rapid_m_s,
                                 limits_m=self.limits or None, start_m=start)
        cycle_s = cycle_ns * 1e-9
        path = PathInterpolator(segments, cycle_s, mv.v_max_m_s, mv.a_max_m_s2, mv.j_max_m_s3,
                                start_m=start)
        follower = PathFollower(path, t0_ns, job.cnc, (ix, iy), (mv.Kv_1_s, mv.Kv_1_s),
                                mv.feedforward, lead_s=LOOP_DELAY_CYCLES * cycle_s,
                                feedback=mv.position_feedback)
        run = PartProgramRun(follower, max(mv.dwell_s, 5.0 / mv.Kv_1_s), cycle_ns)
        what = (f"part program {self.path.name}: {len(segments)} segments, "
                f"{path.duration_s:.3f} s from ({start[0]:.6f}, {start[1]:.6f}) m")
        return run, what
