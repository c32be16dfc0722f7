"""Rational fit with delay of a single-output FRF: poles, zeros, gain and a pure delay.

:func:`fit_rational` fits a continuous-time rational model with an optional rigid-body
integrator and a pure delay,

    H(s) = K · Π(s − z_i) / Π(s − p_j) · s^(−integrator) · exp(−s·τ),

first linearly (Levy's method followed by Sanathanan–Koerner iterations, Sanathanan &
Koerner, IEEE TAC 8(1), 1963), then by nonlinear least squares on the log-complex error
``log H_model − log H_measured`` (equal weight to relative magnitude error in nepers and
phase error in rad). The delay absorbs the zero-order hold and the sampling delay of a
125 µs drive tick, so the phase they add does not bias ζ. The modes of the result are in
:mod:`cosim.analysis.mode_extraction`.

:func:`vector_fit_poles` gives the poles of a rational model in partial-fraction form by
vector fitting (pole relocation), well conditioned at high orders: the stabilisation
diagram and the multi-mode fit (:mod:`cosim.analysis.stabilisation`,
:mod:`cosim.analysis.modal_fit`) use it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg, optimize

from cosim.analysis.fit_points import Weights, band_points
from cosim.analysis.frf import Frf
from cosim.analysis.modes import Mode, modes_from_roots
from cosim.errors import AnalysisError


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class RationalFit:
    """Result of :func:`fit_rational`: ``H(s) = gain·Π(s−z)/Π(s−p)·s^−i·exp(−s·delay_s)``.

    Attributes
    ----------
    poles, zeros : ndarray of complex
        Fitted roots in rad/s (the integrator pole at 0 is not in ``poles``).
    gain : float
        Leading coefficient ratio K of the model in s (SI units of the FRF).
    delay_s : float
        Pure delay τ, s.
    integrator : bool
        Whether a free integrator 1/s is part of the model.
    band_Hz : tuple of float
        Band used for the fit, Hz.
    rms_log_error : float
        Weighted RMS of the log-complex residual over the band (≈ relative error).
    n_points : int
        Number of frequency points used.
    """

    poles: NDArray[np.complex128]
    zeros: NDArray[np.complex128]
    gain: float
    delay_s: float
    integrator: bool
    band_Hz: tuple[float, float]
    rms_log_error: float
    n_points: int

    def __call__(self, f_Hz: ArrayLike) -> NDArray[np.complex128]:
        """The model FRF at ``f_Hz`` (Hz), delay included."""
        s = 1j * 2.0 * np.pi * np.asarray(f_Hz, dtype=float)
        H = self.gain * np.ones_like(s)
        for z in self.zeros:
            H = H * (s - z)
        for p in self.poles:
            H = H / (s - p)
        if self.integrator:
            H = H / s
        return H * np.exp(-s * self.delay_s)

    def frequency_response(self, f_Hz: ArrayLike) -> Frf:
        """The model as an :class:`~cosim.analysis.frf.Frf` (for overlays)."""
        f = np.asarray(f_Hz, dtype=float)
        return Frf(f, self(f), None, output_labels=("fit",))

    @property
    def pole_modes(self) -> list[Mode]:
        """Modes of the fitted poles, ascending ω_n."""
        return modes_from_roots(self.poles)

    @property
    def zero_modes(self) -> list[Mode]:
        """Modes of the fitted zeros (anti-resonances), ascending ω_n."""
        return modes_from_roots(self.zeros)

    def to_tf(self) -> ct.TransferFunction:
        """The rational part as a python-control transfer function (delay not included)."""
        # Roots come in conjugate pairs, so the polynomials are real up to round-off.
        num = self.gain * np.real(np.poly(self.zeros))
        den_roots = np.concatenate([self.poles, [0.0] if self.integrator else []])
        return ct.tf(num, np.real(np.poly(den_roots)))


@dataclass(frozen=True)
class _Factor:
    """One real factor of the model polynomial in x = s/ω_ref.

    Monic form ``x^d + c_{d−1}x^{d−1} + … + c_0`` for roots in or below the band; inverse
    form ``1 + c_1·x + … + c_d·x^d`` for roots above it, so that a surplus root can run
    off towards infinity (c_d → 0) without the parameters diverging.
    """

    degree: int
    inverse: bool
    sign: int  # +1: zeros (numerator), −1: poles (denominator)

    @property
    def powers(self) -> range:
        return range(1, self.degree + 1) if self.inverse else range(self.degree)

    def coefficients(self, roots: Sequence[complex]) -> list[float]:
        asc = np.real(np.poly(np.asarray(roots, dtype=complex)))[::-1]
        if self.inverse:
            return list(asc[1:] / asc[0])
        return list(asc[:-1])

    def polynomial(self, c: NDArray[np.float64]) -> NDArray[np.float64]:
        """Ascending coefficients of the whole factor."""
        return np.concatenate([[1.0], c]) if self.inverse else np.concatenate([c, [1.0]])

    def roots(self, c: NDArray[np.float64]) -> NDArray[np.complex128]:
        asc = self.polynomial(c)
        if self.inverse and abs(asc[-1]) < 1e-14:
            # A root at (numerically) infinity: keep it finite and far away.
            asc = asc.copy()
            asc[-1] = 1e-14 if asc[-1] >= 0 else -1e-14
        return np.roots(asc[::-1]).astype(complex)


def _factorise(roots: NDArray[np.complex128], sign: int) -> list[tuple[_Factor, list[float]]]:
    """Group roots into real quadratic factors (complex pairs, and real roots paired by
    magnitude, so the fit may turn them complex) and at most one linear factor."""
    r = np.asarray(roots, dtype=complex)
    tol = 1e-9
    cplx = [p for p in r if abs(p.imag) > tol * abs(p) and p.imag > 0]
    real = sorted((float(p.real) for p in r if abs(p.imag) <= tol * abs(p)), key=abs)
    groups: list[list[complex]] = [[p, p.conjugate()] for p in cplx]
    while len(real) >= 2:
        groups.append([complex(real.pop(0)), complex(real.pop(0))])
    if real:
        groups.append([complex(real[0])])
    out = []
    for g in groups:
        size = float(np.prod(np.abs(g))) ** (1.0 / len(g))  # geometric mean of |root|
        fac = _Factor(len(g), bool(size > 1.0), sign)
        out.append((fac, fac.coefficients(g)))
    return out


def _roots(coefs: NDArray[np.float64], order: int) -> NDArray[np.complex128]:
    """Roots of the polynomial with ascending coefficients ``coefs`` (none for order 0)."""
    if not order:
        return np.zeros(0, np.complex128)
    return np.asarray(np.roots(coefs[::-1]), dtype=np.complex128)


def _sk_fit(
    x: NDArray[np.complex128],
    Hc: NDArray[np.complex128],
    sw: NDArray[np.float64],
    n_zeros: int,
    n_poles: int,
    n_iter: int = 30,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Levy + Sanathanan–Koerner fit of Hc(x) ≈ N(x)/D(x), D monic; relative-error weights.

    Returns numerator and denominator coefficients, ascending powers of x.
    """
    V = x[:, None] ** np.arange(max(n_zeros, n_poles) + 1)[None, :]
    D_prev = np.ones_like(x)
    b = np.zeros(n_zeros + 1)
    a = np.zeros(n_poles + 1)
    a[-1] = 1.0
    for _ in range(n_iter):
        # Relative error (N − Hc·D)/(Hc·D_prev) approximates the log error near convergence.
        wt = sw / np.abs(Hc * D_prev)
        A = np.concatenate([V[:, : n_zeros + 1], -Hc[:, None] * V[:, :n_poles]], axis=1)
        rhs = Hc * V[:, n_poles]
        A = A * wt[:, None]
        rhs = rhs * wt
        Ar = np.concatenate([A.real, A.imag], axis=0)
        br = np.concatenate([rhs.real, rhs.imag])
        scale = np.linalg.norm(Ar, axis=0)
        scale[scale == 0] = 1.0
        sol, *_ = np.linalg.lstsq(Ar / scale, br, rcond=None)
        sol = sol / scale
        b_new = sol[: n_zeros + 1]
        a_new = np.concatenate([sol[n_zeros + 1 :], [1.0]])
        D_new = V[:, : n_poles + 1] @ a_new
        done = np.allclose(a_new, a, rtol=1e-10, atol=1e-12)
        b, a = b_new, a_new
        if done or not np.all(np.isfinite(D_new)) or np.any(D_new == 0):
            break
        D_prev = D_new
    return b, a


