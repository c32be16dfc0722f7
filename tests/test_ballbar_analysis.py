"""ISO 230-4 ballbar analysis: synthetic paths with known errors, and first-order loops
simulated on a circle against the theory functions."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from numpy.typing import NDArray

from cosim.analysis.ballbar import (
    BallbarResult,
    analyse_ballbar,
    ballbar_polar_plot,
    circular_hysteresis,
    ellipse_first_order,
    fit_circle,
    radius_loss_approx,
    radius_loss_first_order,
    radius_loss_sampled_loop,
)
from cosim.cnc.interpolation import PathInterpolator
from cosim.cnc.part_program import parse_program
from cosim.errors import AnalysisError

R = 0.050  # m
FEED = 2.0 / 60.0  # 2000 mm/min in m/s
KV = 30.0  # 1/s
UM = 1e-6

Array = NDArray[np.float64]


def circle(n: int = 3600, radius: float = R, centre: tuple[float, float] = (0.0, 0.0),
           dr: Array | None = None) -> tuple[Array, Array, Array]:
    th = np.arange(n) * 2 * np.pi / n
    r = radius + (0.0 if dr is None else dr)
    return th, centre[0] + r * np.cos(th), centre[1] + r * np.sin(th)


def ellipse(major: float, minor: float, orient_deg: float, centre: tuple[float, float],
            n: int = 3600) -> tuple[Array, Array]:
    t = np.arange(n) * 2 * np.pi / n
    c, s = math.cos(math.radians(orient_deg)), math.sin(math.radians(orient_deg))
    u, v = major * np.cos(t), minor * np.sin(t)
    return centre[0] + c * u - s * v, centre[1] + s * u + c * v


# ---------------------------------------------------------------- synthetic paths
def test_centre_offset_and_radius_change() -> None:
    dx, dy = 3 * UM, -2 * UM
    _, x, y = circle(radius=R + 1 * UM, centre=(dx, dy))
    res = analyse_ballbar(x, y, R)
    assert res.centre_offset_m == pytest.approx((dx, dy), abs=1e-13)
    assert res.lsq_radius_m == pytest.approx(R + 1 * UM, abs=1e-13)
    assert res.radius_change_m == pytest.approx(1 * UM, abs=1e-13)
    assert res.circular_deviation_G_m < 1e-12  # a true circle: G = 0
    # about the nominal centre: r ≈ R + 1 µm + e·cos(θ − θ_e), e = sqrt(13) µm
    e = math.hypot(dx, dy)
    assert res.radial_deviation_F_max_m == pytest.approx(1 * UM + e, abs=2e-10)
    assert res.radial_deviation_F_min_m == pytest.approx(1 * UM - e, abs=2e-10)
    assert res.radial_deviation_F_m == pytest.approx(e + 1 * UM, abs=2e-10)
    # a circle is an ellipse with equal axes
    assert res.ellipse_axes_difference_m < 1e-12


def test_radius_loss_recovered() -> None:
    _, x, y = circle(radius=R - 12.3 * UM)
    res = analyse_ballbar(x, y, R, feed_m_s=FEED)
    assert res.radius_change_m == pytest.approx(-12.3 * UM, abs=1e-12)
    assert res.radial_deviation_F_m == pytest.approx(12.3 * UM, abs=1e-12)
    assert res.radial_deviation_F_max_m == pytest.approx(-12.3 * UM, abs=1e-12)


@pytest.mark.parametrize("orient", [30.0, -45.0, 90.0, 0.0])
def test_known_ellipse_recovered(orient: float) -> None:
    a, b = R + 20 * UM, R - 20 * UM
    x, y = ellipse(a, b, orient, centre=(5 * UM, -1 * UM))
    res = analyse_ballbar(x, y, R)
    assert res.ellipse_major_m == pytest.approx(a, abs=1e-11)
    assert res.ellipse_minor_m == pytest.approx(b, abs=1e-11)
    assert res.ellipse_orientation_deg == pytest.approx(orient, abs=1e-4)
    assert -90.0 < res.ellipse_orientation_deg <= 90.0
    # G about the LSQ centre (the ellipse centre by symmetry) is A − B
    assert res.centre_offset_m == pytest.approx((5 * UM, -1 * UM), abs=1e-11)
    assert res.circular_deviation_G_m == pytest.approx(a - b, rel=1e-4)


def test_reversal_spikes() -> None:
    th = np.arange(7200) * 2 * np.pi / 7200

    def bump(centre_deg: float, height: float) -> Array:
        d = (th - math.radians(centre_deg) + np.pi) % (2 * np.pi) - np.pi
        return height * np.exp(-0.5 * (d / math.radians(0.7)) ** 2)

    # a smooth ovality baseline plus an outward spike just after 90° and inward at 270°
    dr = 4 * UM * np.cos(2 * th - 0.3) + bump(91.0, 5 * UM) + bump(271.5, -3 * UM)
    x, y = (R + dr) * np.cos(th), (R + dr) * np.sin(th)
    res = analyse_ballbar(x, y, R, spike_window_deg=5.0)
    sp = res.reversal_spikes_m
    assert set(sp) == {0.0, 90.0, 180.0, 270.0}
    assert sp[90.0] == pytest.approx(5 * UM, rel=0.05)
    assert sp[270.0] == pytest.approx(-3 * UM, rel=0.05)
    assert abs(sp[0.0]) < 0.1 * UM and abs(sp[180.0]) < 0.1 * UM


def test_circular_hysteresis() -> None:
    th = np.arange(3600) * 2 * np.pi / 3600
    ccw = analyse_ballbar(R * np.cos(th), R * np.sin(th), R, ccw=True)
    # the clockwise run 3 µm smaller, on a different set of angles, with a 2 µm bump
    th2 = (np.arange(2000) + 0.37) * 2 * np.pi / 2000
    d = (th2 - math.radians(120.0) + np.pi) % (2 * np.pi) - np.pi
    r2 = R - 3 * UM - 2 * UM * np.exp(-0.5 * (d / math.radians(2.0)) ** 2)
    cw = analyse_ballbar((r2 * np.cos(th2))[::-1], (r2 * np.sin(th2))[::-1], R, ccw=False)
    h = circular_hysteresis(ccw, cw)
    # about the common centre the bump shifts the fit by a fraction of a µm
    assert h == pytest.approx(5 * UM, abs=0.2 * UM)
    assert circular_hysteresis(ccw, ccw) == 0.0
    with pytest.raises(AnalysisError, match="different nominal radii"):
        circular_hysteresis(ccw, analyse_ballbar(R * np.cos(th), R * np.sin(th), 2 * R))


def test_fit_circle_is_geometric_least_squares() -> None:
    rng = np.random.default_rng(7)
    _, x, y = circle(n=720)
    x = x + rng.normal(0, 1 * UM, x.size)
    y = y + rng.normal(0, 1 * UM, y.size)
    a, b, rho = fit_circle(x, y)
    # the gradient of the sum of squared radial residuals vanishes at the optimum
    r = np.hypot(x - a, y - b)
    res = r - rho
    grad = np.array([np.sum(res * (x - a) / r), np.sum(res * (y - b) / r), np.sum(res)])
    assert np.abs(grad).max() < 1e-13
    assert abs(rho - R) < 0.2 * UM


def test_bad_data() -> None:
    th, x, y = circle(n=360)
    half = th < np.pi
    with pytest.raises(AnalysisError, match="angular gap"):
        analyse_ballbar(x[half], y[half], R)
    with pytest.raises(AnalysisError, match="must match"):
        analyse_ballbar(x, y[:-1], R)
    bad = x.copy()
    bad[3] = np.nan
    with pytest.raises(AnalysisError, match="non-finite"):
        analyse_ballbar(bad, y, R)
    with pytest.raises(AnalysisError, match="too few"):
        analyse_ballbar(x[:8], y[:8], R)
    with pytest.raises(AnalysisError, match="radius_m"):
        analyse_ballbar(x, y, -R)


# ---------------------------------------------------------------- theory
def test_theory_functions() -> None:
    w = FEED / R
    exact = R * (1 - 1 / math.sqrt(1 + (w / KV) ** 2))
    assert radius_loss_first_order(R, FEED, KV) == pytest.approx(exact, rel=1e-12)
    assert radius_loss_approx(R, FEED, KV) == pytest.approx(FEED**2 / (2 * R * KV**2))
    # the approximation is good to order (ω/Kv)² = 5e-4
    assert radius_loss_approx(R, FEED, KV) == pytest.approx(exact, rel=1e-3)
    assert radius_loss_first_order(R, FEED, KV, feedforward=1.0) == pytest.approx(0, abs=1e-18)
    assert radius_loss_first_order(R, FEED, KV) == pytest.approx(12.3411 * UM, rel=1e-5)
    # equal gains: a circle, no ellipse
    th = ellipse_first_order(R, FEED, KV, KV)
    assert th.axes_difference_m == pytest.approx(0.0, abs=1e-15)
    assert th.major_m == pytest.approx(R - exact, rel=1e-12)
    # Kv_x < Kv_y: near +45° counter-clockwise, −45° clockwise, size ≈ R·|δ|
    ccw = ellipse_first_order(R, FEED, 30.0, 33.0, ccw=True)
    cw = ellipse_first_order(R, FEED, 30.0, 33.0, ccw=False)
    delta = math.atan(w / 30.0) - math.atan(w / 33.0)
    assert ccw.orientation_deg == pytest.approx(45.0, abs=1.0)
    assert cw.orientation_deg == pytest.approx(-ccw.orientation_deg, abs=1e-9)
    assert ccw.axes_difference_m == pytest.approx(R * delta, rel=0.01)
    # swapping X and Y mirrors the test about the 45° line (and turns CCW into CW):
    # the X axis stiffer in a CCW test gives the CW ellipse mirrored, α → 90° − α
    swapped = ellipse_first_order(R, FEED, 33.0, 30.0, ccw=True).orientation_deg
    assert swapped == pytest.approx(90.0 - cw.orientation_deg - 180.0, abs=1e-9)
    assert swapped == pytest.approx(-45.0, abs=1.0)


def simulate_loops(xd: Array, yd: Array, dt: float, kv_x: float, kv_y: float,
                   substeps: int) -> tuple[Array, Array]:
    """Two continuous first-order loops x' = Kv·(x_d − x), the demand held per cycle
    ``dt`` and the loop integrated exactly over ``substeps`` substeps of each cycle."""
    h = dt / substeps
    ex, ey = math.exp(-kv_x * h), math.exp(-kv_y * h)
    x, y = np.empty_like(xd), np.empty_like(yd)
    x[0], y[0] = xd[0], yd[0]
    cx, cy = float(xd[0]), float(yd[0])
    for k in range(xd.size - 1):
        for _ in range(substeps):
            cx = xd[k] + (cx - xd[k]) * ex
            cy = yd[k] + (cy - yd[k]) * ey
        x[k + 1], y[k + 1] = cx, cy
    return x, y


def circle_demand(ccw: bool, dt: float, revs: float) -> tuple[Array, Array, Array]:
    w = FEED / R
    t = np.arange(round(revs * 2 * np.pi / w / dt) + 1, dtype=float) * dt
    return t, R * np.cos(w * t), (1 if ccw else -1) * R * np.sin(w * t)


def last_revolution(t: Array, x: Array, y: Array) -> tuple[Array, Array]:
    keep = t > t[-1] - 2 * np.pi * R / FEED
    return x[keep], y[keep]


def test_simulated_loop_radius_loss_matches_theory() -> None:
    dt = 1e-3
    t, xd, yd = circle_demand(True, dt, revs=1.3)
    x, y = simulate_loops(xd, yd, dt, KV, KV, substeps=10)
    res = analyse_ballbar(*last_revolution(t, x, y), R, feed_m_s=FEED)
    theory = radius_loss_first_order(R, FEED, KV)
    assert -res.radius_change_m == pytest.approx(theory, rel=0.02)
    assert -res.radius_change_m == pytest.approx(radius_loss_approx(R, FEED, KV), rel=0.02)
    assert res.circular_deviation_G_m < 0.01 * theory  # still a circle
    assert res.ellipse_axes_difference_m < 0.01 * theory


def test_sampled_p_loop_matches_its_theory() -> None:
    """The P loop as the CNC runs it (velocity command held for the 1 ms cycle) loses a
    factor of about (1 − Kv·T) less radius than the continuous loop."""
    dt = 1e-3
    t, xd, yd = circle_demand(True, dt, revs=1.3)
    x, y = np.empty_like(xd), np.empty_like(yd)
    x[0], y[0] = xd[0], yd[0]
    for k in range(t.size - 1):
        x[k + 1] = x[k] + dt * KV * (xd[k] - x[k])
        y[k + 1] = y[k] + dt * KV * (yd[k] - y[k])
    res = analyse_ballbar(*last_revolution(t, x, y), R)
    sampled = radius_loss_sampled_loop(R, FEED, KV, dt)
    assert -res.radius_change_m == pytest.approx(sampled, rel=0.02)
    assert sampled == pytest.approx((1 - KV * dt) * radius_loss_first_order(R, FEED, KV),
                                    rel=0.01)


@pytest.mark.parametrize("ccw", [True, False])
def test_simulated_kv_mismatch_ellipse_matches_theory(ccw: bool) -> None:
    dt = 1e-3
    t, xd, yd = circle_demand(ccw, dt, revs=1.3)
    x, y = simulate_loops(xd, yd, dt, 30.0, 33.0, substeps=10)
    res = analyse_ballbar(*last_revolution(t, x, y), R, ccw=ccw)
    th = ellipse_first_order(R, FEED, 30.0, 33.0, ccw=ccw)
    assert res.ellipse_orientation_deg == pytest.approx(th.orientation_deg, abs=1.0)
    assert res.ellipse_axes_difference_m == pytest.approx(th.axes_difference_m, rel=0.02)
    assert np.sign(res.ellipse_orientation_deg) == (1 if ccw else -1)


def test_part_program_circle_through_interpolator_and_loops() -> None:
    """End to end without bus or FMU: G-code circle, interpolated demand at 1 ms, two
    first-order loops, ballbar analysis of the second turn."""
    prog = "G0 X50 Y0\nG3 X50 Y0 I-50 F2000\n" + "G3 X50 Y0 I-50\n" * 2
    segs = parse_program(prog, rapid_feed_m_s=0.2)
    ip = PathInterpolator(segs, 1e-3, 0.5, 2.0, 50.0)
    tr = ip.trajectory()
    x, y = simulate_loops(tr.x_m, tr.y_m, 1e-3, KV, KV, substeps=10)
    # the three turns share one profile: the middle one runs at the feed throughout
    middle = ip.plans[2]
    assert middle.v_start_m_s == pytest.approx(FEED) and middle.v_end_m_s == pytest.approx(FEED)
    keep = (tr.t_s >= middle.t_start_s) & (tr.t_s < middle.t_start_s + middle.duration_s)
    res = analyse_ballbar(x[keep], y[keep], R, feed_m_s=FEED)
    assert -res.radius_change_m == pytest.approx(radius_loss_first_order(R, FEED, KV),
                                                 rel=0.02)


# ---------------------------------------------------------------- plot
@pytest.fixture(scope="module")
def kv_mismatch() -> BallbarResult:
    t, xd, yd = circle_demand(True, 1e-3, revs=1.3)
    x, y = simulate_loops(xd, yd, 1e-3, 30.0, 33.0, substeps=2)
    return analyse_ballbar(*last_revolution(t, x, y), R, feed_m_s=FEED)


def test_polar_plot_labels_and_data(kv_mismatch: BallbarResult) -> None:
    res = kv_mismatch
    fig = ballbar_polar_plot(res, um_per_div=20.0, reference_div=5.0)
    ax = fig.axes[0]
    assert "µm" in ax.get_ylabel() and "20 µm/div" in ax.get_ylabel()
    assert "deg" in ax.get_xlabel()
    title = ax.get_title()
    assert f"G = {res.circular_deviation_G_m * 1e6:.2f} µm" in title
    assert f"F = {res.radial_deviation_F_m * 1e6:.2f} µm" in title
    assert "R = 50 mm" in title and "feed 2000 mm/min" in title
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    trace = lines["measured (magnified)"]
    th, r = np.asarray(trace.get_xdata()), np.asarray(trace.get_ydata())
    order = np.argsort(np.mod(res.theta_lsq_rad, 2 * np.pi), kind="stable")
    expected = 5.0 + (res.r_lsq_m[order] - R) * 1e6 / 20.0
    np.testing.assert_allclose(r[:-1], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(th[:-1], res.theta_lsq_rad[order], rtol=0, atol=0)
    assert r[-1] == r[0]  # closed trace
    ref = lines["nominal R = 50 mm"]
    assert np.all(np.asarray(ref.get_ydata()) == 5.0)
    labels = [tl.get_text() for tl in ax.get_yticklabels()]
    assert "+0" in labels and "+20" in labels and "-20" in labels
    buf = io.BytesIO()
    fig.savefig(buf, format="png")  # renders on the Agg canvas, no display
    assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"


def test_polar_plot_auto_scale_and_nominal_centre(kv_mismatch: BallbarResult) -> None:
    res = kv_mismatch
    fig = ballbar_polar_plot(res, centre="nominal")
    ax = fig.axes[0]
    trace = next(ln for ln in ax.get_lines() if ln.get_label() == "measured (magnified)")
    r = np.asarray(trace.get_ydata())
    # auto scale: a 1-2-5 value keeping the trace within ±2.5 divisions of the reference
    assert np.abs(r - 5.0).max() <= 2.5 + 1e-12
    scale = float(ax.get_ylabel().split(", ")[1].split(" ")[0])
    assert scale in {1, 2, 5, 10, 20, 50, 100, 200}
    dev = (np.sort(res.r_nominal_m) - R) * 1e6 / scale + 5.0
    np.testing.assert_allclose(np.sort(r[:-1]), dev, atol=1e-12)
    with pytest.raises(AnalysisError, match="centre"):
        ballbar_polar_plot(res, centre="middle")
