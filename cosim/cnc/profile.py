"""Jerk-limited (7-segment S-curve) point-to-point motion profile for the interpolator.

The move from rest to rest is split into seven segments of constant jerk
``(+j, 0, −j, 0, −j, 0, +j)·j_max``: jerk-up, constant acceleration, jerk-down, cruise,
and the mirror image for braking (e.g. Biagiotti & Melchiorri, *Trajectory Planning for
Automatic Machines and Robots*, §3.4, for the symmetric rest-to-rest case). When the
distance is too short for ``v_max`` the peak velocity is lowered; when ``v_max`` (or the
distance) is too small for ``a_max`` the constant-acceleration segments vanish.

Positions, velocities and accelerations are evaluated in closed form (cubic per
segment), so sampling at any period does not accumulate error; the end state is exactly
``end_m`` at rest.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cosim.errors import ScenarioError

__all__ = ["JerkLimitedProfile"]


def _check_limit(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ScenarioError(f"{name} = {value} must be positive and finite")
    return v


@dataclass(frozen=True)
class JerkLimitedProfile:
    """A rest-to-rest S-curve move from ``start_m`` to ``end_m``.

    Parameters
    ----------
    start_m, end_m : float
        Start and end position, m (any order: the move may be negative).
    v_max_m_s : float
        Velocity limit, m/s (> 0).
    a_max_m_s2 : float
        Acceleration (and deceleration) limit, m/s² (> 0).
    j_max_m_s3 : float
        Jerk limit, m/s³ (> 0).

    Raises
    ------
    cosim.errors.ScenarioError
        If a position is not finite or a limit is not positive and finite; the message
        names the value.

    Attributes
    ----------
    duration_s : float
        Total move time, s (0 for a zero-length move).
    v_peak_m_s, a_peak_m_s2 : float
        Reached peak velocity and acceleration magnitudes.
    segment_durations_s : tuple of float
        Durations of the seven segments, s.
    """

    start_m: float
    end_m: float
    v_max_m_s: float
    a_max_m_s2: float
    j_max_m_s3: float
    duration_s: float = field(init=False)
    v_peak_m_s: float = field(init=False)
    a_peak_m_s2: float = field(init=False)
    segment_durations_s: tuple[float, ...] = field(init=False)
    _t0: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _state0: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _jerk: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _t0_list: list[float] = field(init=False, repr=False, compare=False)
    _state0_list: list[tuple[float, ...]] = field(init=False, repr=False, compare=False)
    _jerk_list: list[float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("start_m", "end_m"):
            if not math.isfinite(float(getattr(self, name))):
                raise ScenarioError(f"{name} = {getattr(self, name)} must be finite")
        v = _check_limit("v_max_m_s", self.v_max_m_s)
        a = _check_limit("a_max_m_s2", self.a_max_m_s2)
        j = _check_limit("j_max_m_s3", self.j_max_m_s3)
        dist = abs(float(self.end_m) - float(self.start_m))

        # Peak velocity: v_max if the distance allows, else the largest v with
        # v·T_a(v) = dist, T_a(v) the time to accelerate from 0 to v (accel + decel
        # distance of a symmetric rest-to-rest move is v·T_a).
        def accel_time(vp: float) -> tuple[float, float]:
            """(jerk-phase time T_j, total acceleration time T_a) to reach vp from 0."""
            if vp * j >= a * a:
                return a / j, vp / a + a / j
            tj = math.sqrt(vp / j)
            return tj, 2.0 * tj

        tj, ta = accel_time(v)
        if dist >= v * ta:
            vp = v
        else:
            # Case with a constant-acceleration phase: vp²/a + vp·a/j − dist = 0.
            vp = 0.5 * a * (-a / j + math.sqrt((a / j) ** 2 + 4.0 * dist / a))
            if vp * j < a * a:
                # No constant-acceleration phase: 2·vp·sqrt(vp/j) = dist.
                vp = (dist * dist * j / 4.0) ** (1.0 / 3.0)
            tj, ta = accel_time(vp)
        tc = ta - 2.0 * tj  # constant-acceleration time
        tv = (dist - vp * ta) / vp if vp > 0 else 0.0  # cruise time
        tc = max(tc, 0.0)
        tv = max(tv, 0.0)
        durations = (tj, tc, tj, tv, tj, tc, tj) if dist > 0 else (0.0,) * 7
        sgn = 1.0 if self.end_m >= self.start_m else -1.0
        jerk = sgn * j * np.array([1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0])

        # Closed-form state (p, v, a) at each segment start.
        t0 = np.zeros(7)
        state0 = np.zeros((7, 3))
        pos, vel, acc, t = float(self.start_m), 0.0, 0.0, 0.0
        for i, (d, jk) in enumerate(zip(durations, jerk, strict=True)):
            t0[i] = t
            state0[i] = (pos, vel, acc)
            pos = pos + vel * d + acc * d * d / 2.0 + jk * d**3 / 6.0
            vel = vel + acc * d + jk * d * d / 2.0
            acc = acc + jk * d
            t += d
        a_peak = j * tj if dist > 0 else 0.0
        object.__setattr__(self, "duration_s", float(t))
        object.__setattr__(self, "v_peak_m_s", float(vp if dist > 0 else 0.0))
        object.__setattr__(self, "a_peak_m_s2", float(a_peak))
        object.__setattr__(self, "segment_durations_s", tuple(float(d) for d in durations))
        object.__setattr__(self, "_t0", t0)
        object.__setattr__(self, "_state0", state0)
        object.__setattr__(self, "_jerk", jerk)
        # plain-float copies for :meth:`at`
        object.__setattr__(self, "_t0_list", [float(x) for x in t0])
        object.__setattr__(self, "_state0_list", [tuple(float(x) for x in row) for row in state0])
        object.__setattr__(self, "_jerk_list", [float(x) for x in jerk])

    @property
    def distance_m(self) -> float:
        """Signed move distance ``end_m − start_m``, m."""
        return float(self.end_m) - float(self.start_m)

    def sample(
        self, t_s: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
               NDArray[np.float64]]:
        """Position, velocity, acceleration and jerk at times ``t_s`` (s from the start).

        Before 0 the axis is at ``start_m``; from ``duration_s`` on it is at ``end_m`` at
        rest (jerk 0). At a segment boundary the jerk of the following segment is given.

        Returns
        -------
        (pos_m, vel_m_s, acc_m_s2, jerk_m_s3) : tuple of ndarray
            Same shape as ``t_s``.

        Raises
        ------
        cosim.errors.ScenarioError
            If a time is not finite.
        """
        t = np.asarray(t_s, dtype=float)
        if not np.all(np.isfinite(t)):
            raise ScenarioError("t_s holds a non-finite time")
        tt = np.clip(t, 0.0, self.duration_s)
        idx = np.clip(np.searchsorted(self._t0, tt, side="right") - 1, 0, 6)
        dt = tt - self._t0[idx]
        p0, v0, a0 = self._state0[idx, 0], self._state0[idx, 1], self._state0[idx, 2]
        jk = self._jerk[idx]
        pos = p0 + v0 * dt + a0 * dt * dt / 2.0 + jk * (dt * dt * dt) / 6.0
        vel = v0 + a0 * dt + jk * dt * dt / 2.0
        acc = a0 + jk * dt
        done = t >= self.duration_s
        before = t < 0.0
        pos = np.where(done, float(self.end_m), np.where(before, float(self.start_m), pos))
        vel = np.where(done | before, 0.0, vel)
        acc = np.where(done | before, 0.0, acc)
        jerk = np.where(done | before, 0.0, jk)
        return pos, vel, acc, jerk

    def at(self, t_s: float) -> tuple[float, float, float, float]:
        """Position, velocity, acceleration and jerk at one time ``t_s`` (s from the start).

        The per-cycle path of the CNC's position loop: the same closed form as
        :meth:`sample` (the same values, bit for bit), in plain floats, without NumPy's
        per-call overhead (about 15 µs a call against 1 µs).

        Raises
        ------
        cosim.errors.ScenarioError
            If ``t_s`` is not finite.
        """
        t = float(t_s)
        if not math.isfinite(t):
            raise ScenarioError(f"t_s = {t_s!r} is not a finite time")
        if t >= self.duration_s:
            return float(self.end_m), 0.0, 0.0, 0.0
        if t < 0.0:
            return float(self.start_m), 0.0, 0.0, 0.0
        t0 = self._t0_list
        i = min(max(bisect.bisect_right(t0, t) - 1, 0), 6)
        dt = t - t0[i]
        p0, v0, a0 = self._state0_list[i]
        jk = self._jerk_list[i]
        pos = p0 + v0 * dt + a0 * dt * dt / 2.0 + jk * (dt * dt * dt) / 6.0
        vel = v0 + a0 * dt + jk * dt * dt / 2.0
        acc = a0 + jk * dt
        return pos, vel, acc, jk

    def sample_period(
        self, period_ns: int, *, extra_ns: int = 0
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
               NDArray[np.float64], NDArray[np.float64]]:
        """Sample the move on an integer-ns grid ``t = n·period_ns`` (docs/architecture.md "Time").

        Parameters
        ----------
        period_ns : int
            Sample period, ns (> 0), e.g. the 1 ms bus cycle.
        extra_ns : int
            Extra time after the end of the move to keep sampling (settling), ns (>= 0).

        Returns
        -------
        (t_ns, pos_m, vel_m_s, acc_m_s2, jerk_m_s3)
            ``t_ns`` runs from 0 to the first grid point at or after
            ``duration + extra_ns``.

        Raises
        ------
        cosim.errors.ScenarioError
            If ``period_ns`` is not a positive integer or ``extra_ns`` is negative.
        """
        if isinstance(period_ns, bool) or not isinstance(period_ns, (int, np.integer)) \
                or period_ns <= 0:
            raise ScenarioError(f"period_ns = {period_ns!r} must be a positive integer")
        if isinstance(extra_ns, bool) or not isinstance(extra_ns, (int, np.integer)) \
                or extra_ns < 0:
            raise ScenarioError(f"extra_ns = {extra_ns!r} must be an integer >= 0")
        total_ns = math.ceil(self.duration_s * 1e9 - 1e-3) + int(extra_ns)
        n = -(-total_ns // int(period_ns))  # ceil division in integers
        t_ns = np.arange(n + 1, dtype=np.int64) * int(period_ns)
        pos, vel, acc, jerk = self.sample(t_ns * 1e-9)
        return t_ns, pos, vel, acc, jerk
