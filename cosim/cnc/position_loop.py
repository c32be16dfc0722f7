"""The CNC position loop: interpolator demand, P control with velocity feed-forward.

The loop runs once per bus cycle in the CNC and commands a velocity (CiA 402 CSV target
0x60FF) to the drive's velocity loop:

    v_cmd(t_k) = ff · v_d(t_k + lead) + Kv · (x_d(t_s) − x(t_s))

where ``t_s`` is the time at which the drive latched the actual position it sent (the
TPDO of the last SYNC), so that demand and actual position are compared at the same
instant: that difference is the following error the CNC reports. The feed-forward velocity
is taken ``lead`` seconds ahead, to make up for the one-cycle transport delay of the bus and
the lag of the velocity loop (the usual dead-time compensation of a CNC's feed-forward).
"""

from __future__ import annotations

import math

from cosim.cnc.cyclic import AxisActuals
from cosim.cnc.profile import JerkLimitedProfile
from cosim.errors import ScenarioError


def following_error(demand_m: float, actual_m: float) -> float:
    """The following error: the demand at the instant the drive latched the actual position
    minus that position, m. The one definition of the position loop, the CNC job's and the
    commissioning session's recorded signal, ``summary.json`` and the report (works on
    arrays as well)."""
    return demand_m - actual_m


class PositionLoop:
    """A P position loop with velocity feed-forward following a jerk-limited profile.

    Parameters
    ----------
    profile : JerkLimitedProfile
        The demand, in table metres, with time 0 at ``t0_ns``.
    t0_ns : int
        Simulation time at which the profile starts, ns.
    Kv_1_s : float
        Position gain, 1/s.
    feedforward : float
        Velocity feed-forward fraction (0..1).
    lead_s : float
        How far ahead the feed-forward velocity is sampled, s.
    feedback : {"scale", "motor"}
        Direct (linear scale, 0x60E4.1) or indirect (motor encoder, 0x6064) position.

    Attributes
    ----------
    demand_m : float
        Demand at the instant of the last actual position, m.
    following_error_m : float
        Demand minus actual at that instant, m.
    """

    def __init__(
        self,
        profile: JerkLimitedProfile,
        t0_ns: int,
        Kv_1_s: float,
        feedforward: float = 1.0,
        lead_s: float = 0.0,
        feedback: str = "scale",
    ) -> None:
        if not (math.isfinite(Kv_1_s) and Kv_1_s > 0):
            raise ScenarioError(f"Kv_1_s = {Kv_1_s!r} must be > 0")
        if feedback not in ("scale", "motor"):
            raise ScenarioError(f"feedback = {feedback!r} must be 'scale' or 'motor'")
        self.profile = profile
        self.t0_ns = t0_ns
        self.Kv = Kv_1_s
        self.ff = feedforward
        self.lead_s = lead_s
        self.use_scale = feedback == "scale"
        self.demand_m = profile.at(0.0)[0]
        self.following_error_m = 0.0

    def __call__(self, time_ns: int, actual: AxisActuals) -> float:
        """Velocity command for the cycle at ``time_ns``, m/s."""
        x = actual.scale_position_m if self.use_scale else actual.position_m
        t_meas = actual.time_s - self.t0_ns * 1e-9
        t_cmd = (time_ns - self.t0_ns) * 1e-9 + self.lead_s
        at = self.profile.at
        self.demand_m = at(t_meas)[0]
        self.following_error_m = following_error(self.demand_m, x)
        return self.ff * at(t_cmd)[1] + self.Kv * self.following_error_m
