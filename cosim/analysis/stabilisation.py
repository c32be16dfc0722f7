"""Stabilisation diagram of a driving-point FRF: the poles of rational fits of rising order.

A physical pole keeps its place as the model order rises; a computational pole (one that
only helps to fit noise or the modes outside the band) wanders. For each order
:func:`stabilisation_diagram` fits the compliance FRF by vector fitting
(:func:`cosim.analysis.rational_fit.vector_fit_poles`, with the residual terms of
:func:`cosim.analysis.modal.fit_modes`) and marks each in-band pole *stable in f* when a
pole of the previous order lies within ``f_tol`` (relative) of it, and *stable in ζ* when
that pole's damping ratio also lies within ``zeta_tol`` (relative) of it (the usual
criteria of a stabilisation chart: 1 % and 5 %). :mod:`cosim.modal_plots` draws it.

The FRF kinds and their conversion to compliance (:data:`KIND_POWER`) live here as well,
since both the diagram and the modal fit work on compliance.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy import linalg

from cosim.analysis.fit_points import Weights, band_points
from cosim.analysis.frf import Frf
from cosim.analysis.modes import Mode
from cosim.analysis.rational_fit import partial_fraction_basis, vector_fit_poles
from cosim.errors import AnalysisError

__all__ = [
    "DEFAULT_ORDERS",
    "KIND_POWER",
    "FrfKind",
    "StabilisationDiagram",
    "StabilisationOrder",
    "StabilisedPole",
    "compliance_points",
    "fit_pole_sets",
    "mark_stability",
    "residual_basis",
    "stabilisation_diagram",
]

FrfKind = Literal["compliance", "mobility", "accelerance"]
#: Power k of jω that turns compliance (m/N) into the kind: X/F·(jω)^k.
KIND_POWER: dict[str, int] = {"compliance": 0, "mobility": 1, "accelerance": 2}
#: Model orders (numbers of poles) of :func:`stabilisation_diagram` by default.
DEFAULT_ORDERS: tuple[int, ...] = tuple(range(2, 31, 2))


@dataclass(frozen=True)
class StabilisedPole:
    """One in-band complex pole pair of one model order.

    Attributes
    ----------
    mode : Mode
        ω_n (rad/s) and ζ of the pole.
    stable_f : bool
        A pole of the previous order lies within ``f_tol`` (relative) in frequency.
    stable_zeta : bool
        ... and that pole's ζ lies within ``zeta_tol`` (relative) of this one's.
    """

    mode: Mode
    stable_f: bool
    stable_zeta: bool

    @property
    def stable(self) -> bool:
        """Stable in both frequency and damping."""
        return self.stable_f and self.stable_zeta


@dataclass(frozen=True)
class StabilisationOrder:
    """The in-band poles of the fit of one order.

    Attributes
    ----------
    n_poles : int
        Model order (number of poles, real ones and both of each pair counted).
    poles : list of StabilisedPole
        In-band complex pole pairs (0 < ζ < 1), ascending frequency.
    rms_rel_error : float
        Weighted RMS relative error of the fit of this order (poles fixed, residues and
        residual terms by linear least squares).
    """

    n_poles: int
    poles: list[StabilisedPole]
    rms_rel_error: float


@dataclass(frozen=True)
class StabilisationDiagram:
    """Result of :func:`stabilisation_diagram`.

    Attributes
    ----------
    orders : list of StabilisationOrder
        Ascending model order.
    band_Hz : tuple of float
        Fit band, Hz.
    f_tol, zeta_tol : float
        Relative tolerances of the stability marks.
    """

    orders: list[StabilisationOrder]
    band_Hz: tuple[float, float]
    f_tol: float
    zeta_tol: float

    def stable_modes(self, n_poles: int | None = None) -> list[Mode]:
        """Poles stable in f and ζ at order ``n_poles`` (default the highest), ascending f.

        Raises
        ------
        AnalysisError
            If the diagram has no such order.
        """
        if not self.orders:
            raise AnalysisError("the stabilisation diagram has no orders")
        if n_poles is None:
            row = self.orders[-1]
        else:
            rows = [o for o in self.orders if o.n_poles == n_poles]
            if not rows:
                raise AnalysisError(f"order {n_poles} is not in the diagram "
                                    f"({[o.n_poles for o in self.orders]})")
            row = rows[0]
        return [p.mode for p in row.poles if p.stable]


def compliance_points(
    frf: Frf, band_Hz: tuple[float, float], frf_kind: FrfKind, weights: Weights, n_params: int
) -> tuple[NDArray[np.float64], NDArray[np.complex128], NDArray[np.complex128],
           NDArray[np.float64]]:
    """Band points of ``frf`` as compliance, with relative-error weights.

    Returns
    -------
    f_Hz, s, Hc, rw : ndarray
        Frequencies (Hz), ``j·2π·f`` (rad/s), compliance (m/N) and the weight of each
        point's complex error, ``√w/|Hc|`` (relative error, weighted by
        :func:`cosim.analysis.fit_points.fit_weights`).

    Raises
    ------
    AnalysisError
        If ``frf_kind`` is not a kind, or :func:`cosim.analysis.fit_points.band_points`
        finds too few usable points for ``n_params`` parameters.
    """
    if frf_kind not in KIND_POWER:
        raise AnalysisError(f"frf_kind = {frf_kind!r}; use one of {sorted(KIND_POWER)}")
    f, H, w = band_points(frf, band_Hz, weights, n_params)
    s: NDArray[np.complex128] = np.asarray(1j * 2.0 * np.pi * f, dtype=np.complex128)
    Hc = np.asarray(H / s ** KIND_POWER[frf_kind], dtype=np.complex128)
    return f, s, Hc, np.sqrt(w) / np.abs(Hc)


def residual_basis(s: NDArray[np.complex128], residuals: bool) -> NDArray[np.complex128]:
    """The residual terms' columns: residual compliance 1 and mass line 1/s² (or none)."""
    if not residuals:
        return np.zeros((s.size, 0), dtype=np.complex128)
    return np.stack([np.ones_like(s), 1.0 / s**2], axis=1)


