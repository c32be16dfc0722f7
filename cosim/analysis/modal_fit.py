"""Multi-mode fit of a driving-point FRF in pole-residue form, with residual terms.

:func:`fit_modes` fits ``n`` modes to a compliance FRF (or a mobility/accelerance FRF
converted to compliance), with residual terms for the modes outside the band, and returns
modal stiffness and modal mass at the measurement point. With ``order="minimal"`` the
model holds the ``n`` modes and the residual terms; with ``order="stabilised"`` it also
holds as many further poles as the FRF supports (the servo modes of a closed loop, the
modes just outside the band): a mode fitted without its neighbours' poles is biased by
them. Those poles come from a stabilisation diagram (:mod:`cosim.analysis.stabilisation`)
with the peaks too sharp for the grid (noise) dropped, or from adding broad pole pairs to
the minimal fit while an F test finds them significant, whichever fits significantly
better without splitting a mode."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg, optimize, signal, stats

from cosim.analysis.fit_points import Weights, band_points
from cosim.analysis.frf import Frf
from cosim.analysis.modes import Mode
from cosim.analysis.rational_fit import fit_rational
from cosim.analysis.stabilisation import (
    KIND_POWER,
    FrfKind,
    StabilisationDiagram,
    compliance_points,
    fit_pole_sets,
    mark_stability,
)
from cosim.errors import AnalysisError

__all__ = ["FAR_FACTOR", "MAX_EXTRA_PAIRS", "MAX_GROWN_PAIRS", "NOISE_POLE_STEPS", "FrfKind", "ModalFit", "ModelOrder",
           "fit_modes"]

#: How :func:`fit_modes` chooses the model order.
ModelOrder = Literal["minimal", "stabilised"]

_KIND_POWER = KIND_POWER
#: Pole pairs the fit may add to the ``n_modes`` modes (model orders 2·n_modes ... 2·n_modes
#: + 2·MAX_EXTRA_PAIRS are tried).
MAX_EXTRA_PAIRS = 7
#: Two consecutive orders agree on a mode when f differs by less than this (relative) ...
_AGREE_F = 2e-4
#: ... and ζ by less than this (absolute, 0.02 percentage points).
_AGREE_ZETA = 2e-4
#: A pole pair in the band whose half-power half-width ζ·f_n is below this many grid steps
#: fits noise at a few points, not a mode: it is dropped from the model of its order.
NOISE_POLE_STEPS = 2.0
#: Pole pairs with f_n above this factor times the band's upper edge are dropped from the
#: diagram's models, and the variable projections keep f_n below it (the residual
#: compliance stands for them) and, in :func:`_grow`, above the lower edge over it.
FAR_FACTOR = 10.0
#: Level of the F tests of the order choice and of the check against the minimal fit.
_F_LEVEL = 0.999
#: Pole pairs that the growth from the minimal fit (:func:`_grow`) may add.
MAX_GROWN_PAIRS = 3
#: Starting guesses of each pair :func:`_grow` adds: f_n as multiples of the highest mode's,
#: and ζ.
_GROW_F = (0.6, 0.9, 1.2, 1.6, 2.2)
_GROW_ZETA = (0.1, 0.4)
#: An added pair within this factor of a bound of :func:`_grow` (its least ζ, its least or
#: greatest f_n) is not located by the data: the trial is discarded.
_RAIL = 1.1
#: A model beats another on the cross-validated errors when their mean difference exceeds
#: this many standard errors (one-sided, 99.9 %).
_CV_Z = 3.09
#: How many of those guesses (the best as they stand) are refined, and in how many steps.
_GROW_STARTS = 3
_GROW_NFEV = 40


def _empty_pairs() -> NDArray[np.float64]:
    return np.zeros((0, 2))


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class ModalFit:
    """Result of :func:`fit_modes`: modes in pole-residue form plus residual terms.

    The compliance model is ``X/F(s) = Σ_r (a_r + b_r·s)/(s² + 2ζ_r ω_r s + ω_r²)
    + R_u + R_l/s²``, the sum over the fitted modes and the extra pole pairs; ``R_u`` is
    the residual compliance of modes above the band and ``R_l = 1/m_l`` the mass line of
    modes below it.

    Attributes
    ----------
    modes : list of Mode
        The ``n_modes`` modes asked for, ascending ω_n, each with modal stiffness and modal
        mass.
    numerators : ndarray, shape (n_modes, 2)
        ``(a_r, b_r)`` of each mode, m/N·(rad/s)² and m/N·rad/s.
    residual_compliance_m_per_N : float
        Upper residual R_u, m/N (0 when residuals are off).
    residual_inverse_mass_per_kg : float
        Lower residual R_l, 1/kg (0 when residuals are off).
    frf_kind : str
        Kind of the FRF that was fitted; ``__call__`` returns the model in this kind.
    band_Hz : tuple of float
        Fit band, Hz.
    rms_rel_error : float
        Weighted RMS relative error of the compliance fit.
    extra_pairs : ndarray, shape (n_extra, 2)
        ``(ω_n, ζ)`` (rad/s, 1) of the further pole pairs of the model: other modes (servo
        modes, modes outside the band) and, with ζ >= 1, pairs of real poles.
    extra_numerators : ndarray, shape (n_extra, 2)
        ``(a, b)`` of each extra pair, as ``numerators``.
    n_poles : int
        Model order: poles of the modes and the extra pairs (residual terms not counted).
    stabilisation : StabilisationDiagram or None
        The diagram the order was chosen from.
    """

    modes: list[Mode]
    numerators: NDArray[np.float64]
    residual_compliance_m_per_N: float
    residual_inverse_mass_per_kg: float
    frf_kind: str
    band_Hz: tuple[float, float]
    rms_rel_error: float
    extra_pairs: NDArray[np.float64] = field(default_factory=_empty_pairs)
    extra_numerators: NDArray[np.float64] = field(default_factory=_empty_pairs)
    n_poles: int = 0
    stabilisation: StabilisationDiagram | None = None

    def compliance(self, f_Hz: ArrayLike) -> NDArray[np.complex128]:
        """Model compliance X/F at ``f_Hz`` (Hz), m/N."""
        s = 1j * 2.0 * np.pi * np.asarray(f_Hz, dtype=float)
        Hc = np.full_like(s, self.residual_compliance_m_per_N)
        Hc = Hc + self.residual_inverse_mass_per_kg / s**2
        pairs = [(m.wn_rad_s, m.zeta) for m in self.modes] + [
            (float(wn), float(z)) for wn, z in self.extra_pairs
        ]
        nums = list(self.numerators) + list(self.extra_numerators)
        for (wn, z), (a, b) in zip(pairs, nums, strict=True):
            Hc = Hc + (a + b * s) / (s**2 + 2 * z * wn * s + wn**2)
        return Hc

    def __call__(self, f_Hz: ArrayLike) -> NDArray[np.complex128]:
        """Model FRF at ``f_Hz`` in the fitted kind (compliance, mobility or accelerance)."""
        s = 1j * 2.0 * np.pi * np.asarray(f_Hz, dtype=float)
        return self.compliance(f_Hz) * s ** _KIND_POWER[self.frf_kind]


def _modal_basis(
    s: NDArray[np.complex128], wz: NDArray[np.float64], residuals: bool
) -> NDArray[np.complex128]:
    cols = []
    for wn, z in wz.reshape(-1, 2):
        q = s**2 + 2 * z * wn * s + wn**2
        cols += [1.0 / q, s / q]
    if residuals:
        cols += [np.ones_like(s), 1.0 / s**2]
    return np.stack(cols, axis=1)


def _modal_linear(
    s: NDArray[np.complex128],
    Hc: NDArray[np.complex128],
    rw: NDArray[np.float64],
    wz: NDArray[np.float64],
    residuals: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Real linear coefficients for fixed poles; returns (coefficients, residual vector)."""
    B = _modal_basis(s, wz, residuals) * rw[:, None]
    y = Hc * rw
    A = np.concatenate([B.real, B.imag], axis=0)
    yr = np.concatenate([y.real, y.imag])
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    coef = linalg.lstsq(A / scale, yr, lapack_driver="gelsy")[0] / scale
    return coef, A @ coef - yr


