"""Circular (ballbar) test analysis after ISO 230-4, and the first-order-loop theory.

Input: the measured tool path ``x(t), y(t)`` relative to the nominal (programmed) centre,
the nominal radius ``R`` and the direction. Definitions used (ISO 230-4:2005, section 3):

* **Least-squares circle (LSC)**: centre ``(a, b)`` and radius ``ρ`` minimising
  ``Σ (|p_i − (a, b)| − ρ)²`` (geometric fit: algebraic start, then Levenberg–Marquardt).
  ``centre_offset_m = (a, b)``; mean radius change ``ΔR = ρ − R``.
* **Circular deviation G**: the radial width of the zone between the two circles
  concentric with the LSC that enclose the actual path, ``G = max r_i − min r_i`` with
  ``r_i`` the radii about the LSC centre (ISO 230-4 lets the centre be the LSC one; the
  minimum-zone centre gives a G that is not larger).
* **Radial deviation F**: the deviation of the actual path from the nominal circle about
  the *nominal* centre (the ballbar's centre pivot sits on the programmed centre):
  ``F_max = max(r_i − R)``, ``F_min = min(r_i − R)``, ``r_i = |p_i|``, and
  ``F = max(|F_max|, |F_min|)``.
* **Circular hysteresis H** (two runs, CW and CCW): the largest radial difference between
  the two paths at the same angle, about the LSC centre of both runs together
  (:func:`circular_hysteresis`).
* **Reversal spikes**: at the quadrant points 0°, 90°, 180°, 270° (about the LSC centre) one
  axis reverses. The spike height is the signed extreme, within ±``spike_window_deg`` of the
  quadrant point, of the radius about the LSC centre minus a smooth baseline (a Fourier
  series of the radius up to order 4, fitted to the points outside all four windows);
  positive is outward.
* **Ellipse**: a least-squares conic ``A x² + B xy + C y² + D x + E y = 1`` (in the LSC
  centred frame) gives the semi-axes and the major-axis orientation (degrees from +X, in
  (−90°, 90°]), exact for an elliptic path. The typical cause is a mismatch of the axes'
  position gains ``Kv_x ≠ Kv_y`` (see :func:`ellipse_first_order`).

Theory of a P position loop, modelled as a first-order loop ``x' = Kv·(x_d − x)`` (optionally
with velocity feed-forward ``ff``: ``x' = ff·x_d' + Kv·(x_d − x)``) following a circle at
speed ``v`` (``ω = v/R``). In steady state each axis follows the sinusoidal demand with
``H(jω) = (Kv + j·ff·ω)/(Kv + jω)``:

* equal gains: the path is a circle of radius ``R·|H|``; without feed-forward
  ``Δr = R·(1 − 1/sqrt(1 + (ω/Kv)²)) ≈ R·ω²/(2·Kv²) = v²/(2·R·Kv²)``
  (:func:`radius_loss_first_order`, :func:`radius_loss_approx`).
* ``Kv_x ≠ Kv_y``: ``x = R·g_x·cos(ωt + φ_x)``, ``y = ±R·g_y·sin(ωt + φ_y)``
  (``+`` counter-clockwise), ``g = |H|``, ``φ = arg H``, an ellipse: the image of the unit
  circle under ``M = R·[[g_x cos φ_x, −g_x sin φ_x], [±g_y sin φ_y, ±g_y cos φ_y]]``;
  its semi-axes are the singular values of ``M`` and its major axis the first left
  singular vector (:func:`ellipse_first_order`, exact). To first order in the lags,
  ``M ≈ R·(I + rotation + [[0, δ/2], [δ/2, 0]])`` with ``δ = φ_y − φ_x``
  (``≈ atan(ω/Kv_x) − atan(ω/Kv_y)`` without feed-forward): the symmetric part has
  eigenvectors at ±45°, so the ellipse lies at +45° if the X axis lags more (lower
  ``Kv_x``) in a counter-clockwise test, at −45° in a clockwise one, with semi-axes
  difference ``≈ R·|δ|``; the gain difference ``g_x ≠ g_y`` (second order) turns it
  slightly away from 45°.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from cosim.errors import AnalysisError

__all__ = [
    "BallbarResult",
    "EllipseTheory",
    "analyse_ballbar",
    "ballbar_polar_plot",
    "circular_hysteresis",
    "ellipse_first_order",
    "first_order_gain",
    "fit_circle",
    "fit_ellipse",
    "radius_loss_approx",
    "radius_loss_delayed",
    "radius_loss_first_order",
    "radius_loss_sampled_loop",
]

#: Largest allowed gap in the angular coverage of the data, rad.
MAX_ANGLE_GAP_RAD = math.radians(10.0)
_QUADRANTS_DEG = (0.0, 90.0, 180.0, 270.0)


@dataclass(frozen=True)
class BallbarResult:
    """ISO 230-4 circular-test figures of one run (definitions in the module docstring).

    Attributes
    ----------
    radius_m : float
        Nominal radius R, m.
    ccw : bool
        Direction of the run (True: counter-clockwise).
    feed_m_s : float or None
        Programmed feed, m/s (for the report), if given.
    centre_offset_m : (float, float)
        LSC centre relative to the nominal centre, m.
    lsq_radius_m : float
        LSC radius ρ, m.
    radius_change_m : float
        ΔR = ρ − R, m.
    circular_deviation_G_m : float
        G, m.
    radial_deviation_F_max_m, radial_deviation_F_min_m, radial_deviation_F_m : float
        F_max, F_min and F = max(|F_max|, |F_min|), m.
    reversal_spikes_m : dict of float to float
        Signed spike height at 0°, 90°, 180°, 270°, m (nan if no data in a window).
    ellipse_major_m, ellipse_minor_m : float
        Semi-axes of the fitted ellipse, m.
    ellipse_orientation_deg : float
        Major axis direction from +X, deg, in (−90, 90].
    theta_lsq_rad, r_lsq_m : ndarray
        Angle and radius of each point about the LSC centre.
    theta_nominal_rad, r_nominal_m : ndarray
        Angle and radius of each point about the nominal centre.
    """

    radius_m: float
    ccw: bool
    feed_m_s: float | None
    centre_offset_m: tuple[float, float]
    lsq_radius_m: float
    radius_change_m: float
    circular_deviation_G_m: float
    radial_deviation_F_max_m: float
    radial_deviation_F_min_m: float
    radial_deviation_F_m: float
    reversal_spikes_m: dict[float, float]
    ellipse_major_m: float
    ellipse_minor_m: float
    ellipse_orientation_deg: float
    theta_lsq_rad: NDArray[np.float64]
    r_lsq_m: NDArray[np.float64]
    theta_nominal_rad: NDArray[np.float64]
    r_nominal_m: NDArray[np.float64]

    @property
    def ellipse_axes_difference_m(self) -> float:
        """Semi-major minus semi-minor axis, m."""
        return self.ellipse_major_m - self.ellipse_minor_m


@dataclass(frozen=True)
class EllipseTheory:
    """Steady-state path of two first-order loops on a circle.

    Attributes
    ----------
    major_m, minor_m : float
        Semi-axes, m.
    orientation_deg : float
        Major axis direction from +X, deg, in (−90, 90].
    """

    major_m: float
    minor_m: float
    orientation_deg: float

    @property
    def axes_difference_m(self) -> float:
        """Semi-major minus semi-minor axis, m."""
        return self.major_m - self.minor_m


def _wrap_orientation(deg: float) -> float:
    """An axis direction (mod 180°) in (−90, 90]."""
    d = (deg + 90.0) % 180.0 - 90.0
    return 90.0 if d == -90.0 else d


def _as_xy(x_m: ArrayLike, y_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    x = np.asarray(x_m, dtype=float).ravel()
    y = np.asarray(y_m, dtype=float).ravel()
    if x.shape != y.shape:
        raise AnalysisError(f"x has {x.size} points, y {y.size}: they must match")
    if x.size < 16:
        raise AnalysisError(f"{x.size} points are too few for a circular test (>= 16)")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise AnalysisError("x or y holds a non-finite value")
    return x, y


def fit_circle(x_m: ArrayLike, y_m: ArrayLike) -> tuple[float, float, float]:
    """Least-squares (geometric) circle through points.

    Parameters
    ----------
    x_m, y_m : array_like
        Point coordinates, m.

    Returns
    -------
    (a_m, b_m, rho_m) : tuple of float
        Centre and radius, m.

    Raises
    ------
    cosim.errors.AnalysisError
        For too few, mismatched or non-finite points.
    """
    x, y = _as_xy(x_m, y_m)
    # algebraic (Kåsa) start: x² + y² = 2a·x + 2b·y + c
    A = np.column_stack([2.0 * x, 2.0 * y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    a0, b0 = float(sol[0]), float(sol[1])
    rho0 = math.sqrt(max(float(sol[2]) + a0 * a0 + b0 * b0, 0.0))
    scale = max(rho0, 1e-12)

    def resid(p: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(np.hypot(x - p[0], y - p[1]) - p[2], dtype=float)

    def jac(p: NDArray[np.float64]) -> NDArray[np.float64]:
        r = np.hypot(x - p[0], y - p[1])
        r = np.where(r == 0.0, 1e-300, r)
        return np.column_stack([-(x - p[0]) / r, -(y - p[1]) / r, -np.ones_like(x)])

    fit = least_squares(resid, np.array([a0, b0, rho0]), jac=jac, method="lm",
                        x_scale=np.array([scale, scale, scale]), xtol=1e-15, ftol=1e-15,
                        gtol=1e-15)
    a, b, rho = (float(v) for v in fit.x)
    return a, b, rho


def fit_ellipse(x_m: ArrayLike, y_m: ArrayLike) -> tuple[float, float, float, float, float]:
    """Least-squares conic ``A x² + B xy + C y² + D x + E y = 1`` read as an ellipse.

    The points are first shifted to their least-squares circle centre (the origin then
    lies inside the ellipse, so the normalisation to 1 is safe).

    Parameters
    ----------
    x_m, y_m : array_like
        Point coordinates, m.

    Returns
    -------
    (cx_m, cy_m, major_m, minor_m, orientation_deg) : tuple of float
        Ellipse centre, semi-axes (m) and major-axis direction from +X (deg, (−90, 90]).

    Raises
    ------
    cosim.errors.AnalysisError
        If the conic is not an ellipse.
    """
    x, y = _as_xy(x_m, y_m)
    a, b, rho = fit_circle(x, y)
    u, v = (x - a) / rho, (y - b) / rho  # normalised for conditioning
    design = np.column_stack([u * u, u * v, v * v, u, v])
    coef, *_ = np.linalg.lstsq(design, np.ones_like(u), rcond=None)
    A, B, C, D, E = (float(c) for c in coef)
    M = np.array([[A, B / 2.0], [B / 2.0, C]])
    g = np.array([D, E])
    if A * C - B * B / 4.0 <= 0.0:
        raise AnalysisError("the points do not lie on an ellipse")
    c = -0.5 * np.linalg.solve(M, g)
    k = 1.0 + float(c @ M @ c)
    lam, vec = np.linalg.eigh(M)
    if k <= 0.0 or lam[0] <= 0.0:
        raise AnalysisError("the points do not lie on an ellipse")
    major = math.sqrt(k / lam[0]) * rho
    minor = math.sqrt(k / lam[1]) * rho
    orient = _wrap_orientation(math.degrees(math.atan2(vec[1, 0], vec[0, 0])))
    return a + float(c[0]) * rho, b + float(c[1]) * rho, major, minor, orient


def _fourier_design(theta: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    cols = [np.ones_like(theta)]
    for n in range(1, order + 1):
        cols += [np.cos(n * theta), np.sin(n * theta)]
    return np.column_stack(cols)


def analyse_ballbar(
    x_m: ArrayLike,
    y_m: ArrayLike,
    radius_m: float,
    *,
    ccw: bool = True,
    feed_m_s: float | None = None,
    spike_window_deg: float = 5.0,
) -> BallbarResult:
    """ISO 230-4 figures of one circular test run.

    Parameters
    ----------
    x_m, y_m : array_like
        Measured tool position relative to the nominal centre, m, covering the full
        circle (no angular gap above 10°); lead-in and lead-out arcs should be cut off.
    radius_m : float
        Nominal radius R, m (> 0).
    ccw : bool
        Direction of the run (for the report).
    feed_m_s : float, optional
        Programmed feed, m/s (for the report).
    spike_window_deg : float
        Half-width of the window about each quadrant point for the reversal spikes, deg
        (0 < w < 45).

    Returns
    -------
    BallbarResult

    Raises
    ------
    cosim.errors.AnalysisError
        For bad data (too few, non-finite, gaps in the coverage) or arguments.
    """
    x, y = _as_xy(x_m, y_m)
    if not (math.isfinite(radius_m) and radius_m > 0.0):
        raise AnalysisError(f"radius_m = {radius_m!r} must be > 0")
    if not (0.0 < spike_window_deg < 45.0):
        raise AnalysisError(f"spike_window_deg = {spike_window_deg!r} must be in (0, 45)")
    th_nom = np.arctan2(y, x)
    wrapped = np.sort(np.mod(th_nom, 2.0 * np.pi))
    gaps = np.diff(np.concatenate([wrapped, [wrapped[0] + 2.0 * np.pi]]))
    if gaps.max() > MAX_ANGLE_GAP_RAD:
        raise AnalysisError(f"the data leave an angular gap of {math.degrees(gaps.max()):.1f}°"
                            f" (at most {math.degrees(MAX_ANGLE_GAP_RAD):.0f}° allowed): "
                            "the run must cover the full circle")
    a, b, rho = fit_circle(x, y)
    r_lsq = np.hypot(x - a, y - b)
    th_lsq = np.arctan2(y - b, x - a)
    r_nom = np.hypot(x, y)
    f_max = float(np.max(r_nom - radius_m))
    f_min = float(np.min(r_nom - radius_m))
    _, _, major, minor, orient = fit_ellipse(x, y)

    # reversal spikes against a smooth baseline fitted outside the windows
    w = math.radians(spike_window_deg)
    dist = {q: np.abs((th_lsq - math.radians(q) + np.pi) % (2.0 * np.pi) - np.pi)
            for q in _QUADRANTS_DEG}
    outside = np.ones(x.size, dtype=bool)
    for d in dist.values():
        outside &= d > w
    order = 4
    design = _fourier_design(th_lsq, order)
    if np.count_nonzero(outside) < 4 * design.shape[1]:
        raise AnalysisError("too few points outside the spike windows for the baseline")
    coef, *_ = np.linalg.lstsq(design[outside], r_lsq[outside], rcond=None)
    resid = r_lsq - design @ coef
    spikes: dict[float, float] = {}
    for q, d in dist.items():
        inside = d <= w
        if not np.any(inside):
            spikes[q] = math.nan
            continue
        vals = resid[inside]
        spikes[q] = float(vals[np.argmax(np.abs(vals))])

    return BallbarResult(
        radius_m=float(radius_m), ccw=bool(ccw),
        feed_m_s=None if feed_m_s is None else float(feed_m_s),
        centre_offset_m=(a, b), lsq_radius_m=rho, radius_change_m=rho - float(radius_m),
        circular_deviation_G_m=float(r_lsq.max() - r_lsq.min()),
        radial_deviation_F_max_m=f_max, radial_deviation_F_min_m=f_min,
        radial_deviation_F_m=max(abs(f_max), abs(f_min)),
        reversal_spikes_m=spikes, ellipse_major_m=major, ellipse_minor_m=minor,
        ellipse_orientation_deg=orient, theta_lsq_rad=th_lsq, r_lsq_m=r_lsq,
        theta_nominal_rad=th_nom, r_nominal_m=r_nom,
    )


def circular_hysteresis(first: BallbarResult, second: BallbarResult,
                        n_grid: int = 3600) -> float:
    """Circular hysteresis H of a bidirectional test (ISO 230-4), m.

    H is the largest radial difference, at the same angle, between the two runs (one
    counter-clockwise, one clockwise). Both runs' radii are taken about one centre, the
    least-squares circle centre of all points of both runs, and interpolated linearly
    (periodically) in angle onto ``n_grid`` equally spaced angles.

    Parameters
    ----------
    first, second : BallbarResult
        The two runs, of the same nominal radius.
    n_grid : int
        Number of comparison angles (>= 360).

    Raises
    ------
    cosim.errors.AnalysisError
        If the nominal radii differ or ``n_grid`` is too small.
    """
    if not math.isclose(first.radius_m, second.radius_m, rel_tol=1e-9):
        raise AnalysisError(f"the runs have different nominal radii ({first.radius_m} m, "
                            f"{second.radius_m} m)")
    if n_grid < 360:
        raise AnalysisError(f"n_grid = {n_grid} must be >= 360")
    pts = [(r.r_nominal_m * np.cos(r.theta_nominal_rad),
            r.r_nominal_m * np.sin(r.theta_nominal_rad)) for r in (first, second)]
    a, b, _ = fit_circle(np.concatenate([p[0] for p in pts]),
                         np.concatenate([p[1] for p in pts]))
    grid = np.arange(n_grid) * 2.0 * np.pi / n_grid
    radii = []
    for x, y in pts:
        th = np.mod(np.arctan2(y - b, x - a), 2.0 * np.pi)
        r = np.hypot(x - a, y - b)
        radii.append(np.interp(grid, th, r, period=2.0 * np.pi))
    return float(np.max(np.abs(radii[0] - radii[1])))


# ---------------------------------------------------------------------- theory
def first_order_gain(omega_rad_s: float, Kv_1_s: float, feedforward: float = 0.0) -> complex:
    """Steady-state response ``H(jω) = (Kv + j·ff·ω)/(Kv + jω)`` of the loop
    ``x' = ff·x_d' + Kv·(x_d − x)``.

    Parameters
    ----------
    omega_rad_s : float
        Angular frequency, rad/s (``v/R`` on a circle).
    Kv_1_s : float
        Position gain, 1/s (> 0).
    feedforward : float
        Velocity feed-forward fraction (0: none, 1: full).
    """
    if not (math.isfinite(Kv_1_s) and Kv_1_s > 0.0):
        raise AnalysisError(f"Kv_1_s = {Kv_1_s!r} must be > 0")
    return complex(Kv_1_s, feedforward * omega_rad_s) / complex(Kv_1_s, omega_rad_s)


def radius_loss_first_order(
    radius_m: float, speed_m_s: float, Kv_1_s: float, feedforward: float = 0.0
) -> float:
    """Exact steady-state radius loss of a first-order P loop on a circle, m.

    ``Δr = R·(1 − |H(jω)|)``, ``ω = v/R``; without feed-forward
    ``Δr = R·(1 − 1/sqrt(1 + (ω/Kv)²))``.

    Parameters
    ----------
    radius_m : float
        Circle radius R, m.
    speed_m_s : float
        Path speed v, m/s.
    Kv_1_s : float
        Position gain, 1/s.
    feedforward : float
        Velocity feed-forward fraction.
    """
    omega = speed_m_s / radius_m
    return radius_m * (1.0 - abs(first_order_gain(omega, Kv_1_s, feedforward)))


def radius_loss_approx(
    radius_m: float, speed_m_s: float, Kv_1_s: float, feedforward: float = 0.0
) -> float:
    """Small-lag approximation of :func:`radius_loss_first_order`, m:
    ``Δr ≈ (1 − ff²)·v²/(2·R·Kv²)`` (relative error of order ``(ω/Kv)²``).

    Parameters
    ----------
    radius_m, speed_m_s, Kv_1_s, feedforward
        As for :func:`radius_loss_first_order`.
    """
    return (1.0 - feedforward**2) * speed_m_s**2 / (2.0 * radius_m * Kv_1_s**2)


def radius_loss_delayed(
    radius_m: float, speed_m_s: float, Kv_1_s: float, delay_s: float
) -> float:
    """Steady-state radius loss of a P loop whose command acts ``delay_s`` late, m.

    A CNC closes its position loop over the bus: the position it compares was latched at
    the last SYNC and the velocity it commands is held by the drive over the next cycle,
    so the loop is ``x'(t) = Kv·(x_d − x)(t − τ)``:
    ``H(jω) = Kv·e^{−jωτ}/(jω + Kv·e^{−jωτ})`` and ``Δr = R·(1 − |H(jω)|)``, ``ω = v/R``.
    For small ``ωτ`` and ``Kv·τ``, ``Δr ≈ (1 − 2·Kv·τ)·v²/(2·R·Kv²)``: the delay
    *lessens* the loss (the loop's resonance lifts the gain) while it lowers the margin.
    Without feed-forward; ``delay_s = 0`` gives :func:`radius_loss_first_order`.

    Parameters
    ----------
    radius_m : float
        Circle radius R, m.
    speed_m_s : float
        Path speed v, m/s.
    Kv_1_s : float
        Position gain, 1/s.
    delay_s : float
        Loop delay τ, s (>= 0; e.g. 1.5 bus cycles: the latch one cycle before the command,
        and half a cycle of the command held).
    """
    if not (math.isfinite(Kv_1_s) and Kv_1_s > 0.0):
        raise AnalysisError(f"Kv_1_s = {Kv_1_s!r} must be > 0")
    if not (math.isfinite(delay_s) and delay_s >= 0.0):
        raise AnalysisError(f"delay_s = {delay_s!r} must be >= 0")
    omega = speed_m_s / radius_m
    lag = complex(math.cos(omega * delay_s), -math.sin(omega * delay_s))
    h = Kv_1_s * lag / (complex(0.0, omega) + Kv_1_s * lag)
    return radius_m * (1.0 - abs(h))


def radius_loss_sampled_loop(
    radius_m: float, speed_m_s: float, Kv_1_s: float, cycle_s: float
) -> float:
    """Steady-state radius loss of a P loop sampled at ``cycle_s``, m.

    The CNC samples demand and position every cycle ``T`` and holds the velocity command
    ``Kv·(x_d,k − x_k)`` for the cycle (an ideal velocity loop):
    ``x_{k+1} = x_k + Kv·T·(x_d,k − x_k)``, so ``X/X_d = Kv·T/(z − 1 + Kv·T)`` and
    ``Δr = R·(1 − |Kv·T/(e^{jωT} − 1 + Kv·T)|)``. For ``ωT ≪ 1`` the loss is about
    ``(1 − Kv·T)`` times the continuous one of :func:`radius_loss_first_order`.

    Parameters
    ----------
    radius_m : float
        Circle radius R, m.
    speed_m_s : float
        Path speed v, m/s.
    Kv_1_s : float
        Position gain, 1/s (``0 < Kv·T < 2`` for a stable loop).
    cycle_s : float
        Sampling period T, s.
    """
    kt = Kv_1_s * cycle_s
    if not (0.0 < kt < 2.0):
        raise AnalysisError(f"Kv·T = {kt!r} must be in (0, 2) for a stable sampled loop")
    omega = speed_m_s / radius_m
    z = complex(math.cos(omega * cycle_s), math.sin(omega * cycle_s))
    return radius_m * (1.0 - abs(kt / (z - 1.0 + kt)))


def ellipse_first_order(
    radius_m: float,
    speed_m_s: float,
    Kv_x_1_s: float,
    Kv_y_1_s: float,
    *,
    ccw: bool = True,
    feedforward: float = 0.0,
) -> EllipseTheory:
    """Exact steady-state ellipse of two first-order loops following a circle.

    Parameters
    ----------
    radius_m : float
        Circle radius R, m.
    speed_m_s : float
        Path speed v, m/s.
    Kv_x_1_s, Kv_y_1_s : float
        Position gains of the axes, 1/s.
    ccw : bool
        Counter-clockwise (``y_d = +R·sin ωt``) or clockwise (``−R·sin ωt``).
    feedforward : float
        Velocity feed-forward fraction of both axes.

    Returns
    -------
    EllipseTheory
        Semi-axes and orientation (see the module docstring for the derivation).
    """
    omega = speed_m_s / radius_m
    hx = first_order_gain(omega, Kv_x_1_s, feedforward)
    hy = first_order_gain(omega, Kv_y_1_s, feedforward)
    gx, px = abs(hx), math.atan2(hx.imag, hx.real)
    gy, py = abs(hy), math.atan2(hy.imag, hy.real)
    sgn = 1.0 if ccw else -1.0
    M = radius_m * np.array([[gx * math.cos(px), -gx * math.sin(px)],
                             [sgn * gy * math.sin(py), sgn * gy * math.cos(py)]])
    U, S, _ = np.linalg.svd(M)
    orient = _wrap_orientation(math.degrees(math.atan2(U[1, 0], U[0, 0])))
    return EllipseTheory(float(S[0]), float(S[1]), orient)


# ---------------------------------------------------------------------- plot
def _nice_step(value: float) -> float:
    """Smallest 1-2-5 number >= value."""
    if value <= 0.0 or not math.isfinite(value):
        return 1.0
    exp = math.floor(math.log10(value))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0**exp >= value * (1.0 - 1e-12):
            return m * 10.0**exp
    return 10.0 ** (exp + 1)


def ballbar_polar_plot(
    result: BallbarResult,
    *,
    um_per_div: float | None = None,
    centre: str = "lsq",
    reference_div: float = 5.0,
) -> Figure:
    """Polar ballbar plot with the radial error magnified.

    The plot radius of a point is ``reference_div + (r − R)/um_per_div`` divisions, with
    ``r`` its radius about the chosen centre and ``R`` the nominal radius: the dashed
    reference circle (``reference_div`` divisions) is the nominal circle, and each radial
    division is ``um_per_div`` µm of deviation.

    Parameters
    ----------
    result : BallbarResult
        The analysed run.
    um_per_div : float, optional
        Scale, µm of radial deviation per division (> 0); default: the smallest 1-2-5 value
        that keeps the trace within ±2.5 divisions of the reference circle.
    centre : {"lsq", "nominal"}
        Radii about the least-squares centre (centre offset removed, as ballbar reports
        usually show) or about the nominal centre.
    reference_div : float
        Plot radius of the nominal circle, divisions (>= 3).

    Returns
    -------
    matplotlib.figure.Figure
        Made without pyplot, with an Agg canvas (no display needed). The trace is the line
        labelled ``"measured (magnified)"``: the points sorted by angle, the first repeated
        at the end to close it.
    """
    if centre not in ("lsq", "nominal"):
        raise AnalysisError(f"centre = {centre!r} must be 'lsq' or 'nominal'")
    if centre == "lsq":
        theta, r = result.theta_lsq_rad, result.r_lsq_m
    else:
        theta, r = result.theta_nominal_rad, result.r_nominal_m
    dev_um = (r - result.radius_m) * 1e6
    if um_per_div is None:
        um_per_div = _nice_step(float(np.max(np.abs(dev_um))) / 2.5)
    if not (math.isfinite(um_per_div) and um_per_div > 0.0):
        raise AnalysisError(f"um_per_div = {um_per_div!r} must be > 0")
    if reference_div < 3.0:
        raise AnalysisError(f"reference_div = {reference_div!r} must be >= 3")
    fig = Figure(figsize=(6.4, 7.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="polar")
    order = np.argsort(np.mod(theta, 2.0 * np.pi), kind="stable")
    # closed trace: the first point repeated at the end (one turn later)
    th_plot = np.append(theta[order], theta[order][0] + 2.0 * np.pi)
    r_plot = reference_div + np.append(dev_um[order], dev_um[order][0]) / um_per_div
    ref_th = np.linspace(0.0, 2.0 * np.pi, 721)
    ax.plot(ref_th, np.full_like(ref_th, reference_div), "k--", lw=0.8,
            label=f"nominal R = {result.radius_m * 1e3:g} mm")
    ax.plot(th_plot, r_plot, "b-", lw=1.2, label="measured (magnified)")
    r_top = reference_div + 3.0
    ax.set_ylim(0.0, r_top)
    ticks = np.arange(1.0, r_top + 0.5)
    ax.set_yticks(ticks)
    ax.set_yticklabels([f"{(k - reference_div) * um_per_div:+g}" for k in ticks],
                       fontsize=7)
    ax.set_xlabel("angle θ (deg)")
    ax.set_ylabel(f"radial deviation r − R (µm), {um_per_div:g} µm/div", labelpad=28)
    direction = "CCW" if result.ccw else "CW"
    feed = (f", feed {result.feed_m_s * 60e3:g} mm/min" if result.feed_m_s is not None
            else "")
    ax.set_title(
        f"Circular test (ISO 230-4): R = {result.radius_m * 1e3:g} mm{feed}, {direction}\n"
        f"G = {result.circular_deviation_G_m * 1e6:.2f} µm, "
        f"F = {result.radial_deviation_F_m * 1e6:.2f} µm, "
        f"ΔR = {result.radius_change_m * 1e6:+.2f} µm "
        f"({'LSQ' if centre == 'lsq' else 'nominal'} centre)", fontsize=9)
    ax.legend(loc="lower left", bbox_to_anchor=(-0.1, -0.15), fontsize=8)
    return fig