def _rms_rel_error(
    s: NDArray[np.complex128],
    Hc: NDArray[np.complex128],
    rw: NDArray[np.float64],
    poles: NDArray[np.complex128],
    extra: NDArray[np.complex128],
) -> float:
    B = np.concatenate([partial_fraction_basis(s, list(poles)), extra], axis=1) * rw[:, None]
    y = Hc * rw
    A = np.concatenate([B.real, B.imag], axis=0)
    yr = np.concatenate([y.real, y.imag])
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    coef = linalg.lstsq(A / scale, yr, lapack_driver="gelsy")[0]
    r = (A / scale) @ coef - yr
    w_sum = float(np.sum((rw * np.abs(Hc)) ** 2))
    return float(np.sqrt(float(r @ r) / (2.0 * w_sum))) if w_sum > 0 else float("nan")


def fit_pole_sets(
    s: NDArray[np.complex128],
    Hc: NDArray[np.complex128],
    rw: NDArray[np.float64],
    orders: Iterable[int],
    residuals: bool,
) -> list[tuple[int, NDArray[np.complex128], float]]:
    """Vector-fit poles and RMS relative error for each order that the points allow.

    Returns
    -------
    list of (n_poles, poles, rms_rel_error)
        Poles as :func:`cosim.analysis.rational_fit.vector_fit_poles` returns them.
    """
    extra = residual_basis(s, residuals)
    out = []
    for n in sorted({int(o) for o in orders}):
        if n < 1 or 2 * s.size <= 2 * n + extra.shape[1] + 2:
            continue
        poles = vector_fit_poles(s, Hc, rw, n, extra_basis=extra)
        out.append((n, poles, _rms_rel_error(s, Hc, rw, poles, extra)))
    return out