def _modal_residual_fast(
    s: NDArray[np.complex128],
    Hc: NDArray[np.complex128],
    rw: NDArray[np.float64],
    wz: NDArray[np.float64],
    residuals: bool,
) -> NDArray[np.float64]:
    """The residual vector of :func:`_modal_linear` by the normal equations (columns scaled
    to unit norm, one step of iterative refinement): ten times faster than a QR-based
    solve for the small models of :func:`_grow`, accurate to well below the noise of a
    measured FRF. Falls back to :func:`_modal_linear` if the Cholesky factorisation fails."""
    B = _modal_basis(s, wz, residuals) * rw[:, None]
    y = Hc * rw
    A = np.concatenate([B.real, B.imag], axis=0)
    yr = np.concatenate([y.real, y.imag])
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    As = A / scale
    try:
        cf = linalg.cho_factor(As.T @ As)
        c = linalg.cho_solve(cf, As.T @ yr)
        r = As @ c - yr
        c = c - linalg.cho_solve(cf, As.T @ r)
    except (np.linalg.LinAlgError, ValueError):
        return _modal_linear(s, Hc, rw, wz, residuals)[1]
    return np.asarray(As @ c - yr, dtype=np.float64)


def _pairs_of_poles(poles: NDArray[np.complex128]) -> NDArray[np.float64]:
    """Real quadratics ``s² + 2ζω_n s + ω_n²`` of the poles: one per complex pair, and one
    per two real poles (paired by magnitude; ζ >= 1). An odd real pole is dropped."""
    rows = []
    real = sorted(-abs(p.real) for p in poles if abs(p.imag) <= 1e-9 * abs(p))
    for p in poles:
        if abs(p.imag) > 1e-9 * abs(p):
            wn = abs(p)
            rows.append((wn, -p.real / wn))
    real.sort(key=abs)
    for p1, p2 in zip(real[0::2], real[1::2], strict=False):
        wn = float(np.sqrt(p1 * p2))
        rows.append((wn, -(p1 + p2) / (2.0 * wn)))
    return np.array(rows, dtype=float).reshape(-1, 2)


def _noise_pairs(
    wz: NDArray[np.float64], band_Hz: tuple[float, float], df_Hz: float
) -> NDArray[np.bool_]:
    """Rows of ``wz`` (``(ω_n, ζ)``, rad/s) that fit noise: oscillating pairs within the
    band (widened by :data:`NOISE_POLE_STEPS` grid steps ``df_Hz``) whose half-power
    half-width ζ·f_n is below :data:`NOISE_POLE_STEPS` grid steps: such a peak rests on a
    handful of points, and a vector fit of a noisy FRF puts its spare poles there."""
    f_n = wz[:, 0] / (2.0 * np.pi)
    margin = NOISE_POLE_STEPS * df_Hz
    near = (f_n >= band_Hz[0] - margin) & (f_n <= band_Hz[1] + margin)
    return near & (wz[:, 1] < 1.0) & (wz[:, 1] * f_n < margin)


def _near_band(wz: NDArray[np.float64], band_Hz: tuple[float, float]) -> NDArray[np.bool_]:
    """Rows of ``wz`` with f_n below :data:`FAR_FACTOR` times the band's upper edge: a
    pair far above the band is, over the band, a constant within 1 %, which the residual
    compliance already is; the two together are ill-determined. (Pairs below the band are
    kept: the closed position loop's poles sit there, and a mass line does not stand for
    them.)"""
    return np.asarray(wz[:, 0] / (2.0 * np.pi) <= band_Hz[1] * FAR_FACTOR)


