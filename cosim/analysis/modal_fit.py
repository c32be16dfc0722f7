"""Multi-mode fit of a driving-point FRF in pole-residue form, with residual terms.

:func:`fit_modes` fits ``n`` modes to a compliance FRF (or a mobility/accelerance FRF
converted to compliance), with residual terms for the modes outside the band, and returns
modal stiffness and modal mass at the measurement point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, signal

from cosim.analysis.fit_points import Weights, band_points
from cosim.analysis.frf import Frf
from cosim.analysis.modes import Mode
from cosim.analysis.rational_fit import fit_rational
from cosim.errors import AnalysisError

FrfKind = Literal["compliance", "mobility", "accelerance"]
_KIND_POWER: dict[str, int] = {"compliance": 0, "mobility": 1, "accelerance": 2}


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class ModalFit:
    """Result of :func:`fit_modes`: modes in pole-residue form plus residual terms.

    The compliance model is ``X/F(s) = Σ_r (a_r + b_r·s)/(s² + 2ζ_r ω_r s + ω_r²)
    + R_u + R_l/s²``; ``R_u`` is the residual compliance of modes above the band and
    ``R_l = 1/m_l`` the mass line of modes below it.

    Attributes
    ----------
    modes : list of Mode
        Ascending ω_n, each with modal stiffness and modal mass.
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
    """

    modes: list[Mode]
    numerators: NDArray[np.float64]
    residual_compliance_m_per_N: float
    residual_inverse_mass_per_kg: float
    frf_kind: str
    band_Hz: tuple[float, float]
    rms_rel_error: float

    def compliance(self, f_Hz: ArrayLike) -> NDArray[np.complex128]:
        """Model compliance X/F at ``f_Hz`` (Hz), m/N."""
        s = 1j * 2.0 * np.pi * np.asarray(f_Hz, dtype=float)
        Hc = np.full_like(s, self.residual_compliance_m_per_N)
        Hc = Hc + self.residual_inverse_mass_per_kg / s**2
        for m, (a, b) in zip(self.modes, self.numerators, strict=True):
            Hc = Hc + (a + b * s) / (s**2 + 2 * m.zeta * m.wn_rad_s * s + m.wn_rad_s**2)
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
    coef, *_ = np.linalg.lstsq(A / scale, yr, rcond=None)
    coef = coef / scale
    return coef, A @ coef - yr


def fit_modes(
    frf: Frf,
    band_Hz: tuple[float, float],
    n_modes: int,
    *,
    frf_kind: FrfKind = "compliance",
    residuals: bool = True,
    weights: Weights = "coherence",
) -> ModalFit:
    """Fit ``n_modes`` modes to a driving-point FRF; modal stiffness and mass included.

    The poles (ω_r, ζ_r) are found by nonlinear least squares on the relative error, with
    the numerators and residual terms solved linearly for each trial (variable
    projection). Starting poles come from peak picking and from a rational fit; the best
    converged result is kept.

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
        Number of modes in the band (>= 1).
    frf_kind : {'compliance', 'mobility', 'accelerance'}
        Kind of ``frf``; it is divided by (jω)^k to give compliance.
    residuals : bool
        Add residual compliance and a mass line for out-of-band modes.
    weights
        As in :func:`fit_rational`.

    Returns
    -------
    ModalFit

    Raises
    ------
    AnalysisError
        If ``n_modes`` or ``frf_kind`` is invalid, the band has too few points, or no
        starting guess converges to ``n_modes`` oscillating modes.
    """
    if n_modes < 1:
        raise AnalysisError(f"n_modes = {n_modes} must be >= 1")
    if frf_kind not in _KIND_POWER:
        raise AnalysisError(f"frf_kind = {frf_kind!r}; use one of {sorted(_KIND_POWER)}")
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