def mark_stability(
    pole_sets: list[tuple[int, NDArray[np.complex128], float]],
    band_Hz: tuple[float, float],
    *,
    f_tol: float = 0.01,
    zeta_tol: float = 0.05,
) -> StabilisationDiagram:
    """The stabilisation diagram of given pole sets (ascending order), marked stable or not.

    Parameters
    ----------
    pole_sets : list of (n_poles, poles, rms_rel_error)
        Poles of each order, rad/s (either root of a pair; real roots are skipped).
    band_Hz : (float, float)
        Only poles with f_n in the band are kept, Hz.
    f_tol, zeta_tol : float
        Relative tolerances in frequency and damping ratio against the previous order.
    """
    lo, hi = float(band_Hz[0]), float(band_Hz[1])
    rows: list[StabilisationOrder] = []
    prev: list[Mode] = []
    for n, poles, rms in sorted(pole_sets, key=lambda t: t[0]):
        modes = sorted(
            (Mode.from_root(complex(p)) for p in poles
             if abs(p.imag) > 1e-9 * abs(p) and abs(p) > 0),
            key=lambda m: m.wn_rad_s,
        )
        modes = [m for m in modes if lo <= m.f_Hz <= hi and 0.0 < m.zeta < 1.0]
        marked = []
        for m in modes:
            near = min(prev, key=lambda q: abs(q.wn_rad_s - m.wn_rad_s), default=None)
            sf = near is not None and abs(near.wn_rad_s / m.wn_rad_s - 1.0) <= f_tol
            sz = sf and near is not None and abs(near.zeta - m.zeta) <= zeta_tol * m.zeta
            marked.append(StabilisedPole(m, bool(sf), bool(sz)))
        rows.append(StabilisationOrder(int(n), marked, float(rms)))
        prev = modes
    return StabilisationDiagram(rows, (lo, hi), float(f_tol), float(zeta_tol))


def stabilisation_diagram(
    frf: Frf,
    band_Hz: tuple[float, float],
    *,
    frf_kind: FrfKind = "compliance",
    orders: Iterable[int] = DEFAULT_ORDERS,
    residuals: bool = True,
    weights: Weights = "coherence",
    f_tol: float = 0.01,
    zeta_tol: float = 0.05,
) -> StabilisationDiagram:
    """Poles of vector fits of rising order to a driving-point FRF, marked for stability.

    Parameters
    ----------
    frf : Frf
        Single-output FRF: compliance (m/N), mobility ((m/s)/N) or accelerance
        ((m/s²)/N), as given by ``frf_kind``; it is divided by (jω)^k to give compliance.
    band_Hz : (float, float)
        Fit band, Hz.
    frf_kind : {'compliance', 'mobility', 'accelerance'}
        Kind of ``frf``.
    orders : iterable of int
        Model orders (numbers of poles) to fit; those the band's points cannot support
        are skipped.
    residuals : bool
        Add residual compliance and a mass line to every fit (as :func:`fit_modes`).
    weights
        As in :func:`cosim.analysis.rational_fit.fit_rational`.
    f_tol, zeta_tol : float
        Relative tolerances of the stability marks (1 % in f, 5 % in ζ by default).

    Returns
    -------
    StabilisationDiagram

    Raises
    ------
    AnalysisError
        If ``frf_kind`` is invalid, the band holds too few points, or a tolerance is not
        positive.
    """
    if not (f_tol > 0 and zeta_tol > 0):
        raise AnalysisError(f"f_tol = {f_tol}, zeta_tol = {zeta_tol} must be > 0")
    _, s, Hc, rw = compliance_points(frf, band_Hz, frf_kind, weights, 4)
    sets = fit_pole_sets(s, Hc, rw, orders, residuals)
    return mark_stability(sets, band_Hz, f_tol=f_tol, zeta_tol=zeta_tol)