def _pick_modes(
    s: NDArray[np.complex128], rw: NDArray[np.float64], wz: NDArray[np.float64],
    coef: NDArray[np.float64], band_Hz: tuple[float, float], n_modes: int,
    previous: NDArray[np.float64] | None = None,
) -> NDArray[np.intp] | None:
    """Rows of ``wz`` that are the ``n_modes`` dominant modes: in the band, 0 < ζ < 1, the
    largest compliance terms ``(a + b·s)/(s² + 2ζω_n s + ω_n²)`` in the fit's weighted
    norm over the points ``s`` (weights ``rw``), so that a pole too sharp for the grid,
    fitting noise at a point or two, does not count; ascending ω_n (None if too few).

    With the pairs of the previous order (``previous``), only pairs that have a neighbour
    there (within 1 % in f and 25 % in ζ) are taken, unless too few have one: a pole that
    only fits noise wanders from order to order."""
    w_lo, w_hi = 2.0 * np.pi * band_Hz[0], 2.0 * np.pi * band_Hz[1]
    nums = coef[: 2 * wz.shape[0]].reshape(-1, 2)
    ok = (wz[:, 0] >= w_lo) & (wz[:, 0] <= w_hi) & (wz[:, 1] > 0) & (wz[:, 1] < 1)
    idx = np.flatnonzero(ok)
    if idx.size < n_modes:
        return None
    if previous is not None and previous.size:
        near = np.array([
            np.any((np.abs(previous[:, 0] / wz[i, 0] - 1.0) <= 0.01)
                   & (np.abs(previous[:, 1] - wz[i, 1]) <= 0.25 * wz[i, 1]))
            for i in idx
        ])
        if np.count_nonzero(near) >= n_modes:
            idx = idx[near]
    wn, z = wz[idx, 0], wz[idx, 1]
    q = s[:, None] ** 2 + 2.0 * z * wn * s[:, None] + wn**2
    term = (nums[idx, 0] + nums[idx, 1] * s[:, None]) / q * rw[:, None]
    size = np.linalg.norm(term, axis=0)
    top = idx[np.argsort(size)[::-1][:n_modes]]
    return top[np.argsort(wz[top, 0])]


@dataclass(frozen=True)
class _OrderFit:
    n_poles: int
    wz: NDArray[np.float64]  # every pair of the model
    picked: NDArray[np.intp]  # rows of wz that are the modes
    cost: float

    @property
    def modes_wz(self) -> NDArray[np.float64]:
        return self.wz[self.picked]


def _disagreement(a: _OrderFit, b: _OrderFit) -> float:
    """How far two orders' modes differ, in units of the agreement tolerances."""
    fa, fb = a.modes_wz, b.modes_wz
    df = np.abs(fb[:, 0] / fa[:, 0] - 1.0) / _AGREE_F
    dz = np.abs(fb[:, 1] - fa[:, 1]) / _AGREE_ZETA
    return float(max(np.max(df), np.max(dz)))


def _confirms(a: _OrderFit, b: _OrderFit) -> bool:
    """Whether the fit ``b`` of more poles gives the modes of ``a`` (within 0.02 % in f and
    0.02 percentage points in ζ). A fit whose spare poles fitted noise and were dropped
    holds no more poles than ``a`` and confirms nothing."""
    return b.n_poles > a.n_poles and _disagreement(a, b) <= 1.0


def _insignificant(a: _OrderFit, b: _OrderFit, n_real: int, n_residual: int) -> bool:
    """Whether the pole pairs that order ``b`` adds to order ``a`` do not lower the cost
    significantly: an F test of the two nested least-squares fits (4 parameters per pair;
    ``n_real`` real equations) at the 99.9 % level. On an FRF with noise the cost stops
    falling at the noise floor."""
    dof = n_real - (2 * b.n_poles + n_residual)
    dp = 2 * (b.n_poles - a.n_poles)
    if dp <= 0:  # no more poles (the higher order's spare pairs fitted noise and were dropped)
        return True
    if dof <= 0 or b.cost <= 0:
        return False
    F = ((a.cost - b.cost) / dp) / (b.cost / dof)
    return bool(F < stats.f.ppf(_F_LEVEL, dp, dof))


def _suffices(fits: list[_OrderFit], i: int, n_real: int, n_residual: int,
              final: bool) -> bool | None:
    """Whether order ``fits[i]`` suffices: the next order gives the same modes (within
    0.02 % in f and 0.02 percentage points in ζ), or neither of the next two orders lowers
    the cost significantly (:func:`_insignificant`; two, since a vector fit of one order
    may land in a poor local solution). None: undecided until the next order is fitted
    (``final``: no further order comes, decide on what there is)."""
    if i + 1 >= len(fits):
        return None
    a = fits[i]
    if _confirms(a, fits[i + 1]):
        return True
    nxt = fits[i + 1 : i + 3]
    if len(nxt) < 2 and not final:
        return None
    return all(_insignificant(a, b, n_real, n_residual) for b in nxt)


def _first_sufficient(fits: list[_OrderFit], n_real: int, n_residual: int,
                      final: bool) -> _OrderFit | None:
    """The lowest order that suffices (:func:`_suffices`), None if none does (yet)."""
    for i in range(len(fits)):
        ok = _suffices(fits, i, n_real, n_residual, final)
        if ok is None:
            return None
        if ok:
            if _confirms(fits[i], fits[i + 1]):
                return fits[i]
            # At the noise floor: one pair more than the F test asks for, as a misfit
            # below the noise (a servo mode's tail) still biases ζ.
            return fits[min(i + 1, len(fits) - 1)]
    return None


def _log_w_bounds(band_Hz: tuple[float, float], w_ref: float) -> float:
    """Upper bound of ``log(ω_n/w_ref)`` in the variable projections: f_n at most
    :data:`FAR_FACTOR` times the band's upper edge (:func:`_near_band`)."""
    return float(np.log(2.0 * np.pi * band_Hz[1] * FAR_FACTOR / w_ref))


