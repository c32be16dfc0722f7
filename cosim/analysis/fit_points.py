"""The frequency points a fit uses: the band, the usable FRF values, and their weights.

Both fits (:mod:`cosim.analysis.rational_fit`, :mod:`cosim.analysis.modal_fit`) weight the
squared error of each point, by default with the coherence: γ²/(1 − γ²), the inverse of
the variance of log|H1| (Bendat & Piersol, Random Data).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from cosim.analysis.frf import Frf
from cosim.errors import AnalysisError

#: The weights argument of the fits: ``'coherence'``, ``'uniform'`` (or None), or one
#: non-negative weight per point of the FRF's grid.
Weights = Literal["coherence", "uniform"] | NDArray[np.float64] | None

#: Largest coherence used in the weights γ²/(1 − γ²); caps the weight of a noise-free bin.
_COHERENCE_CAP = 0.9999


def fit_weights(frf: Frf, weights: Weights) -> NDArray[np.float64]:
    """The weight of each point of ``frf``'s grid.

    Parameters
    ----------
    frf : Frf
        The FRF (its coherence, if any, is used by ``'coherence'``).
    weights : {'coherence', 'uniform'}, None or ndarray
        ``'coherence'``: γ²/(1 − γ²), γ² capped at 0.9999 (uniform if the FRF has no
        coherence); ``'uniform'`` or None: ones; an array: one weight per point.

    Returns
    -------
    ndarray
        Weights, shape ``(frf.f_Hz.size,)``.

    Raises
    ------
    AnalysisError
        If ``weights`` is an unknown string, or an array of the wrong shape, not finite or
        negative.
    """
    n = frf.f_Hz.size
    if weights is None or (isinstance(weights, str) and weights == "uniform"):
        return np.ones(n)
    if isinstance(weights, str):
        if weights != "coherence":
            raise AnalysisError(
                f"weights = {weights!r}; use 'coherence', 'uniform', None or an array"
            )
        if frf.coherence is None:
            return np.ones(n)
        g = np.clip(frf.coherence, 0.0, _COHERENCE_CAP)
        # Var(log|H1|) ∝ (1 − γ²)/γ² (Bendat & Piersol, Random Data, random error of
        # H1 estimates): weight each point by the inverse.
        return g / (1.0 - g)
    w = np.asarray(weights, dtype=float)
    if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise AnalysisError(
            f"weights array must be finite, >= 0 and of shape ({n},), got shape {w.shape}"
        )
    return w


def band_points(
    frf: Frf, band_Hz: tuple[float, float], weights: Weights, n_params: int
) -> tuple[NDArray[np.float64], NDArray[np.complex128], NDArray[np.float64]]:
    """Band-limited grid, FRF values and weights, with unusable points removed.

    Parameters
    ----------
    frf : Frf
        Single-output FRF.
    band_Hz : (float, float)
        Fit band, Hz (inclusive).
    weights : {'coherence', 'uniform'}, None or ndarray
        As :func:`fit_weights`; an array refers to the whole grid of ``frf``.
    n_params : int
        Number of real parameters of the fit; the band must hold more than
        ``(n_params + 2) / 2`` usable (complex) points.

    Returns
    -------
    f_Hz, H, w : ndarray
        Frequencies (Hz), FRF values and weights of the points with a finite, non-zero
        ``H``, ``f > 0`` and weight > 0.

    Raises
    ------
    AnalysisError
        If the FRF has several outputs, the band is malformed, or too few points are usable.
    """
    if frf.n_outputs != 1:
        raise AnalysisError(
            f"the FRF has {frf.n_outputs} outputs; select one with Frf.output(...)"
        )
    if len(band_Hz) != 2:
        raise AnalysisError(f"band_Hz = {band_Hz} must be (f_lo, f_hi)")
    sub = frf.band(float(band_Hz[0]), float(band_Hz[1]))
    in_band = (frf.f_Hz >= float(band_Hz[0])) & (frf.f_Hz <= float(band_Hz[1]))
    w = fit_weights(frf, weights)[in_band]  # an array of weights refers to the whole grid
    H = np.asarray(sub.H, dtype=complex)
    ok = np.isfinite(H) & (np.abs(H) > 0) & (sub.f_Hz > 0) & (w > 0)
    if np.count_nonzero(ok) * 2 <= n_params + 2:
        raise AnalysisError(
            f"only {int(np.count_nonzero(ok))} usable points in band {band_Hz} Hz for "
            f"{n_params} parameters (points need finite, non-zero H, f > 0 and weight > 0)"
        )
    return sub.f_Hz[ok], H[ok], w[ok]
