"""Modal parameters from a rational fit: the two-inertia modes and the dominant mode.

A fit (:func:`cosim.analysis.rational_fit.fit_rational`) gives poles and zeros; here they
become the modes commissioning reports: the motor mode and the table anti-resonance of a
two-inertia drive (G_m = ω_m/T_m), the least-damped in-band mode of a closed loop, and the
peak attenuation between two FRFs (of active damping, say).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cosim.analysis.fit_points import Weights
from cosim.analysis.frf import Frf
from cosim.analysis.modes import Mode
from cosim.analysis.rational_fit import RationalFit, fit_rational
from cosim.errors import AnalysisError


def _pick_dominant(modes: Sequence[Mode], band_Hz: tuple[float, float]) -> Mode:
    inband = [m for m in modes if band_Hz[0] <= m.f_Hz <= band_Hz[1]]
    pool = inband or list(modes)
    return min(pool, key=lambda m: m.zeta)


def two_inertia_modes(fit: RationalFit) -> tuple[Mode, Mode]:
    """(motor mode, anti-resonance) of a two-inertia fit: least-damped pole and zero pairs.

    Raises
    ------
    AnalysisError
        If the fit has no complex pole pair or no complex zero pair.
    """
    if not fit.pole_modes:
        raise AnalysisError(f"the fit in band {fit.band_Hz} Hz found no complex pole pair")
    if not fit.zero_modes:
        raise AnalysisError(f"the fit in band {fit.band_Hz} Hz found no complex zero pair")
    return _pick_dominant(fit.pole_modes, fit.band_Hz), _pick_dominant(
        fit.zero_modes, fit.band_Hz
    )


def dominant_mode(fit: RationalFit) -> Mode:
    """The least-damped complex pole pair with ω_n in the fit band (else overall).

    Raises
    ------
    AnalysisError
        If the fit has no complex pole pair.
    """
    if not fit.pole_modes:
        raise AnalysisError(f"the fit in band {fit.band_Hz} Hz found no complex pole pair")
    return _pick_dominant(fit.pole_modes, fit.band_Hz)


def fit_two_inertia(
    frf_Gm: Frf,
    band_Hz: tuple[float, float],
    *,
    fit_delay: bool = True,
    weights: Weights = "coherence",
) -> tuple[Mode, Mode]:
    """Motor mode and anti-resonance from G_m = ω_m/T_m (integrator, zero pair, pole pair).

    Parameters
    ----------
    frf_Gm : Frf
        Motor velocity over motor torque, (rad/s)/(N m).
    band_Hz : (float, float)
        Band around both the anti-resonance and the resonance, Hz.
    fit_delay, weights
        As in :func:`fit_rational`.

    Returns
    -------
    (Mode, Mode)
        Motor mode (pole pair) and table anti-resonance (zero pair).
    """
    fit = fit_rational(frf_Gm, band_Hz, 2, 2, integrator=True, fit_delay=fit_delay,
                       weights=weights)
    return two_inertia_modes(fit)


def fit_dominant_mode(
    frf: Frf,
    band_Hz: tuple[float, float],
    *,
    n_zeros: int = 2,
    n_poles: int = 4,
    integrator: bool = False,
    fit_delay: bool = True,
    weights: Weights = "coherence",
) -> Mode:
    """The dominant mode of a closed-loop-like FRF (least-damped in-band pole pair).

    The default model suits the closed velocity loop measured at the motor: a zero pair
    (the table anti-resonance), the dominant pole pair, and two more poles for the fast
    real pole above the band and, in the 8 kHz loop, the fast pole pair that the
    encoder-differentiated feedback adds (−6839 ± j741 rad/s for docs/physics.md §1). A
    surplus pole moves far out of the band and does no harm; with ``n_poles=3`` the
    sampled loop's mode comes out ~0.2 % high. See :func:`fit_rational` for the
    parameters.
    """
    fit = fit_rational(frf, band_Hz, n_zeros, n_poles, integrator=integrator,
                       fit_delay=fit_delay, weights=weights)
    return dominant_mode(fit)


def peak_attenuation_dB(frf_a: Frf, frf_b: Frf, band_Hz: tuple[float, float]) -> float:
    """20·log10(max|H_a| / max|H_b|) within a band, dB (positive when a peaks higher).

    Raises
    ------
    AnalysisError
        If either FRF has several outputs, or the band is empty for either.
    """
    peaks = []
    for name, frf in (("frf_a", frf_a), ("frf_b", frf_b)):
        if frf.n_outputs != 1:
            raise AnalysisError(f"{name} has {frf.n_outputs} outputs; select one")
        mag = np.abs(frf.band(float(band_Hz[0]), float(band_Hz[1])).H)
        mag = mag[np.isfinite(mag)]
        if mag.size == 0 or np.max(mag) <= 0:
            raise AnalysisError(f"{name} has no finite non-zero value in band {band_Hz} Hz")
        peaks.append(float(np.max(mag)))
    return float(20.0 * np.log10(peaks[0] / peaks[1]))
