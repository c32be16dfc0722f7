"""Path interpolation: limits checked on the sampled demand by finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from cosim.cnc.interpolation import PathInterpolator, PathSample, speed_change
from cosim.cnc.part_program import Arc, Line, parse_program
from cosim.cnc.profile import JerkLimitedProfile
from cosim.errors import ScenarioError

T = 1e-3  # interpolation cycle, s
V_MAX, A_MAX, J_MAX = 0.5, 2.0, 50.0
RAPID = 0.2


def plan(program: str, **kw: object) -> PathInterpolator:
    segs = parse_program(program, rapid_feed_m_s=RAPID)
    args: dict[str, object] = {"v_max_m_s": V_MAX, "a_max_m_s2": A_MAX, "j_max_m_s3": J_MAX}
    args.update(kw)
    return PathInterpolator(segs, T, **args)  # type: ignore[arg-type]


def fd(q: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    return np.diff(q, order) / T**order


def near_junction(ip: PathInterpolator, tr: PathSample, order: int,
                  cycles: float = 2.5) -> NDArray[np.bool_]:
    """Mask of the finite differences of ``order`` within ``cycles`` of a junction."""
    tj = np.array([p.t_start_s for p in ip.plans] + [ip.duration_s])
    t_mid = tr.t_s[: tr.t_s.size - order] + 0.5 * order * T
    return np.min(np.abs(t_mid[:, None] - tj[None, :]), axis=1) <= cycles * T


MIXED = """G21 G90
G0 X50 Y0
G3 X50 Y0 I-50 J0 F2000
G1 X50 Y-20
G1 X0 Y-20 F3000
G4 P0.1
G2 X-10 Y-10 R10
G1 X-30 Y5 F6000
"""


@pytest.fixture(scope="module")
def mixed() -> tuple[PathInterpolator, PathSample]:
    ip = plan(MIXED)
    return ip, ip.trajectory(extra_s=0.02)


def test_speed_change_closed_form() -> None:
    # with a constant-acceleration phase: T = dv/a + a/j
    t, d = speed_change(0.0, 0.1, 2.0, 50.0)
    assert t == pytest.approx(0.1 / 2.0 + 2.0 / 50.0)
    assert d == pytest.approx(0.05 * t)
    # without: T = 2·sqrt(dv/j)
    t, d = speed_change(0.01, 0.02, 2.0, 50.0)
    assert t == pytest.approx(2 * math.sqrt(0.01 / 50))
    assert d == pytest.approx(0.015 * t)


@pytest.mark.parametrize("length_mm", [100.0, 2.0, 0.05])
def test_rest_to_rest_line_equals_jerk_limited_profile(length_mm: float) -> None:
    """A single line is the rest-to-rest S-curve of the point-to-point interpolator
    (cruise reached, peak speed lowered, no constant-acceleration phase)."""
    ip = plan(f"G1 X{length_mm} F6000")
    ref = JerkLimitedProfile(0.0, length_mm * 1e-3, 0.1, A_MAX, J_MAX)
    assert ip.duration_s == pytest.approx(ref.duration_s, rel=1e-9)
    t = np.linspace(0.0, ref.duration_s, 2001)
    pos, vel, _, _ = ref.sample(t)
    got = ip.sample(t)
    np.testing.assert_allclose(got.x_m, pos, rtol=0, atol=1e-12 + 1e-9 * length_mm * 1e-3)
    np.testing.assert_allclose(got.vx_m_s, vel, rtol=0, atol=1e-9 * 0.1)
    assert np.all(got.y_m == 0.0)


def test_feed_respected_and_reached(mixed: tuple[PathInterpolator, PathSample]) -> None:
    ip, tr = mixed
    x_sp = np.hypot(fd(tr.x_m, 1), fd(tr.y_m, 1))
    for p in ip.plans:
        seg = p.segment
        if isinstance(seg, (Line, Arc)):
            t_end = p.t_start_s + p.duration_s
            inside = (tr.t_s[1:] > p.t_start_s) & (tr.t_s[:-1] < t_end)
            assert x_sp[inside].max() <= seg.feed_m_s * (1 + 1e-9), seg.line_no
            on = (tr.t_s >= p.t_start_s) & (tr.t_s < t_end)
            assert tr.v_path_m_s[on].max() <= seg.feed_m_s * (1 + 1e-12), seg.line_no
    # the circle at F2000 and the 50 mm line at F3000 reach their feed
    circle, line = ip.plans[1], ip.plans[3]
    assert circle.v_cruise_m_s == pytest.approx(2.0 / 60, rel=1e-12)
    assert line.v_cruise_m_s == pytest.approx(3.0 / 60, rel=1e-12)
    assert x_sp.max() <= RAPID * (1 + 1e-9)


def test_axis_velocity_and_acceleration_limits(
    mixed: tuple[PathInterpolator, PathSample],
) -> None:
    ip, tr = mixed
    for q in (tr.x_m, tr.y_m):
        assert np.abs(fd(q, 1)).max() <= V_MAX * (1 + 1e-9)
        # within a segment a <= a_max; at a junction plus j_max·T (module docstring)
        acc = np.abs(fd(q, 2))
        assert acc.max() <= A_MAX + J_MAX * T + 1e-6
        assert acc[~near_junction(ip, tr, 2)].max() <= A_MAX * (1 + 1e-6)


def test_axis_jerk_bounded(mixed: tuple[PathInterpolator, PathSample]) -> None:
    ip, tr = mixed
    for q in (tr.x_m, tr.y_m):
        jerk = np.abs(fd(q, 3))
        near = near_junction(ip, tr, 3)
        assert jerk[~near].max() <= J_MAX * (1 + 1e-5)
        assert jerk[near].max() <= 2 * J_MAX * (1 + 1e-5)
        assert jerk.max() > 0.9 * J_MAX  # the limit is used, the check is not vacuous


def test_per_axis_limits_differ() -> None:
    # a 30° line: y carries sin 30° of the path acceleration; x is the weaker axis
    ip = plan("G1 X86.6025403784 Y50 F6000", a_max_m_s2=(0.5, 2.0), j_max_m_s3=(10.0, 50.0))
    tr = ip.trajectory()
    ax, ay = np.abs(fd(tr.x_m, 2)).max(), np.abs(fd(tr.y_m, 2)).max()
    assert ax == pytest.approx(0.5, rel=1e-3)  # x at its limit ...
    assert ay == pytest.approx(0.5 * math.tan(math.radians(30)), rel=1e-3)  # ... y below
    assert np.abs(fd(tr.x_m, 3)).max() <= 10.0 * (1 + 1e-6)


def test_demand_velocity_matches_positions(mixed: tuple[PathInterpolator, PathSample]) -> None:
    """The feed-forward velocity is the derivative of the demand position."""
    ip, tr = mixed
    near = near_junction(ip, tr, 2, cycles=1.5)
    for q, v in ((tr.x_m, tr.vx_m_s), (tr.y_m, tr.vy_m_s)):
        central = (q[2:] - q[:-2]) / (2 * T)
        err = np.abs(central - v[1:-1])[~near]
        # central difference error ≤ j·T²/6
        assert err.max() <= J_MAX * T * T / 6 * 1.01 + 1e-12


def test_full_circle_closes() -> None:
    ip = plan("G0 X50\nG3 X50 Y0 I-50 F2000\n")
    arc = ip.plans[1]
    t_end = arc.t_start_s + arc.duration_s
    p = ip.sample(np.array([t_end, ip.duration_s, ip.duration_s + 1.0]))
    assert np.all(np.abs(p.x_m - 0.05) < 1e-9) and np.all(np.abs(p.y_m) < 1e-9)
    # every sample lies on the circle
    tr = ip.trajectory()
    on = (tr.t_s > arc.t_start_s) & (tr.t_s < t_end)
    assert np.abs(np.hypot(tr.x_m[on], tr.y_m[on]) - 0.05).max() < 1e-12
    assert tr.x_m[-1] == 0.05 and tr.y_m[-1] == 0.0


def test_many_circles_no_error_accumulation() -> None:
    prog = "G0 X10\n" + "G2 X10 Y0 I-10 F3000\n" * 40 + "G1 X20\n"
    ip = plan(prog)
    ends = np.array([p.t_start_s + p.duration_s for p in ip.plans[1:-1]])
    pts = ip.sample(ends)
    assert np.abs(pts.x_m - 0.010).max() < 1e-9 and np.abs(pts.y_m).max() < 1e-9
    # quadrant joins of equal curvature do not slow the path down
    assert min(ip.junction_speeds_m_s[2:-2]) == pytest.approx(0.05, rel=1e-12)
    assert ip.sample(np.array([ip.duration_s])).x_m[0] == 0.020


def test_corner_speed_reduced_at_90_degrees() -> None:
    straight = plan("G1 X50 F3000\nG1 X100\n")
    corner = plan("G1 X50 F3000\nG1 X50 Y50\n")
    assert straight.junction_speeds_m_s[1] == pytest.approx(0.05, rel=1e-12)
    v_corner = corner.junction_speeds_m_s[1]
    # |Δt_x| = |Δt_y| = 1: v·1/T² <= j_max and v/T <= a_max
    assert v_corner == pytest.approx(min(J_MAX * T * T, A_MAX * T), rel=1e-12)
    tr = corner.trajectory()
    t_c = corner.plans[1].t_start_s
    k = int(np.argmin(np.abs(tr.t_s - t_c)))
    assert tr.v_path_m_s[k] <= v_corner + J_MAX * T * T
    # path time is longer than with the straight junction
    assert corner.duration_s > straight.duration_s + 0.9 * 0.05 / A_MAX


def test_shallow_corner_faster_than_sharp() -> None:
    shallow = plan("G1 X50 F3000\nG1 X100 Y0.5\n").junction_speeds_m_s[1]
    sharp = plan("G1 X50 F3000\nG1 X0 Y1\n").junction_speeds_m_s[1]
    assert sharp < shallow < 0.05


def test_centripetal_acceleration_on_small_arc() -> None:
    # R = 2 mm at F6000 (0.1 m/s): v²/R would be 5 m/s²; limited to a_max/2
    ip = plan("G0 X2\nG3 X2 Y0 I-2 F6000\n")
    arc = ip.plans[1]
    r = 0.002
    assert arc.v_cruise_m_s**2 / r <= 0.5 * A_MAX * (1 + 1e-12)
    tr = ip.trajectory()
    on = (tr.t_s > arc.t_start_s + 3 * T) & (tr.t_s < arc.t_start_s + arc.duration_s - 3 * T)
    for q in (tr.x_m, tr.y_m):
        assert np.abs(fd(q, 2))[on[1:-1]].max() <= A_MAX * (1 + 1e-6)
        assert np.abs(fd(q, 3))[on[2:-1]].max() <= J_MAX * (1 + 1e-5)


def test_look_ahead_over_short_collinear_segments() -> None:
    # 200 segments of 0.5 mm: without look-ahead each would stop
    prog = "G1 F6000 " + "\n".join(f"X{0.5 * k:.1f}" for k in range(1, 201))
    ip = plan(prog)
    assert max(p.v_cruise_m_s for p in ip.plans) == pytest.approx(0.1, rel=1e-12)
    single = plan("G1 X100 F6000")
    assert ip.duration_s == pytest.approx(single.duration_s, rel=1e-6)


def test_dwell_holds_position() -> None:
    ip = plan("G1 X10 F600\nG4 P0.25\nG1 Y10\n")
    d = ip.plans[1]
    assert d.duration_s == 0.25
    p = ip.sample(d.t_start_s + np.arange(10) * d.duration_s / 10)
    assert np.all(p.x_m == 0.010) and np.all(p.y_m == 0.0)
    assert np.all(p.vx_m_s == 0.0) and np.all(p.line_no == 2)
    assert ip.junction_speeds_m_s[1] == 0.0 and ip.junction_speeds_m_s[2] == 0.0


def test_sample_is_closed_form_and_deterministic(
    mixed: tuple[PathInterpolator, PathSample],
) -> None:
    ip, tr = mixed
    again = plan(MIXED).trajectory(extra_s=0.02)
    assert np.array_equal(tr.x_m, again.x_m) and np.array_equal(tr.vy_m_s, again.vy_m_s)
    # the scalar per-cycle path agrees with the vectorised one (to rounding)
    rng = np.random.default_rng(3)
    times = np.concatenate([rng.uniform(-0.1, ip.duration_s + 0.1, 300),
                            [p.t_start_s for p in ip.plans], [ip.duration_s]])
    vec = ip.sample(times)
    for k, tk in enumerate(times):
        got = ip.at(float(tk))
        want = (vec.x_m[k], vec.y_m[k], vec.vx_m_s[k], vec.vy_m_s[k])
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15), tk
    before = ip.sample(np.array([-1.0]))
    assert before.x_m[0] == 0.0 and before.vx_m_s[0] == 0.0
    assert tr.t_s[-1] >= ip.duration_s + 0.02 - 1e-12
    assert tr.x_m[-1] == pytest.approx(-0.030, abs=1e-15)
    assert tr.y_m[-1] == pytest.approx(0.005, abs=1e-15)


def test_starts_and_ends_at_rest(mixed: tuple[PathInterpolator, PathSample]) -> None:
    ip, tr = mixed
    assert ip.junction_speeds_m_s[0] == 0.0 and ip.junction_speeds_m_s[-1] == 0.0
    assert tr.vx_m_s[0] == 0.0 and tr.vx_m_s[-1] == 0.0 and tr.vy_m_s[-1] == 0.0


def test_bad_input() -> None:
    segs = parse_program("G1 X10 F600\n", rapid_feed_m_s=RAPID)
    gap = [*segs, Line((0.011, 0.0), (0.02, 0.0), 0.01, False, 7)]
    with pytest.raises(ScenarioError, match="line 7"):
        PathInterpolator(gap, T, V_MAX, A_MAX, J_MAX)
    with pytest.raises(ScenarioError, match="cycle_s"):
        PathInterpolator(segs, 0.0, V_MAX, A_MAX, J_MAX)
    with pytest.raises(ScenarioError, match="a_max_m_s2"):
        PathInterpolator(segs, T, V_MAX, (1.0, -1.0), J_MAX)
    with pytest.raises(ScenarioError, match="non-finite"):
        PathInterpolator(segs, T, V_MAX, A_MAX, J_MAX).sample([math.nan])