class _LogModel:
    """Factored model in normalised frequency x = s/ω_ref, for the log-complex fit.

    Parameters θ = [ln|K|, coefficients of each factor..., τ·ω_ref (if fitted)];
    ``log H = ln|K| + Σ ±log q_i(x) − integrator·log x − x·τ``, the sign of K fixed.
    """

    def __init__(
        self,
        factors: list[_Factor],
        integrator: bool,
        fit_delay: bool,
        tau0: float,
    ) -> None:
        self.factors = factors
        self.integrator = integrator
        self.fit_delay = fit_delay
        self.tau0 = tau0
        self.sign = 1.0

    def split(self, th: NDArray[np.float64]) -> tuple[list[NDArray[np.float64]], float]:
        """Coefficient vectors per factor, and the normalised delay."""
        i = 1
        coefs = []
        for fac in self.factors:
            coefs.append(th[i : i + fac.degree])
            i += fac.degree
        tau = float(th[i]) if self.fit_delay else self.tau0
        return coefs, tau

    def log_h(
        self, th: NDArray[np.float64], x: NDArray[np.complex128]
    ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """log H_model(x) (without the fixed sign) and its Jacobian d log H / d θ."""
        coefs, tau = self.split(th)
        cols: list[NDArray[np.complex128]] = [np.ones_like(x)]
        logh = np.full_like(x, th[0])
        for fac, c in zip(self.factors, coefs, strict=True):
            q = np.polynomial.polynomial.polyval(x, fac.polynomial(c))
            logh = logh + fac.sign * np.log(q)
            cols += [fac.sign * x**p / q for p in fac.powers]
        if self.integrator:
            logh = logh - np.log(x)
        logh = logh - x * tau
        if self.fit_delay:
            cols.append(-x)
        return logh, np.stack(cols, axis=1)

    def roots(self, th: NDArray[np.float64], sign: int) -> NDArray[np.complex128]:
        """Normalised zeros (sign +1) or poles (sign −1)."""
        coefs, _ = self.split(th)
        out = [fac.roots(c) for fac, c in zip(self.factors, coefs, strict=True)
               if fac.sign == sign]
        return np.concatenate(out) if out else np.zeros(0, dtype=complex)


def fit_rational(
    frf: Frf,
    band_Hz: tuple[float, float],
    n_zeros: int,
    n_poles: int,
    *,
    integrator: bool = False,
    fit_delay: bool = True,
    weights: Weights = "coherence",
    delay_init_s: float | None = None,
    max_delay_s: float | None = None,
    min_delay_s: float | None = None,
) -> RationalFit:
    """Fit ``K·Π(s − z)/Π(s − p)·s^−i·exp(−sτ)`` to a single-output FRF in a band.

    Parameters
    ----------
    frf : Frf
        Measured (or model) FRF with one output.
    band_Hz : (float, float)
        Frequency band used for the fit, Hz.
    n_zeros, n_poles : int
        Numbers of finite zeros and poles (the integrator not counted).
    integrator : bool
        Include a free integrator 1/s (rigid-body mode of G_m = ω_m/T_m).
    fit_delay : bool
        Fit a pure delay τ (ZOH plus sampling delay of the drive tick); otherwise τ is
        fixed at ``delay_init_s`` (default 0).
    weights : {'coherence', 'uniform'}, None or ndarray
        Weights of the squared log error; 'coherence' uses γ²/(1 − γ²) (uniform if the
        FRF has no coherence); an array has one weight per point of ``frf.f_Hz``.
    delay_init_s : float, optional
        Starting (or, with ``fit_delay=False``, fixed) delay, s. By default several
        starting delays in ``[−max_delay_s/4, max_delay_s]`` are tried.
    max_delay_s : float, optional
        Bound on |τ|, s; default a quarter period at the top of the band (90° of phase).
    min_delay_s : float, optional
        Lower bound on τ, s (default ``−max_delay_s``). ``0.0`` keeps the delay causal: a
        pure delay below zero is not physical, and a fit that wants one says the FRF's
        input and output samples are misaligned (e.g. a held input against a response
        sampled at the end of the tick, :func:`cosim.analysis.frf.zoh_aligned`).

    Returns
    -------
    RationalFit
        Poles, zeros, gain, delay, RMS log error and a callable model.

    Raises
    ------
    AnalysisError
        If the orders are negative, the band holds too few usable points, or the fit
        does not converge to a finite model.
    """
    if n_zeros < 0 or n_poles < 0 or (n_poles + n_zeros == 0 and not integrator):
        raise AnalysisError(f"orders n_zeros = {n_zeros}, n_poles = {n_poles} are invalid")
    n_params = 1 + n_zeros + n_poles + (1 if fit_delay else 0)
    f, H, w = band_points(frf, band_Hz, weights, n_params)
    omega = 2.0 * np.pi * f
    w_ref = float(np.sqrt(omega[0] * omega[-1]))  # normalises s for conditioning
    x: NDArray[np.complex128] = np.asarray(1j * omega / w_ref, dtype=np.complex128)
    sw = np.sqrt(w)
    if max_delay_s is None:
        max_delay_s = 0.25 / float(f[-1])
    if not np.isfinite(max_delay_s) or max_delay_s <= 0:
        raise AnalysisError(f"max_delay_s = {max_delay_s} must be positive and finite")
    tau_max = max_delay_s * w_ref  # normalised delay bound
    if min_delay_s is None:
        min_delay_s = -max_delay_s
    if not np.isfinite(min_delay_s) or min_delay_s > max_delay_s:
        raise AnalysisError(f"min_delay_s = {min_delay_s} must be finite and <= max_delay_s "
                            f"= {max_delay_s}")
    tau_min = max(min_delay_s, -max_delay_s) * w_ref
    if delay_init_s is not None:
        if not np.isfinite(delay_init_s):
            raise AnalysisError(f"delay_init_s = {delay_init_s} is not finite")
        taus = [delay_init_s * w_ref]
    elif fit_delay:
        taus = list(np.linspace(max(-0.25 * tau_max, tau_min), tau_max, 11))
    else:
        taus = [0.0]
    logH = np.log(H)

    candidates: list[tuple[float, NDArray[np.float64], _LogModel]] = []
    x_mid = x[x.size // 2]
    for tau in taus:
        Hc = H * np.exp(x * tau) * (x if integrator else 1.0)
        b, a = _sk_fit(x, Hc, sw, n_zeros, n_poles)
        if not (np.all(np.isfinite(b)) and np.all(np.isfinite(a))) or b[-1] == 0:
            continue
        zf = _factorise(_roots(b, n_zeros), +1)
        pf = _factorise(_roots(a, n_poles), -1)
        model = _LogModel([f for f, _ in zf + pf], integrator, fit_delay, float(tau))
        tau_c = float(np.clip(tau, tau_min, tau_max))
        th0 = np.array([0.0] + [c for _, cs in zf + pf for c in cs]
                       + ([tau_c] if fit_delay else []))
        # K of the factored form: the SK model over the factor product at mid-band.
        lh0, _ = model.log_h(th0, np.array([x_mid]))
        k0 = (np.polyval(b[::-1], x_mid) / np.polyval(a[::-1], x_mid)
              / np.exp(lh0[0] + x_mid * tau_c + (np.log(x_mid) if integrator else 0.0)))
        k0 = complex(k0) * np.exp(-x_mid * (tau - tau_c))
        if not np.isfinite(k0) or k0.real == 0:
            continue
        model.sign = float(np.sign(k0.real))
        th0[0] = float(np.log(abs(k0.real)))
        lh, _ = model.log_h(th0, x)
        r = _log_residual(lh, model.sign, logH, sw)
        candidates.append((float(r @ r), th0, model))
    if not candidates:
        raise AnalysisError(f"the linear (SK) fit failed in band {band_Hz} Hz")
    candidates.sort(key=lambda c: c[0])

    best: tuple[float, NDArray[np.float64], _LogModel] | None = None
    for _, th0, model in candidates[:3]:
        lb = np.full(th0.size, -np.inf)
        ub = np.full(th0.size, np.inf)
        if fit_delay:
            lb[-1], ub[-1] = tau_min, tau_max

        def fun(th: NDArray[np.float64], model: _LogModel = model) -> NDArray[np.float64]:
            lh, _ = model.log_h(th, x)
            return _log_residual(lh, model.sign, logH, sw)

        def jac(th: NDArray[np.float64], model: _LogModel = model) -> NDArray[np.float64]:
            _, J = model.log_h(th, x)
            Jw = J * sw[:, None]
            return np.concatenate([Jw.real, Jw.imag], axis=0)

        try:
            res = optimize.least_squares(
                fun, th0, jac=jac, bounds=(lb, ub), method="trf", x_scale="jac",
                xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000,
            )
        except (ValueError, np.linalg.LinAlgError) as err:
            raise AnalysisError(f"nonlinear fit failed in band {band_Hz} Hz: {err}") from err
        cost = float(res.fun @ res.fun)
        if np.all(np.isfinite(res.x)) and (best is None or cost < best[0]):
            best = (cost, res.x, model)
    if best is None:
        raise AnalysisError(f"nonlinear fit in band {band_Hz} Hz gave no finite model")
    cost, th, model = best
    _, tau = model.split(th)
    zeros = model.roots(th, +1) * w_ref
    poles = model.roots(th, -1) * w_ref
    # Gain of the root form in s: match the fitted model at mid-band.
    s_mid = x_mid * w_ref
    lh_mid, _ = model.log_h(th, np.array([x_mid]))
    h_mid = model.sign * np.exp(lh_mid[0])  # delay and integrator included
    k_s = (h_mid * np.exp(s_mid * tau / w_ref) * (s_mid if integrator else 1.0)
           * np.prod(s_mid - poles) / np.prod(s_mid - zeros))
    gain = float(k_s.real)
    rms = float(np.sqrt(cost / (2.0 * np.sum(w)))) if np.sum(w) > 0 else float("nan")
    order = np.argsort(np.abs(poles))
    return RationalFit(
        poles=poles[order],
        zeros=zeros[np.argsort(np.abs(zeros))],
        gain=gain,
        delay_s=tau / w_ref,
        integrator=integrator,
        band_Hz=(float(band_Hz[0]), float(band_Hz[1])),
        rms_log_error=rms,
        n_points=int(f.size),
    )


def _log_residual(
    logh: NDArray[np.complex128],
    sign: float,
    logH: NDArray[np.complex128],
    sw: NDArray[np.float64],
) -> NDArray[np.float64]:
    d = logh - logH
    if sign < 0:
        d = d + 1j * np.pi
    # Wrap the phase error to (−π, π]: log is multivalued in its imaginary part.
    d = d.real + 1j * np.angle(np.exp(1j * d.imag))
    d = d * sw
    return np.concatenate([d.real, d.imag])


# ----------------------------------------------------------------------------- vector fitting


def _is_real_root(p: complex, tol: float = 1e-9) -> bool:
    return abs(p.imag) <= tol * abs(p)


def _stable_roots(roots: NDArray[np.complex128]) -> list[complex]:
    """One root of each conjugate pair (the one with Im > 0) and every real root, each
    reflected into the left half-plane."""
    out = []
    for p in np.asarray(roots, dtype=complex):
        if _is_real_root(p):
            out.append(complex(-abs(p.real), 0.0))
        elif p.imag > 0:
            out.append(complex(-abs(p.real), p.imag))
    return sorted(out, key=abs)


def partial_fraction_basis(
    s: NDArray[np.complex128], poles: Sequence[complex]
) -> NDArray[np.complex128]:
    """Real-coefficient partial-fraction basis: ``1/(s − p)`` for a real pole; for a pair
    ``p, p*`` the two columns ``1/(s − p) + 1/(s − p*)`` and ``j/(s − p) − j/(s − p*)``."""
    cols: list[NDArray[np.complex128]] = []
    for p in poles:
        if _is_real_root(p):
            cols.append(1.0 / (s - p.real))
        else:
            a, b = 1.0 / (s - p), 1.0 / (s - np.conj(p))
            cols += [a + b, 1j * a - 1j * b]
    return np.stack(cols, axis=1)


def _pole_realisation(
    poles: Sequence[complex],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(A, b) with ``(sI − A)⁻¹·b`` equal to the columns of :func:`partial_fraction_basis`."""
    n = sum(1 if _is_real_root(p) else 2 for p in poles)
    A = np.zeros((n, n))
    b = np.zeros(n)
    i = 0
    for p in poles:
        if _is_real_root(p):
            A[i, i], b[i] = p.real, 1.0
            i += 1
        else:
            A[i, i] = A[i + 1, i + 1] = p.real
            A[i, i + 1], A[i + 1, i] = p.imag, -p.imag
            b[i] = 2.0
            i += 2
    return A, b


def vector_fit_poles(
    s: NDArray[np.complex128],
    H: NDArray[np.complex128],
    weight: NDArray[np.float64],
    n_poles: int,
    *,
    extra_basis: NDArray[np.complex128] | None = None,
    n_iter: int = 40,
) -> NDArray[np.complex128]:
    """Poles of a rational model of ``H(s)`` by vector fitting (pole relocation).

    The model is ``Σ_k c_k·φ_k(s) + Σ_j d_j·e_j(s)`` with the partial fractions ``φ_k`` of
    ``n_poles`` poles (real, or in conjugate pairs) and the fixed extra terms ``e_j`` (the
    columns of ``extra_basis``: a constant, ``1/s²``...). Each iteration solves the linear
    problem ``Σ c_k φ_k + Σ d_j e_j − H·Σ c̃_k φ_k ≈ H`` (weighted by ``weight``) and moves
    the poles to the zeros of ``σ(s) = 1 + Σ c̃_k φ_k(s)``, i.e. the eigenvalues of
    ``A − b·c̃ᵀ`` (Gustavsen & Semlyen, IEEE Trans. Power Delivery 14(3), 1999); unstable
    poles are reflected into the left half-plane. Starting poles are lightly damped pairs
    spread over the band (and one real pole at the band's geometric centre when
    ``n_poles`` is odd). With a relative-error weight ``1/|H|`` the fixed point is the
    Sanathanan–Koerner fit; the partial-fraction basis keeps high orders well conditioned.

    Parameters
    ----------
    s : ndarray of complex
        ``j·ω`` of the points, rad/s.
    H : ndarray of complex
        FRF at the points.
    weight : ndarray of float
        Weight of each point's complex error (e.g. ``√w/|H|`` for relative error).
    n_poles : int
        Model order (>= 1).
    extra_basis : ndarray of complex, shape (n_points, n_extra), optional
        Fixed terms of the model besides the partial fractions.
    n_iter : int
        Maximum number of relocations (they stop early once the poles settle).

    Returns
    -------
    ndarray of complex
        The poles (Re < 0), one of each conjugate pair (Im > 0) and every real pole,
        ascending |p|, rad/s.

    Raises
    ------
    AnalysisError
        If ``n_poles`` < 1 or the points are too few for the unknowns.
    """
    if n_poles < 1:
        raise AnalysisError(f"n_poles = {n_poles} must be >= 1")
    n_extra = 0 if extra_basis is None else extra_basis.shape[1]
    if 2 * s.size < 2 * n_poles + n_extra:
        raise AnalysisError(f"{s.size} points are too few for a vector fit of order {n_poles}")
    w = np.abs(s)
    w_lo, w_hi = float(np.min(w)), float(np.max(w))
    n_pairs = n_poles // 2
    beta = np.linspace(w_lo, w_hi, n_pairs) if n_pairs > 1 else np.array([np.sqrt(w_lo * w_hi)])
    poles: list[complex] = [complex(-b / 100.0, b) for b in beta[:n_pairs]]
    if n_poles % 2:
        poles.append(complex(-np.sqrt(w_lo * w_hi), 0.0))
    E = np.zeros((s.size, 0), dtype=complex) if extra_basis is None else extra_basis
    for _ in range(n_iter):
        Phi = partial_fraction_basis(s, poles)
        M = np.concatenate([Phi, E, -H[:, None] * Phi], axis=1) * weight[:, None]
        y = H * weight
        Ar = np.concatenate([M.real, M.imag], axis=0)
        yr = np.concatenate([y.real, y.imag])
        scale = np.linalg.norm(Ar, axis=0)
        scale[scale == 0] = 1.0
        sol = linalg.lstsq(Ar / scale, yr, lapack_driver="gelsy")[0]
        c_sigma = (sol / scale)[Phi.shape[1] + E.shape[1] :]
        A, b = _pole_realisation(poles)
        new = _stable_roots(np.asarray(np.linalg.eigvals(A - np.outer(b, c_sigma)), dtype=complex))
        if not all(np.isfinite(p) and p != 0 for p in new):
            break
        settled = len(new) == len(poles) and np.allclose(
            np.sort_complex(np.array(new)), np.sort_complex(np.array(poles)), rtol=1e-10, atol=0.0
        )
        poles = new
        if settled:
            break
    return np.array(poles, dtype=np.complex128)