def _polish(
    s: NDArray[np.complex128], Hc: NDArray[np.complex128], rw: NDArray[np.float64],
    fit: _OrderFit, residuals: bool, band_Hz: tuple[float, float], df_Hz: float,
) -> _OrderFit:
    """Nonlinear least squares on all poles of the chosen order (variable projection: the
    numerators and residual terms solved linearly for each trial), from the vector fit.
    The result is kept when it lowers the cost, keeps the modes within 1 % in f and makes
    no pair a noise pair (:func:`_noise_pairs`)."""
    w_ref = float(np.sqrt(np.abs(s[0]) * np.abs(s[-1])))
    is_mode = np.zeros(fit.wz.shape[0], dtype=bool)
    is_mode[fit.picked] = True
    th0 = np.column_stack([np.log(fit.wz[:, 0] / w_ref), fit.wz[:, 1]]).ravel()
    hi_w = _log_w_bounds(band_Hz, w_ref)
    lb = np.column_stack([np.full(is_mode.size, -np.inf), np.full(is_mode.size, 1e-6)]).ravel()
    ub = np.column_stack([np.full(is_mode.size, hi_w),
                          np.where(is_mode, 0.99, 1e3)]).ravel()
    th0 = np.clip(th0, lb + 1e-9, ub - 1e-9)

    def to_wz(th: NDArray[np.float64]) -> NDArray[np.float64]:
        t = th.reshape(-1, 2)
        return np.column_stack([w_ref * np.exp(t[:, 0]), t[:, 1]]).ravel()

    def fun(th: NDArray[np.float64]) -> NDArray[np.float64]:
        return _modal_linear(s, Hc, rw, to_wz(th), residuals)[1]

    try:
        res = optimize.least_squares(fun, th0, bounds=(lb, ub), method="trf",
                                     xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    except (ValueError, np.linalg.LinAlgError):
        return fit
    cost = float(res.fun @ res.fun)
    wz = to_wz(res.x).reshape(-1, 2)
    moved = np.abs(wz[fit.picked, 0] / fit.wz[fit.picked, 0] - 1.0)
    if (not np.all(np.isfinite(wz)) or cost >= fit.cost or np.any(moved > 0.01)
            or np.any(_noise_pairs(wz, band_Hz, df_Hz))):
        return fit
    return _OrderFit(fit.n_poles, wz, fit.picked, cost)


def _f_significant(cost_a: float, cost_b: float, dp: int, dof: int) -> bool:
    """Whether the nested fit b (``dp`` real parameters more than a, ``dof`` degrees of
    freedom left) lowers the cost of a significantly: F test at :data:`_F_LEVEL`."""
    if dp <= 0 or dof <= 0:
        return False
    if cost_b <= 0:
        return cost_a > 0
    F = ((cost_a - cost_b) / dp) / (cost_b / dof)
    return bool(F > stats.f.ppf(_F_LEVEL, dp, dof))


def _splits_a_mode(wz: NDArray[np.float64], n_modes: int) -> bool:
    """Whether an extra pair (rows ``n_modes:`` of ``wz``) shares a mode's peak: f_n within
    the mode's half-power half-width (``|f/f_m − 1| < ζ_m``) and damped less than twice
    the mode. Two such poles split one resonance between them."""
    for wm, zm in wz[:n_modes]:
        for wx, zx in wz[n_modes:]:
            if abs(wx / wm - 1.0) < zm and zx < 2.0 * zm:
                return True
    return False


def _cv_better(new: NDArray[np.float64], old: NDArray[np.float64]) -> bool:
    """Whether the cross-validated errors ``new`` (per point, :func:`_cv_errors`) are
    smaller than ``old``: a one-sided paired test of their differences at :data:`_CV_Z`
    standard errors (the differences of a few heavily weighted points spread them, so
    that those points alone cannot pass it)."""
    d = old - new
    if d.size < 2:
        return False
    return bool(np.mean(d) > _CV_Z * np.std(d, ddof=1) / np.sqrt(d.size))


def _cv_errors(
    s: NDArray[np.complex128], Hc: NDArray[np.complex128], rw: NDArray[np.float64],
    wz: NDArray[np.float64], n_modes: int, residuals: bool, df_Hz: float,
) -> NDArray[np.float64]:
    """Two-fold cross-validated squared errors, per point, of the model with the pairs
    ``wz`` (the first ``n_modes`` the modes): its poles refined (variable projection, from
    ``wz``, bounded as in :func:`_grow`) and its numerators and residual terms fitted on
    the even points give the weighted errors at the odd points, and the other way round.
    The noise of neighbouring points of an FRF is independent, so a pole pair that fits
    noise on one half raises the errors on the other, where a pair that fits a real
    feature lowers them; unlike the F test, this holds however far the coherence weights
    of a few averages are from the true variances."""
    w_lo = float(np.abs(s[0]))
    w_ref = float(np.sqrt(np.abs(s[0]) * np.abs(s[-1])))
    hi_w = _log_w_bounds((w_lo / (2 * np.pi), float(np.abs(s[-1])) / (2 * np.pi)), w_ref)
    n_pairs = wz.shape[0]
    is_mode = np.arange(n_pairs) < n_modes
    z_lb = NOISE_POLE_STEPS * 2.0 * np.pi * df_Hz / w_lo
    lb = np.column_stack([np.full(n_pairs, -np.inf), np.where(is_mode, 1e-6, z_lb)]).ravel()
    ub = np.column_stack([np.full(n_pairs, hi_w), np.where(is_mode, 0.99, 1e3)]).ravel()
    th0 = np.clip(np.column_stack([np.log(wz[:, 0] / w_ref), wz[:, 1]]).ravel(),
                  lb + 1e-9, ub - 1e-9)

    def to_wz(th: NDArray[np.float64]) -> NDArray[np.float64]:
        t = th.reshape(-1, 2)
        return np.column_stack([w_ref * np.exp(t[:, 0]), t[:, 1]]).ravel()

    err = np.zeros(s.size)
    for a in (0, 1):
        fs, ts = slice(a, None, 2), slice(1 - a, None, 2)

        def fun(th: NDArray[np.float64], fs: slice = fs) -> NDArray[np.float64]:
            return _modal_residual_fast(s[fs], Hc[fs], rw[fs], to_wz(th), residuals)

        try:
            res = optimize.least_squares(fun, th0, bounds=(lb, ub), method="trf",
                                         max_nfev=_GROW_NFEV)
            w_half = to_wz(res.x)
        except (ValueError, np.linalg.LinAlgError):
            w_half = wz.ravel()
        coef, _ = _modal_linear(s[fs], Hc[fs], rw[fs], w_half, residuals)
        B = _modal_basis(s[ts], w_half, residuals) * rw[ts][:, None]
        y = Hc[ts] * rw[ts]
        err[ts] = np.abs(B @ coef - y) ** 2
    return err


def _grow(
    s: NDArray[np.complex128], Hc: NDArray[np.complex128], rw: NDArray[np.float64],
    modes_wz: NDArray[np.float64], cost0: float, residuals: bool, df_Hz: float,
) -> _OrderFit:
    """The minimal fit's modes (rows of ``modes_wz``, cost ``cost0``) with pole pairs added
    one at a time while each lowers the cost significantly (F test at :data:`_F_LEVEL`).

    Each added pair starts from broad guesses (:data:`_GROW_F` × the highest mode's f_n,
    ζ in :data:`_GROW_ZETA`); all poles are then refined by variable projection, the added
    pairs held to a half-power half-width of at least :data:`NOISE_POLE_STEPS` grid steps
    (at the band's lower edge), so that they cannot fit noise at a few points. A trial is
    discarded if a mode moves by more than its half-power half-width or an added pair
    splits a mode (:func:`_splits_a_mode`)."""
    n_modes = modes_wz.shape[0]
    n_real, n_res = 2 * s.size, 2 if residuals else 0
    w_lo = float(np.abs(s[0]))
    w_ref = float(np.sqrt(np.abs(s[0]) * np.abs(s[-1])))
    z_lb = NOISE_POLE_STEPS * 2.0 * np.pi * df_Hz / w_lo
    hi_w = _log_w_bounds((w_lo / (2 * np.pi), float(np.abs(s[-1])) / (2 * np.pi)), w_ref)
    cur = _OrderFit(2 * n_modes, modes_wz, np.arange(n_modes), cost0)

    def to_wz(th: NDArray[np.float64]) -> NDArray[np.float64]:
        t = th.reshape(-1, 2)
        return np.column_stack([w_ref * np.exp(t[:, 0]), t[:, 1]]).ravel()

    def fun(th: NDArray[np.float64]) -> NDArray[np.float64]:
        return _modal_residual_fast(s, Hc, rw, to_wz(th), residuals)

    cv_cur: NDArray[np.float64] | None = None
    for _ in range(MAX_GROWN_PAIRS):
        n_pairs = cur.wz.shape[0] + 1
        is_mode = np.arange(n_pairs) < n_modes
        lb = np.column_stack([np.full(n_pairs, -np.inf),
                              np.where(is_mode, 1e-6, z_lb)]).ravel()
        ub = np.column_stack([np.full(n_pairs, hi_w), np.where(is_mode, 0.99, 1e3)]).ravel()
        trial: _OrderFit | None = None
        seeds = [np.vstack([cur.wz, [[fk * float(np.max(modes_wz[:, 0])), zk]]])
                 for fk, zk in itertools.product(_GROW_F, _GROW_ZETA)]
        # the _GROW_STARTS seeds with the lowest cost as they stand are refined
        seed_cost = [float(np.sum(_modal_residual_fast(s, Hc, rw, sd.ravel(), residuals) ** 2))
                     for sd in seeds]
        for k in np.argsort(seed_cost)[:_GROW_STARTS]:
            seed = seeds[int(k)]
            th0 = np.column_stack([np.log(seed[:, 0] / w_ref), seed[:, 1]]).ravel()
            th0 = np.clip(th0, lb + 1e-9, ub - 1e-9)
            try:
                res = optimize.least_squares(fun, th0, bounds=(lb, ub), method="trf",
                                             max_nfev=_GROW_NFEV)
            except (ValueError, np.linalg.LinAlgError):
                continue
            wz = to_wz(res.x).reshape(-1, 2)
            r = _modal_linear(s, Hc, rw, wz.ravel(), residuals)[1]
            cost = float(r @ r)
            moved = np.abs(wz[:n_modes, 0] / modes_wz[:, 0] - 1.0) > modes_wz[:, 1]
            t = res.x.reshape(-1, 2)[n_modes:]
            railed = (t[:, 1] < _RAIL * z_lb) | (t[:, 0] > hi_w - np.log(_RAIL))
            if (not np.all(np.isfinite(wz)) or np.any(moved) or np.any(railed)
                    or _splits_a_mode(wz, n_modes)):
                continue
            if trial is None or cost < trial.cost:
                trial = _OrderFit(2 * n_pairs, wz, np.arange(n_modes), cost)
        if trial is None or not _f_significant(
            cur.cost, trial.cost, 4, n_real - (2 * trial.n_poles + n_res)
        ):
            break
        cv_trial = _cv_errors(s, Hc, rw, trial.wz, n_modes, residuals, df_Hz)
        if cv_cur is None:
            cv_cur = _cv_errors(s, Hc, rw, cur.wz, n_modes, residuals, df_Hz)
        if not _cv_better(cv_trial, cv_cur):
            break
        cur, cv_cur = trial, cv_trial
    return cur


def _fit_minimal(
    frf: Frf, band_Hz: tuple[float, float], n_modes: int, frf_kind: FrfKind,
    residuals: bool, weights: Weights,
) -> ModalFit:
    """``n_modes`` pole pairs and the residual terms only (``order="minimal"``): the poles
    by nonlinear least squares on the relative error, the numerators and residual terms
    solved linearly for each trial (variable projection), started from peak picking and
    from a rational fit; the best converged result is kept."""
    n_lin = 2 * n_modes + (2 if residuals else 0)
    f, H, w = band_points(frf, band_Hz, weights, 2 * n_modes + n_lin)
    s: NDArray[np.complex128] = np.asarray(1j * 2.0 * np.pi * f, dtype=np.complex128)
    Hc = H / s ** _KIND_POWER[frf_kind]
    rw = np.sqrt(w) / np.abs(Hc)  # relative error, weighted

    starts: list[NDArray[np.float64]] = []
    # Start 1: peak picking on |compliance| with a half-power-like damping guess.
    mag = np.abs(Hc)
    peaks, props = signal.find_peaks(mag, prominence=0.0)
    if peaks.size >= n_modes:
        top = peaks[np.argsort(props["prominences"])[::-1][:n_modes]]
        wn0 = np.sort(2.0 * np.pi * f[top])
        starts.append(np.column_stack([wn0, np.full(n_modes, 0.03)]).ravel())
    # Start 2: rational fit of the compliance; its n_modes least damped in-band pairs.
    try:
        rf = fit_rational(
            Frf(f, Hc, None), (float(f[0]), float(f[-1])), 2 * n_modes, 2 * n_modes,
            fit_delay=False, weights=w,
        )
        cand = [m for m in rf.pole_modes if f[0] <= m.f_Hz <= f[-1] and 0 < m.zeta < 1]
        if len(cand) >= n_modes:
            cand = sorted(sorted(cand, key=lambda m: m.zeta)[:n_modes], key=lambda m: m.wn_rad_s)
            starts.append(np.array([[m.wn_rad_s, m.zeta] for m in cand]).ravel())
    except AnalysisError:
        pass
    if not starts:
        raise AnalysisError(
            f"found no starting guess for {n_modes} mode(s) in band {band_Hz} Hz "
            f"({peaks.size} peak(s) in |H|)"
        )

    w_ref = float(np.sqrt(2.0 * np.pi * f[0] * 2.0 * np.pi * f[-1]))

    def to_wz(th: NDArray[np.float64]) -> NDArray[np.float64]:
        t = th.reshape(-1, 2)
        return np.column_stack([w_ref * np.exp(t[:, 0]), t[:, 1]]).ravel()

    def fun(th: NDArray[np.float64]) -> NDArray[np.float64]:
        return _modal_linear(s, Hc, rw, to_wz(th), residuals)[1]

    best: tuple[float, NDArray[np.float64]] | None = None
    for wz0 in starts:
        t0 = wz0.reshape(-1, 2)
        th0 = np.column_stack([np.log(t0[:, 0] / w_ref), t0[:, 1]]).ravel()
        lb = np.tile([-np.inf, 1e-6], n_modes)
        ub = np.tile([np.inf, 0.99], n_modes)
        th0 = np.clip(th0, lb + 1e-9, ub - 1e-9)
        res = optimize.least_squares(fun, th0, bounds=(lb, ub), method="trf",
                                     xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=4000)
        cost = float(res.fun @ res.fun)
        if np.all(np.isfinite(res.x)) and (best is None or cost < best[0]):
            best = (cost, res.x)
    if best is None:
        raise AnalysisError(f"the modal fit in band {band_Hz} Hz gave no finite result")
    cost, th = best
    wz = to_wz(th).reshape(-1, 2)
    order = np.argsort(wz[:, 0])
    wz = wz[order]
    coef, _ = _modal_linear(s, Hc, rw, wz.ravel(), residuals)
    nums = coef[: 2 * n_modes].reshape(-1, 2)
    modes: list[Mode] = []
    for (wn, z), (a, b) in zip(wz, nums, strict=True):
        p = complex(-z * wn, wn * np.sqrt(1.0 - z**2))
        c = a + b * p
        A = float(np.sign(c.real) * abs(c)) if c.real != 0 else float(abs(c))
        m_r = 1.0 / A if A != 0 else float("inf")
        modes.append(Mode(float(wn), float(z), float(wn**2 * m_r), float(m_r)))
    R_u = float(coef[2 * n_modes]) if residuals else 0.0
    R_l = float(coef[2 * n_modes + 1]) if residuals else 0.0
    return ModalFit(
        modes=modes,
        numerators=nums,
        residual_compliance_m_per_N=R_u,
        residual_inverse_mass_per_kg=R_l,
        frf_kind=frf_kind,
        band_Hz=(float(band_Hz[0]), float(band_Hz[1])),
        rms_rel_error=float(np.sqrt(cost / (2.0 * np.sum(w)))),
    )


def fit_modes(
    frf: Frf,
    band_Hz: tuple[float, float],
    n_modes: int,
    *,
    frf_kind: FrfKind = "compliance",
    residuals: bool = True,
    weights: Weights = "coherence",
    order: ModelOrder = "stabilised",
) -> ModalFit:
    """Fit ``n_modes`` modes to a driving-point FRF; modal stiffness and mass included.

    With ``order="minimal"`` the model holds the ``n_modes`` pole pairs and the residual
    terms only (:func:`_fit_minimal`). With ``order="stabilised"`` (the default) the
    compliance is fitted with ``n_modes`` pole pairs and, besides them, further pairs for
    what else shapes the FRF in the band (the servo modes of a closed loop, modes just
    outside the band), always with the residual terms. Two candidate models are built:

    1. **Stabilisation diagram.** Vector fits of rising order, ``2·n_modes`` up to
       ``2·(n_modes +`` :data:`MAX_EXTRA_PAIRS` ``)`` poles, on the relative error
       (:func:`cosim.analysis.stabilisation.fit_pole_sets`). At each order two kinds of
       pairs are dropped: *noise pairs*, in the band with a half-power half-width ζ·f_n
       below :data:`NOISE_POLE_STEPS` grid steps (a vector fit of a noisy FRF spends its
       spare poles on such peaks, which rest on a few points), and pairs above
       :data:`FAR_FACTOR` times the band's upper edge (a constant over the band, as the
       residual compliance). The numerators and residual terms follow by linear least
       squares; the modes are the ``n_modes`` physical pairs (in band, 0 < ζ < 1, not
       noise pairs) whose terms weigh most in the fit, among those with a neighbour at
       the previous order (1 % in f, 25 % in ζ). The order is the lowest whose modes a
       fit of more poles confirms (0.02 % in f, 0.02 percentage points in ζ); else, where
       neither of the next two orders lowers the cost significantly (F test at 99.9 %),
       one order above; else the order that agrees best with the next. It is refined by
       variable projection over all its poles (kept if it lowers the cost, moves no mode
       by more than 1 % and makes no noise pair).
    2. **Growth from the minimal fit.** The minimal fit's modes, with one pole pair after
       another added (at most :data:`MAX_GROWN_PAIRS`) while each lowers the cost
       significantly (F test of the nested least-squares fits at 99.9 %) *and* lowers the
       two-fold cross-validated errors significantly (poles and numerators fitted on the
       even points give the errors at the odd ones and the other way round; a one-sided
       paired test of the per-point differences at 99.9 %). With the coherence of a few
       averages the weights are far from the true inverse variances and the F test alone
       takes noise for poles; noise does not carry over from one point to its
       neighbours. Each added pair starts from broad guesses (ζ 0.1 or 0.4, f_n 0.6 to
       2.2 times the highest mode's) and all poles are refined by variable projection,
       the added pairs held to a half-power half-width of at least
       :data:`NOISE_POLE_STEPS` grid steps (at the band's lower edge) and to f_n below
       :data:`FAR_FACTOR` times its upper edge. A trial is discarded if a mode moves by
       more than its half-power half-width, an added pair ends on one of those bounds
       (the data do not locate it), or an added pair lies within a mode's half-power band
       damped less than twice the mode (one resonance split between two poles).

    The diagram's model is taken when its modes are confirmed by the next order and it
    lowers the minimal fit's cost significantly (the noise-free case; the growth is then
    skipped), or when it splits no mode and fits better than the grown model both by the
    F test and on the cross-validated errors, or when the minimal fit's modes are not
    physical; otherwise the grown model, which is the minimal fit itself (``n_poles =
    2·n_modes``) when no added pair passes: on a noisy FRF the stabilised order falls
    back to the minimal fit rather than take noise for poles.

    Measured: on noise-free FRFs of the linear rack-and-pinion model (50 randomised plants,
    ``benchmarks/modal_fit_accuracy.py --plants 50``) it recovers the structural mode's
    closed-loop eigenvalue to 0.017 % in f and 0.016 percentage points in ζ (max) where the
    minimal fit is off by up to 0.58 % and 0.69 percentage points. On simulated H1
    measurements with two averages (``benchmarks/modal_fit_noise.py --plants 50
    --noise-seeds 1,2,3``: 150 fits per level; σ is the relative error where |H| is at
    its median, several times more at the antiresonances), max and median |Δf| (%) and
    |Δζ| (percentage points) over the fits that do not report a spurious mode:

    =====  ==========  ======  ======  ======  ======  ========
    σ      order       max Δf  med Δf  max Δζ  med Δζ  spurious
    =====  ==========  ======  ======  ======  ======  ========
    1 %    minimal     0.535   0.050   0.656   0.017   0
    1 %    stabilised  0.174   0.007   0.154   0.007   0
    5 %    minimal     0.482   0.060   1.256   0.043   1
    5 %    stabilised  0.482   0.060   1.256   0.043   1
    20 %   minimal     1.582   0.235   6.275   0.278   6
    20 %   stabilised  1.582   0.235   6.275   0.278   6
    =====  ==========  ======  ======  ======  ======  ========

    (at 5 % and 20 % no added pair passes the paired cross-validation test and every fit
    is the minimal one; comparing the cross-validated costs without the test, the
    stabilised order was worse there: at 20 % median |Δf| 0.28 % against 0.23 %). On the
    rack-and-pinion shaker test through the FMU with 2 repeats at Kv = 2 (m/min)/mm (a
    relative error of about 25 %), where the diagram's order choice alone took 10 poles
    and put the 32 Hz mode at 33.05 Hz with ζ 1.17 % (3.0 % in the model), it is the
    minimal fit: 32.25 Hz, 3.70 % and 35.69 Hz, 2.62 % (the fit of the linear model's
    noise-free FRF: 32.00 Hz, 3.00 % and 35.80 Hz, 2.65 %). It takes 0.5–1 s per fit where
    the minimal fit takes 0.05–0.4 s (single-threaded BLAS).

    Modal mass and stiffness assume a driving-point FRF with the mode shape normalised to
    1 at the measurement point (as the paper's tool-tip tables): with the residue
    ``R_r`` of pole ``p_r``, the modal constant is ``A_r = 2·ω_d·|R_r| = |a_r + b_r·p_r|``
    (signed as Re(a_r + b_r·p_r)), ``m_r = 1/A_r`` and ``k_r = ω_r²·m_r``.

    Parameters
    ----------
    frf : Frf
        Single-output FRF: compliance (m/N), mobility ((m/s)/N) or accelerance
        ((m/s²)/N), as given by ``frf_kind``.
    band_Hz : (float, float)
        Fit band, Hz.
    n_modes : int
        Number of modes to report (>= 1): the dominant ones in the band.
    frf_kind : {'compliance', 'mobility', 'accelerance'}
        Kind of ``frf``; it is divided by (jω)^k to give compliance.
    residuals : bool
        Add residual compliance and a mass line for out-of-band modes.
    weights
        As in :func:`fit_rational`.
    order : {'minimal', 'stabilised'}
        The model order: ``n_modes`` pairs, or as many more as the FRF supports (the
        stabilisation diagram or the growth from the minimal fit, above).

    Returns
    -------
    ModalFit
        With ``order="stabilised"`` also the extra pairs of the chosen model, its order
        (``2·n_modes`` when it is the minimal fit) and the stabilisation diagram.

    Raises
    ------
    AnalysisError
        If ``n_modes`` or ``frf_kind`` is invalid, the band has too few points, or no
        order gives ``n_modes`` oscillating modes in the band.
    """
    if n_modes < 1:
        raise AnalysisError(f"n_modes = {n_modes} must be >= 1")
    if frf_kind not in _KIND_POWER:
        raise AnalysisError(f"frf_kind = {frf_kind!r}; use one of {sorted(_KIND_POWER)}")
    if order == "minimal":
        return _fit_minimal(frf, band_Hz, n_modes, frf_kind, residuals, weights)
    if order != "stabilised":
        raise AnalysisError(f"order = {order!r}; use 'minimal' or 'stabilised'")
    return _fit_stabilised(frf, band_Hz, n_modes, frf_kind, residuals, weights)


def _modes_of(wz: NDArray[np.float64], nums: NDArray[np.float64]) -> list[Mode]:
    """Modes with modal stiffness and mass from pairs ``(ω_n, ζ)`` and numerators."""
    modes: list[Mode] = []
    for (wn, z), (a, b) in zip(wz, nums, strict=True):
        p = complex(-z * wn, wn * np.sqrt(1.0 - z**2))
        c = a + b * p
        A = float(np.sign(c.real) * abs(c)) if c.real != 0 else float(abs(c))
        m_r = 1.0 / A if A != 0 else float("inf")
        modes.append(Mode(float(wn), float(z), float(wn**2 * m_r), float(m_r)))
    return modes


def _choose(
    s: NDArray[np.complex128], Hc: NDArray[np.complex128], rw: NDArray[np.float64],
    vf: _OrderFit, minimal: ModalFit, w_sum: float, residuals: bool, df_Hz: float,
) -> _OrderFit:
    """The model of :func:`fit_modes` with ``order="stabilised"``: the growth from the
    minimal fit (:func:`_grow`), unless the order from the stabilisation diagram (``vf``)
    splits no mode and fits better than it (F test, or with no more poles a lower cost,
    and on the cross-validated errors, :func:`_cv_better`), or the minimal fit's modes are
    not physical (outside the band, ζ outside (0, 1), or too sharp for the grid)."""
    n_modes = len(minimal.modes)
    mwz = np.array([[m.wn_rad_s, m.zeta] for m in minimal.modes])
    w_lo, w_hi = float(np.abs(s[0])), float(np.abs(s[-1]))
    physical = ((mwz[:, 0] >= w_lo) & (mwz[:, 0] <= w_hi) & (mwz[:, 1] > 0)
                & (mwz[:, 1] < 1) & ~_noise_pairs(mwz, (w_lo / (2 * np.pi),
                                                        w_hi / (2 * np.pi)), df_Hz))
    if not np.all(physical):  # the minimal fit took noise or a pole outside the band
        return vf
    cost_min = minimal.rms_rel_error**2 * 2.0 * w_sum
    grown = _grow(s, Hc, rw, mwz, cost_min, residuals, df_Hz)
    n_real, n_res = 2 * s.size, 2 if residuals else 0
    if _splits_a_mode(np.vstack([vf.modes_wz, np.delete(vf.wz, vf.picked, axis=0)]), n_modes):
        return grown
    if vf.n_poles > grown.n_poles:
        better = _f_significant(grown.cost, vf.cost, 2 * (vf.n_poles - grown.n_poles),
                                n_real - (2 * vf.n_poles + n_res))
    else:
        better = vf.cost < grown.cost
    if better:  # and on the points it was not fitted to
        vf_first = np.vstack([vf.modes_wz, np.delete(vf.wz, vf.picked, axis=0)])
        better = _cv_better(_cv_errors(s, Hc, rw, vf_first, n_modes, residuals, df_Hz),
                            _cv_errors(s, Hc, rw, grown.wz, n_modes, residuals, df_Hz))
    return vf if better else grown


def _fit_stabilised(
    frf: Frf, band_Hz: tuple[float, float], n_modes: int, frf_kind: FrfKind,
    residuals: bool, weights: Weights,
) -> ModalFit:
    """``order="stabilised"``: see :func:`fit_modes`."""
    n_lin = 2 * n_modes + (2 if residuals else 0)
    f, s, Hc, rw = compliance_points(frf, band_Hz, frf_kind, weights, 2 * n_modes + n_lin)
    band = (float(band_Hz[0]), float(band_Hz[1]))
    df = float(np.median(np.diff(f))) if f.size > 1 else 0.0
    orders = [2 * (n_modes + k) for k in range(MAX_EXTRA_PAIRS + 1)]
    sets: list[tuple[int, NDArray[np.complex128], float]] = []
    fits: list[_OrderFit] = []
    n_res = 2 if residuals else 0
    chosen: _OrderFit | None = None
    for n_poles in orders:  # up to the first order that the next one confirms
        for n, poles, rms in fit_pole_sets(s, Hc, rw, [n_poles], residuals):
            sets.append((n, poles, rms))
            wz = _pairs_of_poles(poles)
            wz = wz[~_noise_pairs(wz, band, df) & _near_band(wz, band)]
            if wz.shape[0] < n_modes:
                continue
            coef, r = _modal_linear(s, Hc, rw, wz.ravel(), residuals)
            previous = fits[-1].wz if fits else None
            picked = _pick_modes(s, rw, wz, coef, band, n_modes, previous)
            if picked is not None and np.all(np.isfinite(coef)):
                fits.append(_OrderFit(2 * wz.shape[0], wz, picked, float(r @ r)))
        chosen = _first_sufficient(fits, 2 * s.size, n_res, final=False)
        if chosen is not None:
            break
    diagram = mark_stability(sets, band)
    w_sum = float(np.sum((rw * np.abs(Hc)) ** 2))
    try:
        minimal: ModalFit | None = _fit_minimal(frf, band_Hz, n_modes, frf_kind, residuals,
                                                weights)
    except AnalysisError:
        minimal = None
    if not fits:
        if minimal is not None:
            return replace(minimal, n_poles=2 * n_modes, stabilisation=diagram)
        raise AnalysisError(
            f"no model order up to {orders[-1]} poles gave {n_modes} oscillating mode(s) "
            f"in band {band_Hz} Hz"
        )
    if chosen is None:
        chosen = _first_sufficient(fits, 2 * s.size, n_res, final=True)
    if chosen is None:  # no order suffices: the one that agrees best with the next
        d = [_disagreement(a, b) for a, b in itertools.pairwise(fits)]
        chosen = fits[int(np.argmin(d))] if d else fits[0]
    best = _polish(s, Hc, rw, chosen, residuals, band, df)
    i_ch = next(i for i, x in enumerate(fits) if x is chosen)
    confirmed = i_ch + 1 < len(fits) and _confirms(chosen, fits[i_ch + 1])
    if minimal is not None and not (confirmed and _f_significant(
        minimal.rms_rel_error**2 * 2.0 * w_sum, best.cost, 2 * (best.n_poles - 2 * n_modes),
        2 * s.size - (2 * best.n_poles + n_res)
    )):
        best = _choose(s, Hc, rw, best, minimal, w_sum, residuals, df)
    best = _OrderFit(best.n_poles, best.wz, best.picked[np.argsort(best.wz[best.picked, 0])],
                     best.cost)
    coef, _ = _modal_linear(s, Hc, rw, best.wz.ravel(), residuals)
    all_nums = coef[: 2 * best.wz.shape[0]].reshape(-1, 2)
    extra = np.setdiff1d(np.arange(best.wz.shape[0]), best.picked)
    n_pair_coef = 2 * best.wz.shape[0]
    R_u = float(coef[n_pair_coef]) if residuals else 0.0
    R_l = float(coef[n_pair_coef + 1]) if residuals else 0.0
    return ModalFit(
        modes=_modes_of(best.modes_wz, all_nums[best.picked]),
        numerators=all_nums[best.picked],
        residual_compliance_m_per_N=R_u,
        residual_inverse_mass_per_kg=R_l,
        frf_kind=frf_kind,
        band_Hz=band,
        rms_rel_error=float(np.sqrt(best.cost / (2.0 * w_sum))),
        extra_pairs=best.wz[extra],
        extra_numerators=all_nums[extra],
        n_poles=best.n_poles,
        stabilisation=diagram,
    )
