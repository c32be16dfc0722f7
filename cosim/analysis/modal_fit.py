"""Multi-mode fit of a driving-point FRF in pole-residue form, with residual terms.

:func:`fit_modes` fits ``n`` modes to a compliance FRF (or a mobility/accelerance FRF
converted to compliance), with residual terms for the modes outside the band, and returns
modal stiffness and modal mass at the measurement point. By default the model holds the
``n`` modes and the residual terms; with ``order="stabilised"`` it also holds as many
further poles as the FRF needs (the servo modes of a closed loop, the modes just outside
the band), chosen by a stabilisation diagram (:mod:`cosim.analysis.stabilisation`): a mode
fitted without its neighbours' poles is biased by them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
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

__all__ = ["MAX_EXTRA_PAIRS", "FrfKind", "ModalFit", "ModelOrder", "fit_modes"]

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


def _insignificant(a: _OrderFit, b: _OrderFit, n_real: int, n_residual: int) -> bool:
    """Whether the pole pairs that order ``b`` adds to order ``a`` do not lower the cost
    significantly: an F test of the two nested least-squares fits (4 parameters per pair;
    ``n_real`` real equations) at the 99.9 % level. On an FRF with noise the cost stops
    falling at the noise floor."""
    dof = n_real - (2 * b.n_poles + n_residual)
    if dof <= 0 or b.cost <= 0:
        return False
    dp = 2 * (b.n_poles - a.n_poles)
    F = ((a.cost - b.cost) / dp) / (b.cost / dof)
    return bool(F < stats.f.ppf(0.999, dp, dof))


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
    if _disagreement(a, fits[i + 1]) <= 1.0:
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
            if _disagreement(fits[i], fits[i + 1]) <= 1.0:
                return fits[i]
            # At the noise floor: one pair more than the F test asks for, as a misfit
            # below the noise (a servo mode's tail) still biases ζ.
            return fits[min(i + 1, len(fits) - 1)]
    return None


def _polish(
    s: NDArray[np.complex128], Hc: NDArray[np.complex128], rw: NDArray[np.float64],
    fit: _OrderFit, residuals: bool,
) -> _OrderFit:
    """Nonlinear least squares on all poles of the chosen order (variable projection: the
    numerators and residual terms solved linearly for each trial), from the vector fit.
    The result is kept when it lowers the cost and keeps the modes within 1 % in f."""
    w_ref = float(np.sqrt(np.abs(s[0]) * np.abs(s[-1])))
    is_mode = np.zeros(fit.wz.shape[0], dtype=bool)
    is_mode[fit.picked] = True
    th0 = np.column_stack([np.log(fit.wz[:, 0] / w_ref), fit.wz[:, 1]]).ravel()
    lb = np.column_stack([np.full(is_mode.size, -np.inf), np.full(is_mode.size, 1e-6)]).ravel()
    ub = np.column_stack([np.full(is_mode.size, np.inf),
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
    if not np.all(np.isfinite(wz)) or cost >= fit.cost or np.any(moved > 0.01):
        return fit
    return _OrderFit(fit.n_poles, wz, fit.picked, cost)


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
    order: ModelOrder = "minimal",
) -> ModalFit:
    """Fit ``n_modes`` modes to a driving-point FRF; modal stiffness and mass included.

    With ``order="minimal"`` (the default) the model holds the ``n_modes`` pole pairs and
    the residual terms only (:func:`_fit_minimal`). With ``order="stabilised"`` the
    compliance is fitted with ``n_modes`` pole pairs and, besides them, up to
    :data:`MAX_EXTRA_PAIRS` further pairs for what else shapes the FRF in the band (the
    servo modes of a closed loop, modes just outside the band), always with the residual
    terms. For each model order the poles come from a vector fit on the relative error
    (:func:`cosim.analysis.stabilisation.fit_pole_sets`), the numerators and residual
    terms from linear least squares; the modes are the ``n_modes`` in-band pole pairs
    whose terms weigh most in the fit (among those with a neighbour at the previous
    order). The order is chosen from the stabilisation diagram so built, lowest first:

    * an order whose modes the next order confirms (0.02 % in f, 0.02 percentage points in
      ζ) is taken;
    * where neither of the next two orders lowers the cost significantly (F test at
      99.9 %: the noise floor of a measured FRF), the order one pair above it is taken, as
      a misfit below the noise still biases ζ;
    * otherwise the order that agrees best with the next one.

    That fit is refined by nonlinear least squares on the relative error (variable
    projection over all its poles). On noise-free FRFs of the linear rack-and-pinion model
    this recovers the closed-loop eigenvalue of the 35 Hz mode to 0.017 % in f and 0.016
    percentage points in ζ where the minimal fit is off by up to 0.6 % and 0.7 percentage
    points (``benchmarks/modal_fit_accuracy.py``). It is not the default: on a measured
    FRF with little averaging (the rack-and-pinion shaker test with 2 repeats at
    Kv = 2 (m/min)/mm) its order choice can take noise for modes and report two modes at
    36.1 and 36.4 Hz where the minimal fit gives the 35.7 Hz mode within 0.06 percentage
    points of the model.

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
        The model order: ``n_modes`` pairs, or chosen from the stabilisation diagram.

    Returns
    -------
    ModalFit
        With ``order="stabilised"`` also the extra pairs of the chosen order, the order and
        the stabilisation diagram.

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
    n_lin = 2 * n_modes + (2 if residuals else 0)
    _, s, Hc, rw = compliance_points(frf, band_Hz, frf_kind, weights, 2 * n_modes + n_lin)
    band = (float(band_Hz[0]), float(band_Hz[1]))
    orders = [2 * (n_modes + k) for k in range(MAX_EXTRA_PAIRS + 1)]
    sets: list[tuple[int, NDArray[np.complex128], float]] = []
    fits: list[_OrderFit] = []
    n_res = 2 if residuals else 0
    chosen: _OrderFit | None = None
    for n_poles in orders:  # up to the first order that the next one confirms
        for n, poles, rms in fit_pole_sets(s, Hc, rw, [n_poles], residuals):
            sets.append((n, poles, rms))
            wz = _pairs_of_poles(poles)
            if wz.shape[0] < n_modes:
                continue
            coef, r = _modal_linear(s, Hc, rw, wz.ravel(), residuals)
            previous = fits[-1].wz if fits else None
            picked = _pick_modes(s, rw, wz, coef, band, n_modes, previous)
            if picked is not None and np.all(np.isfinite(coef)):
                fits.append(_OrderFit(n, wz, picked, float(r @ r)))
        chosen = _first_sufficient(fits, 2 * s.size, n_res, final=False)
        if chosen is not None:
            break
    if not fits:
        raise AnalysisError(
            f"no model order up to {orders[-1]} poles gave {n_modes} oscillating mode(s) "
            f"in band {band_Hz} Hz"
        )
    if chosen is None:
        chosen = _first_sufficient(fits, 2 * s.size, n_res, final=True)
    if chosen is None:  # no order suffices: the one that agrees best with the next
        d = [_disagreement(a, b) for a, b in itertools.pairwise(fits)]
        chosen = fits[int(np.argmin(d))] if d else fits[0]
    diagram = mark_stability(sets, band)
    best = _polish(s, Hc, rw, chosen, residuals)
    coef, _ = _modal_linear(s, Hc, rw, best.wz.ravel(), residuals)
    all_nums = coef[: 2 * best.wz.shape[0]].reshape(-1, 2)
    extra = np.setdiff1d(np.arange(best.wz.shape[0]), best.picked)
    modes: list[Mode] = []
    for (wn, z), (a, b) in zip(best.modes_wz, all_nums[best.picked], strict=True):
        p = complex(-z * wn, wn * np.sqrt(1.0 - z**2))
        c = a + b * p
        A = float(np.sign(c.real) * abs(c)) if c.real != 0 else float(abs(c))
        m_r = 1.0 / A if A != 0 else float("inf")
        modes.append(Mode(float(wn), float(z), float(wn**2 * m_r), float(m_r)))
    n_pair_coef = 2 * best.wz.shape[0]
    R_u = float(coef[n_pair_coef]) if residuals else 0.0
    R_l = float(coef[n_pair_coef + 1]) if residuals else 0.0
    w_sum = float(np.sum((rw * np.abs(Hc)) ** 2))
    return ModalFit(
        modes=modes,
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
