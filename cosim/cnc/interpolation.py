"""Path interpolation of a parsed part program for two axes X–Y, with look-ahead.

The segments of :func:`cosim.cnc.part_program.parse_program` are followed at a
jerk-limited path speed ``ṡ(t)``; the per-axis demand is the segment's geometry at the path
length ``s(t)``:

    x_d = p_x(s),  v_x,d = p_x'(s)·ṡ   (and the same for y)

for the CNC's per-axis position loops with velocity feed-forward.

Path-speed profile
------------------
Consecutive motion segments whose junction the corner rule below does not limit (tangent
and curvature continuous: collinear lines, the quadrants of one circle) and whose limits
agree form a *block* sharing one jerk-limited profile over the block's length; so a line
cut into many short segments is run as if it were one. Each block's profile runs from its
start speed ``v_s`` up to a cruise speed ``v_c``, cruises, and comes down to its end speed
``v_e``. A speed change from ``v0`` to ``v1`` (zero path acceleration at both ends) is an
S-curve of jerk ``+j, 0, −j``: the acceleration half of
:class:`cosim.cnc.profile.JerkLimitedProfile` (which is this profile for
``v_s = v_e = 0``), here with non-zero end speeds. Its distance is ``(v0 + v1)/2·T`` with
``T = |Δv|/a + a/j`` if ``|Δv|·j ≥ a²``, else ``2·sqrt(|Δv|/j)``. All states are evaluated
in closed form (cubic per piece, each piece from its own start state): nothing is
integrated cycle by cycle, and a segment ends exactly at its programmed end point (a 360°
circle closes to the rounding of ``cos``/``sin``, far below 1e-9 m).

Limits per segment, from the per-axis limits ``v_max``, ``a_max``, ``j_max``:

* Line with unit direction ``u``: path speed ≤ ``min(F, min_i v_i/|u_i|)``, path
  acceleration ≤ ``min_i a_i/|u_i|``, path jerk ≤ ``min_i j_i/|u_i|``; each axis then
  stays within its own limits exactly.
* Arc of radius ``R`` (limits: the smaller of the two axes'): the centripetal
  acceleration ``v²/R ≤ a/2`` and the tangential one ``≤ sqrt(3)/2·a``, so the acceleration
  vector ``sqrt(a_t² + a_n²) ≤ a``; the axis jerk on an arc is bounded by
  ``|j_t| + v³/R² + 3·v·a_t/R``, and the arc's speed, tangential acceleration and path
  jerk are chosen with ``v³/R² ≤ j/4``, ``3·v·a_t/R ≤ j/4``, ``|j_t| ≤ j − both``.

Junctions (look-ahead)
----------------------
The path speed at a junction of two blocks is the largest ``v`` that satisfies three
conditions: the speed limits of both segments; the reachability of the neighbours (a
backward pass from the program end then a forward pass from its start, each block
able to change its speed within its length); and the corner rule below. The program
starts and ends at rest, and so does each dwell.

Corner rule: the per-axis velocity and acceleration jump at the interpolation cycle
``T``. At a junction where the tangent turns from ``t1`` to ``t2`` (a corner) or the
curvature vector changes from ``k1`` to ``k2`` (line to arc, arc to arc), axis ``i`` sees
at the speed ``v`` a velocity step ``v·|t2_i − t1_i|`` and an acceleration step
``v²·|k2_i − k1_i|`` (the path acceleration is zero at a junction). Sampled at ``T``, a
velocity step shows as an acceleration of up to ``Δv/T`` and a jerk of up to ``Δv/T²`` in
one cycle; an acceleration step as a jerk of up to ``Δa/T``. The junction speed is limited
so that

    v·|Δt_i|/T² + v²·|Δk_i|/T ≤ j_i    and    v·|Δt_i|/T + v²·|Δk_i| ≤ a_i

for both axes (the usual "velocity jump within one interpolation cycle" rule of CNCs
that blend blocks without rounding, here sized so that even the sampled jerk of the jump
alone stays within ``j_max``). For a 90° corner ``|Δt_i| = 1`` for both axes, so
``v ≤ j·T²`` (0.05 mm/s at ``j = 50 m/s³``, ``T = 1 ms``): effectively an exact stop;
tangent-continuous junctions of equal curvature (a circle from four quadrant arcs) are not
limited. Consequence, stated for the tests: within a segment the axis accelerations and
jerks stay within the limits in continuous time; in the cycles around a junction the
finite-difference jerk of the sampled demand may reach ``2·j_max`` (the jump and the
neighbouring segment's own jerk phase) and the acceleration ``a_max`` plus ``j_max·T``.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cosim.cnc.part_program import Arc, Dwell, Line, Segment
from cosim.errors import ScenarioError

__all__ = ["PathInterpolator", "PathSample", "SegmentPlan", "speed_change"]


def _groups(keys: NDArray[np.int64]) -> list[tuple[int, NDArray[np.int64]]]:
    """(key, indices) for each distinct key, indices in ascending order."""
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    uniq, first = np.unique(sorted_keys, return_index=True)
    bounds = [*first.tolist(), keys.size]
    return [(int(u), order[bounds[q]:bounds[q + 1]]) for q, u in enumerate(uniq)]

#: Consecutive segments whose end and start differ by more than this (m) are refused.
CONTINUITY_TOL_M = 1e-9
_BISECT_ITER = 200


def speed_change(v0: float, v1: float, a: float, j: float) -> tuple[float, float]:
    """Duration and distance of a jerk-limited speed change at zero end accelerations.

    Parameters
    ----------
    v0, v1 : float
        Start and end speed, m/s (>= 0).
    a, j : float
        Acceleration limit, m/s², and jerk limit, m/s³ (> 0).

    Returns
    -------
    (duration_s, distance_m) : tuple of float
    """
    dv = abs(v1 - v0)
    if dv == 0.0:
        return 0.0, 0.0
    t = dv / a + a / j if dv * j >= a * a else 2.0 * math.sqrt(dv / j)
    return t, 0.5 * (v0 + v1) * t


def _reach(v0: float, length: float, a: float, j: float, v_cap: float) -> float:
    """Largest v in [v0, v_cap] reachable from v0 (by a speed change) within ``length``."""
    if v_cap <= v0:
        return v_cap
    if speed_change(v0, v_cap, a, j)[1] <= length:
        return v_cap
    lo, hi = v0, v_cap
    for _ in range(_BISECT_ITER):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if speed_change(v0, mid, a, j)[1] <= length:
            lo = mid
        else:
            hi = mid
    return lo


def _cruise(vs: float, ve: float, length: float, a: float, j: float, v_cap: float) -> float:
    """Largest cruise speed in [max(vs, ve), v_cap] that fits the segment."""
    lo = max(vs, ve)

    def fits(v: float) -> bool:
        return speed_change(vs, v, a, j)[1] + speed_change(v, ve, a, j)[1] <= length

    if v_cap <= lo:
        return lo
    if fits(v_cap):
        return v_cap
    hi = v_cap
    for _ in range(_BISECT_ITER):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if fits(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _ramp(v0: float, v1: float, a: float, j: float) -> list[tuple[float, float]]:
    """(duration, jerk) pieces of the S-curve speed change from v0 to v1."""
    dv = v1 - v0
    if dv == 0.0:
        return []
    sgn = 1.0 if dv > 0.0 else -1.0
    dv = abs(dv)
    if dv * j >= a * a:
        tj, ta = a / j, dv / a - a / j
    else:
        tj, ta = math.sqrt(dv / j), 0.0
    return [(tj, sgn * j), (ta, 0.0), (tj, -sgn * j)]


def _per_axis(name: str, value: float | Sequence[float]) -> tuple[float, float]:
    vals = (value, value) if isinstance(value, (int, float)) else tuple(value)
    if len(vals) != 2:
        raise ScenarioError(f"{name} = {value!r} must be a number or (x, y)")
    out = (float(vals[0]), float(vals[1]))
    for v in out:
        if not (math.isfinite(v) and v > 0.0):
            raise ScenarioError(f"{name} = {value!r} must be positive and finite")
    return out


@dataclass(frozen=True)
class _Geometry:
    """A motion segment's geometry as functions of the local path length."""

    segment: Line | Arc
    length: float
    start: NDArray[np.float64]
    end: NDArray[np.float64]
    # line
    u: NDArray[np.float64]
    # arc
    centre: NDArray[np.float64]
    r_s: float
    r_e: float
    phi0: float
    sweep: float

    @staticmethod
    def of(seg: Line | Arc) -> _Geometry:
        start = np.array(seg.start, dtype=float)
        end = np.array(seg.end, dtype=float)
        if isinstance(seg, Line):
            length = seg.length_m
            return _Geometry(seg, length, start, end, (end - start) / length,
                             np.zeros(2), 0.0, 0.0, 0.0, 0.0)
        return _Geometry(seg, seg.length_m, start, end, np.zeros(2),
                         np.array(seg.centre, dtype=float), seg.radius_m, seg.end_radius_m,
                         seg.start_angle_rad, seg.sweep_rad)

    @property
    def is_arc(self) -> bool:
        return isinstance(self.segment, Arc)

    def derivs(
        self, s: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Position p(s), dp/ds and d²p/ds², each of shape (n, 2)."""
        s = np.clip(s, 0.0, self.length)
        if not self.is_arc:
            p = self.start[None, :] + s[:, None] * self.u[None, :]
            p[s >= self.length] = self.end
            d1 = np.broadcast_to(self.u, p.shape).copy()
            return p, d1, np.zeros_like(p)
        frac = s / self.length
        phi = self.phi0 + self.sweep * frac
        r = self.r_s + (self.r_e - self.r_s) * frac
        dphi = self.sweep / self.length
        dr = (self.r_e - self.r_s) / self.length
        er = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        ephi = np.stack([-np.sin(phi), np.cos(phi)], axis=1)
        p = self.centre[None, :] + r[:, None] * er
        p[s >= self.length] = self.end
        d1 = dr * er + (r * dphi)[:, None] * ephi
        d2 = (2.0 * dr * dphi) * ephi - (r * dphi * dphi)[:, None] * er
        return p, d1, d2

    def point(self, s: float) -> tuple[float, float, float, float]:
        """Position and dp/ds at one path length, in plain floats (as :meth:`derivs`)."""
        if s >= self.length:
            s = self.length
        elif s < 0.0:
            s = 0.0
        if not self.is_arc:
            ux, uy = float(self.u[0]), float(self.u[1])
            if s >= self.length:
                return float(self.end[0]), float(self.end[1]), ux, uy
            return float(self.start[0]) + s * ux, float(self.start[1]) + s * uy, ux, uy
        frac = s / self.length
        phi = self.phi0 + self.sweep * frac
        r = self.r_s + (self.r_e - self.r_s) * frac
        dphi = self.sweep / self.length
        dr = (self.r_e - self.r_s) / self.length
        c, sn = math.cos(phi), math.sin(phi)
        d1x = dr * c - r * dphi * sn
        d1y = dr * sn + r * dphi * c
        if s >= self.length:
            return float(self.end[0]), float(self.end[1]), d1x, d1y
        return float(self.centre[0]) + r * c, float(self.centre[1]) + r * sn, d1x, d1y

    def tangent_curvature(self, at_end: bool) -> tuple[NDArray[np.float64],
                                                       NDArray[np.float64]]:
        """Unit tangent and curvature vector (d²p/ds² of the unit-speed curve) at an end."""
        _, d1, d2 = self.derivs(np.array([self.length if at_end else 0.0]))
        t = d1[0] / np.linalg.norm(d1[0])
        return t, d2[0] / float(np.dot(d1[0], d1[0]))


@dataclass(frozen=True)
class SegmentPlan:
    """The planned path-speed profile of one segment.

    Attributes
    ----------
    segment : Line, Arc or Dwell
        The part-program segment.
    t_start_s, duration_s : float
        Start time from the program start and duration, s.
    s_start_m, length_m : float
        Path length from the program start to the segment, and the segment's length, m.
    v_start_m_s, v_cruise_m_s, v_end_m_s : float
        Path speeds at the start, in the cruise and at the end, m/s.
    v_limit_m_s : float
        The segment's path speed limit (feed and axis limits), m/s.
    a_limit_m_s2, j_limit_m_s3 : float
        Path (tangential) acceleration and jerk limits of its block, m/s², m/s³.
    block : int
        Index of the block of tangent- and curvature-continuous segments with equal limits
        that shares one speed profile (``v_cruise_m_s`` is the block's cruise speed).
    """

    segment: Segment
    t_start_s: float
    duration_s: float
    s_start_m: float
    length_m: float
    v_start_m_s: float
    v_cruise_m_s: float
    v_end_m_s: float
    v_limit_m_s: float
    a_limit_m_s2: float
    j_limit_m_s3: float
    block: int


@dataclass(frozen=True)
class PathSample:
    """Interpolated demand at a set of times (arrays of one shape).

    Attributes
    ----------
    t_s : ndarray
        Time from the program start, s.
    x_m, y_m : ndarray
        Demand positions, m.
    vx_m_s, vy_m_s : ndarray
        Demand velocities (for the velocity feed-forward), m/s.
    ax_m_s2, ay_m_s2 : ndarray
        Demand accelerations, m/s².
    s_m, v_path_m_s : ndarray
        Path length from the program start, m, and path speed, m/s.
    line_no : ndarray of int
        Source line of the segment being executed (of the last one after the end).
    """

    t_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    vx_m_s: NDArray[np.float64]
    vy_m_s: NDArray[np.float64]
    ax_m_s2: NDArray[np.float64]
    ay_m_s2: NDArray[np.float64]
    s_m: NDArray[np.float64]
    v_path_m_s: NDArray[np.float64]
    line_no: NDArray[np.int64]


class PathInterpolator:
    """Jerk-limited path interpolation of part-program segments with look-ahead.

    Parameters
    ----------
    segments : sequence of Line, Arc, Dwell
        The parsed program (consecutive motion segments must join within 1 nm).
    cycle_s : float
        Interpolation (bus) cycle, s (> 0), e.g. 1e-3; sizes the corner rule and the grid
        of :meth:`trajectory`.
    v_max_m_s, a_max_m_s2, j_max_m_s3 : float or (float, float)
        Per-axis velocity, acceleration and jerk limits (one value for both axes, or
        (x, y)), m/s, m/s², m/s³. The programmed feed further limits the path speed.
    start_m : (float, float), optional
        Position before the first segment, m (default: the first motion segment's start,
        or (0, 0) for a program without motion).

    Raises
    ------
    cosim.errors.ScenarioError
        If a limit is not positive and finite, or segments do not join; the message names
        the source line.

    Attributes
    ----------
    duration_s : float
        Time to run the whole program, s.
    plans : tuple of SegmentPlan
        The per-segment profiles, in program order.
    """

    def __init__(
        self,
        segments: Sequence[Segment],
        cycle_s: float,
        v_max_m_s: float | Sequence[float],
        a_max_m_s2: float | Sequence[float],
        j_max_m_s3: float | Sequence[float],
        start_m: tuple[float, float] | None = None,
    ) -> None:
        if not (math.isfinite(cycle_s) and cycle_s > 0.0):
            raise ScenarioError(f"cycle_s = {cycle_s!r} must be positive and finite")
        self.cycle_s = float(cycle_s)
        self.v_max = _per_axis("v_max_m_s", v_max_m_s)
        self.a_max = _per_axis("a_max_m_s2", a_max_m_s2)
        self.j_max = _per_axis("j_max_m_s3", j_max_m_s3)
        segs = list(segments)
        motion = [s for s in segs if not isinstance(s, Dwell)]
        if start_m is None:
            start_m = motion[0].start if motion else (0.0, 0.0)
        pos = (float(start_m[0]), float(start_m[1]))
        for s in motion:
            if math.hypot(s.start[0] - pos[0], s.start[1] - pos[1]) > CONTINUITY_TOL_M:
                raise ScenarioError(f"segment of line {s.line_no} starts at {s.start}, not "
                                    f"at the previous end {pos}")
            if not (math.isfinite(s.feed_m_s) and s.feed_m_s > 0.0):
                raise ScenarioError(f"segment of line {s.line_no}: feed {s.feed_m_s!r} "
                                    f"must be > 0")
            pos = s.end
        self.start_m = (float(start_m[0]), float(start_m[1]))
        self._segments = segs
        self._plan()

    # ------------------------------------------------------------------ planning
    def _limits(self, g: _Geometry) -> tuple[float, float, float]:
        seg = g.segment
        if not g.is_arc:
            au = np.abs(g.u)
            v = min([seg.feed_m_s] + [self.v_max[i] / au[i] for i in (0, 1) if au[i] > 0])
            a = min(self.a_max[i] / au[i] for i in (0, 1) if au[i] > 0)
            j = min(self.j_max[i] / au[i] for i in (0, 1) if au[i] > 0)
            return v, a, j
        r = min(g.r_s, g.r_e)
        a_ax, j_ax = min(self.a_max), min(self.j_max)
        v = min(seg.feed_m_s, min(self.v_max), math.sqrt(0.5 * a_ax * r),
                (0.25 * j_ax * r * r) ** (1.0 / 3.0))
        a_t = math.sqrt(0.75) * a_ax
        if 3.0 * v * a_t / r > 0.25 * j_ax:
            a_t = 0.25 * j_ax * r / (3.0 * v)
        j_t = j_ax - v**3 / (r * r) - 3.0 * v * a_t / r
        return v, a_t, j_t

    def _corner(self, g1: _Geometry, g2: _Geometry) -> float:
        t1, k1 = g1.tangent_curvature(at_end=True)
        t2, k2 = g2.tangent_curvature(at_end=False)
        T = self.cycle_s
        v = math.inf
        for i in (0, 1):
            dt = abs(float(t2[i] - t1[i]))
            dk = abs(float(k2[i] - k1[i]))
            for (b, c), lim in (((dt / T**2, dk / T), self.j_max[i]),
                                ((dt / T, dk), self.a_max[i])):
                # largest v >= 0 with c·v² + b·v <= lim
                if c > 1e-12 * (b + 1.0):
                    root = (-b + math.sqrt(b * b + 4.0 * c * lim)) / (2.0 * c)
                elif b > 0.0:
                    root = lim / b
                else:
                    root = math.inf
                v = min(v, root)
        return v

    def _plan(self) -> None:
        segs = self._segments
        geo: list[_Geometry | None] = [None if isinstance(s, Dwell) else _Geometry.of(s)
                                       for s in segs]
        n = len(segs)
        lim = [self._limits(g) if g is not None else (0.0, 1.0, 1.0) for g in geo]

        # Blocks: runs of motion segments whose junctions the corner rule does not limit
        # (tangent and curvature continuous) and whose limits agree; one profile each.
        blocks: list[list[int]] = []
        corner: list[float] = [0.0] * (n + 1)  # junction k sits before segment k
        for k in range(n):
            g = geo[k]
            prev = geo[k - 1] if k > 0 else None
            if g is not None and prev is not None:
                corner[k] = min(lim[k - 1][0], lim[k][0], self._corner(prev, g))
                same = all(math.isclose(p, q, rel_tol=1e-9)
                           for p, q in zip(lim[k - 1], lim[k], strict=True))
                if same and corner[k] >= lim[k][0] * (1.0 - 1e-12) and blocks:
                    blocks[-1].append(k)
                    continue
            blocks.append([k])
        nb = len(blocks)
        lengths = [g.length if g is not None else 0.0 for g in geo]
        b_len = [sum(lengths[k] for k in blk) for blk in blocks]
        b_lim = [tuple(min(lim[k][c] for k in blk) for c in range(3)) for blk in blocks]
        b_motion = [geo[blk[0]] is not None for blk in blocks]
        # block junction speeds, then backward and forward passes (reachability)
        vj = [0.0] * (nb + 1)
        for i in range(1, nb):
            if b_motion[i - 1] and b_motion[i]:
                vj[i] = corner[blocks[i][0]]
        for i in range(nb - 1, -1, -1):
            if b_motion[i]:
                vj[i] = min(vj[i], _reach(vj[i + 1], b_len[i], b_lim[i][1], b_lim[i][2],
                                          vj[i]))
        for i in range(nb):
            if b_motion[i]:
                vj[i + 1] = min(vj[i + 1], _reach(vj[i], b_len[i], b_lim[i][1], b_lim[i][2],
                                                  vj[i + 1]))

        p_t0: list[float] = []
        p_state: list[tuple[float, float, float]] = []
        p_jerk: list[float] = []
        p_block: list[int] = []
        b_t0: list[float] = []
        b_vc: list[float] = []
        b_pieces: list[tuple[int, int]] = []
        t = 0.0
        for i, blk in enumerate(blocks):
            b_t0.append(t)
            first = len(p_t0)
            if not b_motion[i]:
                seg = segs[blk[0]]
                assert isinstance(seg, Dwell)
                p_t0.append(t)
                p_state.append((0.0, 0.0, 0.0))
                p_jerk.append(0.0)
                p_block.append(i)
                b_vc.append(0.0)
                b_pieces.append((first, first + 1))
                t += seg.duration_s
                continue
            v_lim, a, j = b_lim[i]
            vs, ve, length = vj[i], vj[i + 1], b_len[i]
            vc = _cruise(vs, ve, length, a, j, v_lim)
            d1 = speed_change(vs, vc, a, j)[1]
            d2 = speed_change(vc, ve, a, j)[1]
            tc = max((length - d1 - d2) / vc, 0.0) if vc > 0.0 else 0.0
            pieces = [*_ramp(vs, vc, a, j), (tc, 0.0), *_ramp(vc, ve, a, j)]
            sp, v, acc = 0.0, vs, 0.0
            for d, jk in pieces:
                if d <= 0.0:
                    continue
                p_t0.append(t)
                p_state.append((sp, v, acc))
                p_jerk.append(jk)
                p_block.append(i)
                sp = sp + v * d + acc * d * d / 2.0 + jk * d**3 / 6.0
                v = v + acc * d + jk * d * d / 2.0
                acc = acc + jk * d
                t += d
            b_vc.append(vc)
            b_pieces.append((first, len(p_t0)))
        self.duration_s = float(t)
        self._geo = geo
        self._blocks = blocks
        self._p_t0 = np.array(p_t0 + [t], dtype=float)
        self._p_state = np.array(p_state + [(0.0, 0.0, 0.0)], dtype=float).reshape(-1, 3)
        self._p_jerk = np.array(p_jerk + [0.0], dtype=float)
        self._p_block = np.array(p_block + [-1], dtype=np.int64)
        self._end = tuple(float(c) for c in (
            next((s.end for s in reversed(segs) if not isinstance(s, Dwell)), self.start_m)))

        # per-segment view: offsets in the block, start times and speeds at the boundaries
        self._seg_block = [0] * n
        self._seg_off = [0.0] * n
        plans: list[SegmentPlan] = []
        s_total = 0.0
        for i, blk in enumerate(blocks):
            off = 0.0
            lo, hi = b_pieces[i]
            for k in blk:
                self._seg_block[k] = i
                self._seg_off[k] = off
                seg, g = segs[k], geo[k]
                if g is None:
                    assert isinstance(seg, Dwell)
                    plans.append(SegmentPlan(seg, b_t0[i], seg.duration_s, s_total, 0.0, 0.0,
                                             0.0, 0.0, 0.0, 0.0, 0.0, i))
                    continue
                t_a, v_a = self._time_at(lo, hi, off)
                t_b, v_b = self._time_at(lo, hi, off + g.length)
                if k == blk[0]:
                    t_a, v_a = b_t0[i], vj[i]
                if k == blk[-1]:
                    t_b = b_t0[i + 1] if i + 1 < nb else self.duration_s
                    v_b = vj[i + 1]
                plans.append(SegmentPlan(seg, t_a, t_b - t_a, s_total, g.length, v_a,
                                         b_vc[i], v_b, lim[k][0], b_lim[i][1], b_lim[i][2],
                                         i))
                off += g.length
                s_total += g.length
        self.plans = tuple(plans)
        hold: list[tuple[float, float]] = []
        pos = self.start_m
        for blk in blocks:
            hold.append(pos)
            g_last = geo[blk[-1]]
            if g_last is not None:
                pos = (float(g_last.end[0]), float(g_last.end[1]))
        self._b_hold = hold
        self._b_offs = [[self._seg_off[k] for k in blk] for blk in blocks]
        self._p_t0_list = [float(v) for v in self._p_t0]
        self._p_state_list = [tuple(float(c) for c in row) for row in self._p_state]
        self._p_jerk_list = [float(v) for v in self._p_jerk]
        self._p_block_list = [int(v) for v in self._p_block]

    def _time_at(self, lo: int, hi: int, s_target: float) -> tuple[float, float]:
        """Time and path speed at which the block whose pieces are ``lo:hi`` reaches the
        block-local path length ``s_target`` (bisection on the monotone cubic)."""
        s0 = self._p_state[lo:hi, 0]
        i = lo + max(int(np.searchsorted(s0, s_target, side="right")) - 1, 0)
        t0 = float(self._p_t0[i])
        d_hi = float(self._p_t0[i + 1]) - t0
        sp, v, a = (float(c) for c in self._p_state[i])
        jk = float(self._p_jerk[i])

        def s_at(d: float) -> float:
            return sp + v * d + a * d * d / 2.0 + jk * d**3 / 6.0

        d_lo = 0.0
        for _ in range(_BISECT_ITER):
            mid = 0.5 * (d_lo + d_hi)
            if mid <= d_lo or mid >= d_hi:
                break
            if s_at(mid) < s_target:
                d_lo = mid
            else:
                d_hi = mid
        d = 0.5 * (d_lo + d_hi)
        return t0 + d, v + a * d + jk * d * d / 2.0

    @property
    def junction_speeds_m_s(self) -> tuple[float, ...]:
        """Planned path speed at the start of each segment and at the program end, m/s."""
        if not self.plans:
            return (0.0,)
        return tuple([p.v_start_m_s for p in self.plans] + [self.plans[-1].v_end_m_s])

    # ------------------------------------------------------------------ sampling
    def sample(self, t_s: ArrayLike) -> PathSample:
        """The demand at times ``t_s`` (s from the program start, 1-D or scalar).

        Before 0 the demand is the start position at rest; from :attr:`duration_s` on the
        last end point at rest.

        Raises
        ------
        cosim.errors.ScenarioError
            If a time is not finite.
        """
        t = np.atleast_1d(np.asarray(t_s, dtype=float)).ravel()
        if not np.all(np.isfinite(t)):
            raise ScenarioError("t_s holds a non-finite time")
        n = t.size
        x = np.full(n, self.start_m[0])
        y = np.full(n, self.start_m[1])
        vx, vy, ax, ay = (np.zeros(n) for _ in range(4))
        s_glob = np.zeros(n)
        vpath = np.zeros(n)
        line_no = np.zeros(n, dtype=np.int64)
        if self.plans:
            line_no[:] = self.plans[0].segment.line_no
        npieces = self._p_t0.size - 1
        if npieces > 0:
            tt = np.clip(t, 0.0, self.duration_s)
            idx = np.clip(np.searchsorted(self._p_t0, tt, side="right") - 1, 0, npieces - 1)
            dt = tt - self._p_t0[idx]
            s0, v0, a0 = (self._p_state[idx, c] for c in range(3))
            jk = self._p_jerk[idx]
            s = s0 + v0 * dt + a0 * dt * dt / 2.0 + jk * dt**3 / 6.0
            v = v0 + a0 * dt + jk * dt * dt / 2.0
            a = a0 + jk * dt
            blk_idx = self._p_block[idx]
            done = t >= self.duration_s
            before = t < 0.0
            v = np.where(done | before, 0.0, v)
            a = np.where(done | before, 0.0, a)
            blk_idx = np.where(before, -1, blk_idx)
            for i, rows_b in _groups(blk_idx):
                if i < 0:
                    continue
                blk = self._blocks[i]
                g0 = self._geo[blk[0]]
                if g0 is None:
                    x[rows_b], y[rows_b] = self._b_hold[i]
                    s_glob[rows_b] = self.plans[blk[0]].s_start_m
                    line_no[rows_b] = self._segments[blk[0]].line_no
                    continue
                offs = np.array(self._b_offs[i])
                g_last = self._geo[blk[-1]]
                assert g_last is not None
                s_blk = np.where(done[rows_b], offs[-1] + g_last.length, s[rows_b])
                which = np.clip(np.searchsorted(offs, s_blk, side="right") - 1, 0,
                                len(blk) - 1)
                for m, pick in _groups(which):
                    k = blk[m]
                    g = self._geo[k]
                    assert g is not None
                    sel = rows_b[pick]
                    s_loc = np.clip(s_blk[pick] - offs[m], 0.0, g.length)
                    p, d1, d2 = g.derivs(s_loc)
                    vs, as_ = v[sel], a[sel]
                    x[sel], y[sel] = p[:, 0], p[:, 1]
                    vx[sel], vy[sel] = d1[:, 0] * vs, d1[:, 1] * vs
                    ax[sel] = d1[:, 0] * as_ + d2[:, 0] * vs * vs
                    ay[sel] = d1[:, 1] * as_ + d2[:, 1] * vs * vs
                    s_glob[sel] = self.plans[k].s_start_m + s_loc
                    vpath[sel] = vs
                    line_no[sel] = self._segments[k].line_no
            x[done], y[done] = self._end
            if self.plans:
                last = self.plans[-1]
                s_glob[done] = last.s_start_m + last.length_m
                line_no[done] = last.segment.line_no
        return PathSample(t, x, y, vx, vy, ax, ay, s_glob, vpath, line_no)

    def at(self, t_s: float) -> tuple[float, float, float, float]:
        """Demand ``(x_m, y_m, vx_m_s, vy_m_s)`` at one time ``t_s`` (s), for the per-cycle
        position loops.

        The closed form of :meth:`sample` in plain floats (a few µs a call, independent
        of the program length); it agrees with :meth:`sample` to rounding.

        Raises
        ------
        cosim.errors.ScenarioError
            If ``t_s`` is not finite.
        """
        t = float(t_s)
        if not math.isfinite(t):
            raise ScenarioError(f"t_s = {t_s!r} is not a finite time")
        npieces = len(self._p_t0_list) - 1
        if t < 0.0 or npieces == 0:
            return self.start_m[0], self.start_m[1], 0.0, 0.0
        if t >= self.duration_s:
            return float(self._end[0]), float(self._end[1]), 0.0, 0.0
        i = min(max(bisect.bisect_right(self._p_t0_list, t) - 1, 0), npieces - 1)
        dt = t - self._p_t0_list[i]
        s0, v0, a0 = self._p_state_list[i]
        jk = self._p_jerk_list[i]
        s = s0 + v0 * dt + a0 * dt * dt / 2.0 + jk * dt**3 / 6.0
        v = v0 + a0 * dt + jk * dt * dt / 2.0
        b = self._p_block_list[i]
        blk = self._blocks[b]
        if self._geo[blk[0]] is None:
            hx, hy = self._b_hold[b]
            return hx, hy, 0.0, 0.0
        offs = self._b_offs[b]
        m = min(max(bisect.bisect_right(offs, s) - 1, 0), len(blk) - 1)
        g = self._geo[blk[m]]
        assert g is not None
        px, py, d1x, d1y = g.point(s - offs[m])
        return px, py, d1x * v, d1y * v

    def trajectory(self, extra_s: float = 0.0) -> PathSample:
        """The demand on the cycle grid ``t = k·cycle_s`` from 0 to the first grid point at
        or after ``duration_s + extra_s``.

        Parameters
        ----------
        extra_s : float
            Time to keep sampling after the end (at rest), s (>= 0).
        """
        if not (math.isfinite(extra_s) and extra_s >= 0.0):
            raise ScenarioError(f"extra_s = {extra_s!r} must be >= 0")
        n = math.ceil((self.duration_s + extra_s) / self.cycle_s - 1e-9)
        return self.sample(np.arange(n + 1, dtype=float) * self.cycle_s)
