"""The CNC's per-axis position loops on an interpolated path (a part program).

:class:`PathFollower` is the program of a CNC that runs a part program on several axes at
once: the :class:`~cosim.cnc.interpolation.PathInterpolator` gives the demand of every axis
each bus cycle, and each axis closes its own P position loop with velocity feed-forward, as
:class:`~cosim.cnc.position_loop.PositionLoop` does for one axis:

    v_cmd,i(t_k) = ff · v_d,i(t_k + lead) + Kv,i · (x_d,i(t_s,i) − x_i(t_s,i))

with ``t_s,i`` the instant drive ``i`` latched the position it sent (its last TPDO), so that
demand and actual are compared at one instant. Each axis has its own ``Kv`` (a mismatch
between the axes of a contour is what a circular test shows), and the CSV targets go out in
one RPDO per drive.
"""

from __future__ import annotations

import math

from cosim.cnc.axis_node import CncAxisNode
from cosim.cnc.cyclic import AxisActuals
from cosim.cnc.interpolation import PathInterpolator
from cosim.cnc.position_loop import following_error
from cosim.errors import ScenarioError


class PathFollower:
    """Velocity commands (CSV, m/s) for two axes following an interpolated X–Y path.

    Parameters
    ----------
    path : PathInterpolator
        The demand: X and Y of the part program, m, with time 0 at ``t0_ns``.
    t0_ns : int
        Simulation time at which the path starts, ns.
    cnc : CncAxisNode
        The CNC node; its ``axes[i].actual`` are read each cycle.
    axes : (int, int)
        The CNC axes (drive numbers) that move X and Y.
    Kv_1_s : (float, float)
        Position gain of each axis, 1/s.
    feedforward : float
        Velocity feed-forward fraction (0..1), the same on both axes.
    lead_s : float
        How far ahead the feed-forward velocity is sampled, s.
    feedback : {"scale", "motor"}
        Direct (the linear scale, 0x60E4.1, where the drive sends it, else 0x6064) or
        indirect (motor encoder, 0x6064) position.
    offset_m : (float, float)
        Added to the path's X and Y: the machine position of the program's origin, m.

    Attributes
    ----------
    demand_m : list of float
        Demand of each axis at the instant of its last actual position, m.
    following_error_m : list of float
        Demand minus actual of each axis at that instant, m.
    """

    def __init__(
        self,
        path: PathInterpolator,
        t0_ns: int,
        cnc: CncAxisNode,
        axes: tuple[int, int],
        Kv_1_s: tuple[float, float],
        feedforward: float = 1.0,
        lead_s: float = 0.0,
        feedback: str = "scale",
        offset_m: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        for name, kv in zip(("X", "Y"), Kv_1_s, strict=True):
            if not (math.isfinite(kv) and kv > 0.0):
                raise ScenarioError(f"Kv of axis {name} = {kv!r} 1/s must be > 0")
        if not (math.isfinite(feedforward) and 0.0 <= feedforward <= 1.0):
            raise ScenarioError(f"feedforward = {feedforward!r} must be in 0..1")
        if feedback not in ("scale", "motor"):
            raise ScenarioError(f"feedback = {feedback!r} must be 'scale' or 'motor'")
        self.path = path
        self.t0_ns = t0_ns
        self.cnc = cnc
        self.axes = axes
        self.Kv = Kv_1_s
        self.ff = feedforward
        self.lead_s = lead_s
        self.use_scale = feedback == "scale"
        self.offset_m = offset_m
        x0, y0, _, _ = path.at(0.0)
        self.demand_m = [x0 + offset_m[0], y0 + offset_m[1]]
        self.following_error_m = [0.0, 0.0]

    @property
    def end_ns(self) -> int:
        """Simulation time at which the path ends, ns."""
        return self.t0_ns + math.ceil(self.path.duration_s * 1e9)

    def demand_at(self, t_s: float) -> tuple[float, float]:
        """Demand of X and Y at simulation time ``t_s``, m (machine coordinates)."""
        x, y, _, _ = self.path.at(t_s - self.t0_ns * 1e-9)
        return x + self.offset_m[0], y + self.offset_m[1]

    def __call__(self, time_ns: int, actual: AxisActuals) -> tuple[float, float]:
        """The velocity command of each axis for the cycle at ``time_ns``, m/s."""
        t_cmd = (time_ns - self.t0_ns) * 1e-9 + self.lead_s
        at = self.path.at
        _, _, vx, vy = at(t_cmd)
        v_ff = (vx, vy)
        t_last = math.nan
        dx = dy = math.nan
        out = [0.0, 0.0]
        for j in range(2):
            a = self.cnc.axes[self.axes[j]].actual
            x = a.feedback_position_m if self.use_scale else a.position_m
            if a.time_s != t_last:  # both drives latch at the same SYNC: one evaluation
                t_last = a.time_s
                dx, dy, _, _ = at(a.time_s - self.t0_ns * 1e-9)
            d = (dx, dy)[j] + self.offset_m[j]
            self.demand_m[j] = d
            err = following_error(d, x)
            self.following_error_m[j] = err
            out[j] = self.ff * v_ff[j] + self.Kv[j] * err
        return out[0], out[1]


class PartProgramRun:
    """A part program as the program of ``cosim cnc``: the X–Y path of
    :class:`PathFollower`, with what the job's report needs (a
    :class:`~cosim.cnc.plan.CncProgram`: the first axis's demand, the program as one "move").

    Parameters
    ----------
    follower : PathFollower
        The path and the axes' loops.
    settle_s : float
        Time run after the path's end (the axes settle on its end point), s.
    cycle_ns : int
        Bus cycle, ns.
    """

    def __init__(self, follower: PathFollower, settle_s: float, cycle_ns: int) -> None:
        self.follower = follower
        self.cycle_ns = cycle_ns
        self.move_ns = math.ceil((follower.path.duration_s + settle_s) * 1e9 / cycle_ns) * \
            cycle_ns
        self.moves_done = 0
        self.demand_m = follower.demand_m[0]

    def cycles_for(self, moves: int) -> int:
        """Bus cycles of the program run ``moves`` times (only once is run: the program
        ends where it ends)."""
        return self.move_ns // self.cycle_ns

    def __call__(self, t_ns: int, actual: AxisActuals) -> tuple[float, float]:
        out = self.follower(t_ns, actual)
        self.demand_m = self.follower.demand_m[0]
        if t_ns >= self.follower.end_ns:
            self.moves_done = 1
        return out

    def demand_at(self, t_s: float) -> float:
        """The first axis's demand at simulation time ``t_s``, m."""
        if not math.isfinite(t_s):
            return self.demand_m
        return self.follower.demand_at(t_s)[0]

    @property
    def target_m(self) -> float:
        """The first axis's end point, m."""
        x, _, _, _ = self.follower.path.at(self.follower.path.duration_s)
        return x + self.follower.offset_m[0]
