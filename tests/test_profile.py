"""Jerk-limited profile (cosim.cnc.profile) and move metrics (cosim.analysis.motion_metrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.analysis.motion_metrics import max_following_error, overshoot, settling_time
from cosim.cnc.profile import JerkLimitedProfile
from cosim.errors import AnalysisError, ScenarioError

TICK_NS = 125_000
EPS = 1e-9  # relative sampling/rounding tolerance on the limits


def _check_limits(p: JerkLimitedProfile) -> tuple[np.ndarray, ...]:
    t_ns, pos, vel, acc, jerk = p.sample_period(TICK_NS, extra_ns=10 * TICK_NS)
    assert np.max(np.abs(vel)) <= p.v_max_m_s * (1 + EPS)
    assert np.max(np.abs(acc)) <= p.a_max_m_s2 * (1 + EPS)
    assert np.max(np.abs(jerk)) <= p.j_max_m_s3 * (1 + EPS)
    # Ends at the target, at rest.
    assert pos[-1] == p.end_m and vel[-1] == 0.0 and acc[-1] == 0.0
    assert t_ns.dtype == np.int64 and np.all(np.diff(t_ns) == TICK_NS)
    assert t_ns[-1] * 1e-9 >= p.duration_s
    # Monotonic in the direction of the move (no back-up).
    sgn = np.sign(p.end_m - p.start_m)
    assert np.all(sgn * np.diff(pos) >= -1e-15)
    return t_ns, pos, vel, acc, jerk


def test_long_move_reaches_all_limits_with_the_hand_computed_duration() -> None:
    # 0.1 m at 0.5 m/s, 5 m/s², 100 m/s³: T_j = 0.05 s, T_a = v/a + T_j = 0.15 s,
    # accel+decel distance v·T_a = 0.075 m, cruise 0.025/0.5 = 0.05 s → T = 0.35 s.
    p = JerkLimitedProfile(0.0, 0.1, 0.5, 5.0, 100.0)
    assert p.duration_s == pytest.approx(0.35, abs=1e-12)
    assert p.segment_durations_s == pytest.approx((0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05))
    _, _pos, vel, acc, _ = _check_limits(p)
    assert np.max(vel) == pytest.approx(0.5, rel=1e-9)
    assert np.max(acc) == pytest.approx(5.0, rel=1e-9)
    assert np.min(acc) == pytest.approx(-5.0, rel=1e-9)
    # Closed-form states at known instants: end of jerk-up p = j·T_j³/6, v = j·T_j²/2.
    pp, vv, aa, jj = p.sample(np.array([0.05, 0.175]))
    assert pp[0] == pytest.approx(100 * 0.05**3 / 6, rel=1e-12)
    assert vv[0] == pytest.approx(100 * 0.05**2 / 2, rel=1e-12)
    assert (aa[0], jj[0]) == (pytest.approx(5.0), 0.0)
    assert pp[1] == pytest.approx(0.05, rel=1e-12)  # mid-move is mid-way by symmetry


def test_derivatives_are_consistent() -> None:
    # Numerical derivatives of the sampled position give the returned velocity etc.
    p = JerkLimitedProfile(0.0, 0.1, 0.5, 5.0, 100.0)
    t = np.linspace(0.0, p.duration_s, 70001)
    pos, vel, acc, _ = p.sample(t)
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(pos, dt), vel, atol=0.5 * 100 * dt**2 + 1e-9)
    np.testing.assert_allclose(np.gradient(vel, dt)[1:-1], acc[1:-1], atol=100 * dt * 1.01)


@pytest.mark.parametrize(
    ("dist", "v_reached", "a_reached"),
    [
        (0.05, False, True),  # v_max not reached, a_max reached
        (0.001, False, False),  # neither reached: pure jerk phases
        (0.2, True, True),
    ],
)
def test_short_moves(dist: float, v_reached: bool, a_reached: bool) -> None:
    p = JerkLimitedProfile(0.0, dist, 0.5, 5.0, 100.0)
    _, _pos, _vel, _acc, _ = _check_limits(p)
    assert (p.v_peak_m_s >= 0.5 * (1 - EPS)) is v_reached
    assert (p.a_peak_m_s2 >= 5.0 * (1 - EPS)) is a_reached
    # The distance is covered exactly and the peak is hit (time-optimal for the limits).
    pp, vv, _, _ = p.sample(np.array([p.duration_s / 2, p.duration_s]))
    assert pp[1] == dist and vv[0] == pytest.approx(p.v_peak_m_s, rel=1e-9)
    if not v_reached:
        assert p.segment_durations_s[3] == 0.0
    if not a_reached:
        # Only jerk phases: 2·v·√(v/j) = dist.
        assert p.segment_durations_s[1] == 0.0
        assert 2 * p.v_peak_m_s * math.sqrt(p.v_peak_m_s / 100.0) == pytest.approx(dist)


def test_v_max_too_low_for_a_max() -> None:
    # v_max·j_max < a_max²: the acceleration peaks at √(v·j) < a_max even on long moves.
    p = JerkLimitedProfile(0.0, 1.0, 0.1, 5.0, 100.0)
    _check_limits(p)
    assert p.a_peak_m_s2 == pytest.approx(math.sqrt(0.1 * 100.0), rel=1e-12)
    assert p.v_peak_m_s == 0.1


def test_symmetry_and_negative_direction() -> None:
    fwd = JerkLimitedProfile(0.2, 0.3, 0.5, 5.0, 100.0)
    back = JerkLimitedProfile(0.3, 0.2, 0.5, 5.0, 100.0)
    assert fwd.duration_s == pytest.approx(back.duration_s)
    _check_limits(back)
    t = np.linspace(0.0, fwd.duration_s, 1001)
    pf, vf, af, _jf = fwd.sample(t)
    pb, vb, _ab, _jb = back.sample(t)
    np.testing.assert_allclose(pb - 0.3, -(pf - 0.2), atol=1e-15)
    np.testing.assert_allclose(vb, -vf, atol=1e-15)
    # The velocity profile is symmetric in time; acceleration antisymmetric.
    _, vr, ar, _ = fwd.sample(fwd.duration_s - t)
    np.testing.assert_allclose(vr, vf, atol=1e-12)
    np.testing.assert_allclose(ar, -af, atol=1e-9)


def test_zero_move_and_times_outside_the_move() -> None:
    p = JerkLimitedProfile(0.1, 0.1, 0.5, 5.0, 100.0)
    assert p.duration_s == 0.0
    t_ns, pos, vel, acc, jerk = p.sample_period(TICK_NS, extra_ns=4 * TICK_NS)
    assert t_ns.tolist() == [0, 125_000, 250_000, 375_000, 500_000]
    assert np.all(pos == 0.1) and not np.any(vel) and not np.any(acc) and not np.any(jerk)
    q = JerkLimitedProfile(0.0, 0.1, 0.5, 5.0, 100.0)
    pp, vv, _, _ = q.sample(np.array([-1.0, 10.0]))
    assert pp.tolist() == [0.0, 0.1] and vv.tolist() == [0.0, 0.0]


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((0.0, 1.0, 0.0, 5.0, 100.0), "v_max_m_s"),
        ((0.0, 1.0, 0.5, -5.0, 100.0), "a_max_m_s2"),
        ((0.0, 1.0, 0.5, 5.0, float("inf")), "j_max_m_s3"),
        ((0.0, 1.0, float("nan"), 5.0, 100.0), "v_max_m_s"),
        ((0.0, float("nan"), 0.5, 5.0, 100.0), "end_m"),
    ],
)
def test_invalid_limits_are_named(args: tuple[float, ...], name: str) -> None:
    with pytest.raises(ScenarioError, match=name):
        JerkLimitedProfile(*args)


def test_sample_period_needs_integer_ns() -> None:
    p = JerkLimitedProfile(0.0, 0.1, 0.5, 5.0, 100.0)
    with pytest.raises(ScenarioError, match="period_ns"):
        p.sample_period(125e3)  # type: ignore[arg-type]
    with pytest.raises(ScenarioError, match="period_ns"):
        p.sample_period(0)
    # At the 1 ms bus cycle the grid covers the move: 0.35 s → 351 samples.
    t_ns, pos, *_ = p.sample_period(1_000_000)
    assert t_ns.size == 351 and pos[-1] == 0.1


# ------------------------------------------------------------------- motion metrics


def _lagged_move() -> tuple[np.ndarray, np.ndarray, np.ndarray, JerkLimitedProfile]:
    """Demand from a profile and an 'actual' that lags by 2 ms and rings after the end."""
    p = JerkLimitedProfile(0.0, 0.1, 0.5, 5.0, 100.0)
    t_ns, demand, *_ = p.sample_period(TICK_NS, extra_ns=200_000_000)
    t = t_ns * 1e-9
    actual, *_ = p.sample(t - 0.002)
    after = t > p.duration_s
    ring = 20e-6 * np.exp(-(t - p.duration_s) / 0.01) * np.sin(2 * np.pi * 50 * t)
    actual = actual + np.where(after, ring, 0.0)
    return t, demand, actual, p


def test_following_error_of_a_pure_lag() -> None:
    t, demand, actual, _p = _lagged_move()
    # In cruise the lag error is v·Δt = 0.5 m/s · 2 ms = 1 mm, the maximum of a pure lag.
    assert max_following_error(t, demand, actual) == pytest.approx(1e-3, rel=1e-3)
    # Restricted to the first 10 ms: jerk phase only, e ≈ j·t³/6 differences, small.
    assert max_following_error(t, demand, actual, window_s=(0.0, 0.01)) < 2e-5
    bad = actual.copy()
    bad[100] = np.nan
    assert max_following_error(t, demand, bad) == math.inf
    with pytest.raises(AnalysisError, match="window"):
        max_following_error(t, demand, actual, window_s=(10.0, 11.0))
    with pytest.raises(AnalysisError, match="actual has 3 samples"):
        max_following_error(t, demand, actual[:3])


def test_settling_time_of_a_decaying_ring() -> None:
    t, _, actual, p = _lagged_move()
    tol = 1e-6
    ts = settling_time(t, actual, 0.1, tol, p.duration_s)
    # Lag (2 ms) plus the envelope 20 µm·e^{−t/10 ms} falling under 1 µm: 10 ms·ln 20 = 30 ms;
    # the sine's zero crossings make it settle up to a half period (10 ms) earlier.
    assert 0.002 + 0.030 - 0.011 <= ts <= 0.002 + 0.030 + 1e-3
    # Everything settled from the start: 0; never settled: inf; NaN counts as unsettled.
    assert settling_time(t, np.full(t.size, 0.1), 0.1, tol, p.duration_s) == 0.0
    assert settling_time(t, actual + 1.0, 0.1, tol, p.duration_s) == math.inf
    bad = actual.copy()
    bad[-1] = np.nan
    assert settling_time(t, bad, 0.1, tol, p.duration_s) == math.inf
    bad = actual.copy()
    i_late = t.size - 50
    bad[i_late] = np.nan
    assert settling_time(t, bad, 0.1, tol, p.duration_s) == pytest.approx(
        t[i_late + 1] - p.duration_s)
    with pytest.raises(AnalysisError, match="t_move_end"):
        settling_time(t, actual, 0.1, tol, t[-1] + 1.0)
    with pytest.raises(AnalysisError, match="tol"):
        settling_time(t, actual, 0.1, 0.0, p.duration_s)


def test_overshoot() -> None:
    _t, _, actual, _p = _lagged_move()
    ov = overshoot(actual, 0.0, 0.1)
    assert 0.0 < ov <= 20e-6 and ov == pytest.approx(np.max(actual) - 0.1)
    assert overshoot(0.2 - actual, 0.2, 0.1) == pytest.approx(ov)  # mirrored move
    assert overshoot(np.linspace(0, 0.1, 10), 0.0, 0.1) == 0.0
    with pytest.raises(AnalysisError, match="zero move"):
        overshoot(actual, 0.1, 0.1)


@pytest.mark.parametrize("args", [
    (0.0, 0.05, 0.25, 3.0, 100.0),  # cruise phase
    (0.1, -0.02, 0.25, 3.0, 100.0),  # backwards
    (0.0, 1e-4, 0.25, 3.0, 100.0),  # too short for a constant-acceleration phase
    (0.3, 0.3, 0.1, 1.0, 20.0),  # no move
])
def test_scalar_at_equals_sample_bit_for_bit(args: tuple[float, ...]) -> None:
    """The position loop's scalar path gives exactly the vectorised values (the lockstep
    runs stay bit-identical whichever a caller uses), boundaries and outside included."""
    p = JerkLimitedProfile(*args)
    t = np.concatenate([np.linspace(-0.1, p.duration_s + 0.1, 4001),
                        np.cumsum((0.0,) + p.segment_durations_s)])
    vec = np.array(p.sample(t))
    scalar = np.array([p.at(float(tk)) for tk in t]).T
    assert np.array_equal(vec, scalar)


def test_scalar_at_refuses_a_non_finite_time() -> None:
    with pytest.raises(ScenarioError, match="nan"):
        JerkLimitedProfile(0.0, 0.01, 0.1, 1.0, 10.0).at(float("nan"))
