"""Rational and modal fits (cosim.analysis.modal) on FRFs synthesised from known systems.

Tolerances: ω_n within 0.3 % and ζ within 3 % (relative) on noisy FRFs
with a ~125 µs delay. The reference values are docs/physics.md §1 (two-inertia ballscrew) and
§2 (rack-and-pinion tool-tip modes).
"""

from __future__ import annotations

from typing import Any

import control as ct
import numpy as np
import pytest
from scipy import signal

from cosim.analysis.frf import Frf, frf_from_model, h1_frf
from cosim.analysis.modal import (
    Mode,
    dominant_mode,
    fit_dominant_mode,
    fit_modes,
    fit_rational,
    fit_two_inertia,
    modes_from_roots,
    peak_attenuation_dB,
    two_inertia_modes,
)
from cosim.errors import AnalysisError

# docs/physics.md §1
J_M, J_L, K, C = 5.0853e-4, 2.6274e-4, 418.15, 0.0121
TICK_S = 125e-6
WN_MOTOR, ZETA_MOTOR = 1553.63, 0.022479  # from the eigenvalues of the two-inertia model
WN_ZERO, ZETA_ZERO = 1261.546, 0.018253  # roots of J_L s² + c s + k

WN_TOL, ZETA_TOL = 0.003, 0.03  # relative


def _pair(wn: float, zeta: float) -> list[float]:
    return [1.0, 2.0 * zeta * wn, wn * wn]


def _noisy(frf: Frf, delay_s: float, rel_noise: float, seed: int) -> Frf:
    """The FRF times exp(−jωτ) with complex multiplicative noise, and a coherence that is
    consistent with it (γ² = 1/(1 + noise²))."""
    rng = np.random.default_rng(seed)
    n = frf.f_Hz.size
    noise = rel_noise * (rng.standard_normal(n) + 1j * rng.standard_normal(n)) / np.sqrt(2)
    H = frf.H * np.exp(-2j * np.pi * frf.f_Hz * delay_s) * (1.0 + noise)
    coh = np.full(n, 1.0 / (1.0 + rel_noise**2))
    return Frf(frf.f_Hz, H, coh)


def _assert_mode(m: Mode, wn: float, zeta: float) -> None:
    assert abs(m.wn_rad_s / wn - 1.0) < WN_TOL, (m, wn)
    assert abs(m.zeta / zeta - 1.0) < ZETA_TOL, (m, zeta)


def _Gm() -> ct.TransferFunction:
    return ct.tf([J_L, C, K], np.polymul([1.0, 0.0], [J_M * J_L, C * (J_M + J_L),
                                                     K * (J_M + J_L)]))


def test_reference_values_are_the_model_roots() -> None:
    # Guard the constants above against the physics they claim to be.
    p = np.roots([J_M * J_L, C * (J_M + J_L), K * (J_M + J_L)])
    m = modes_from_roots(p)[0]
    assert m.wn_rad_s == pytest.approx(1553.6, abs=0.05)
    assert 100 * m.zeta == pytest.approx(2.248, abs=5e-4)
    z = modes_from_roots(np.roots([J_L, C, K]))[0]
    assert z.wn_rad_s == pytest.approx(1261.5, abs=0.05)
    assert 100 * z.zeta == pytest.approx(1.83, abs=5e-3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_inertia_Gm_with_delay_and_noise(seed: int) -> None:
    f = np.linspace(20.0, 1000.0, 1961)
    frf = _noisy(frf_from_model(_Gm(), f), 125e-6, 0.02, seed)
    motor, anti = fit_two_inertia(frf, (80.0, 500.0))
    _assert_mode(motor, WN_MOTOR, ZETA_MOTOR)
    _assert_mode(anti, WN_ZERO, ZETA_ZERO)
    fit = fit_rational(frf, (80.0, 500.0), 2, 2, integrator=True)
    assert fit.delay_s == pytest.approx(125e-6, abs=5e-6)
    assert fit.gain == pytest.approx(1.0 / J_M, rel=0.01)  # high-frequency asymptote 1/(J_m s)
    # Fits down to the noise: each of Re/Im of the log error has σ = 0.02/√2.
    assert fit.rms_log_error == pytest.approx(0.02 / np.sqrt(2), rel=0.15)
    # The callable model reproduces the noise-free FRF with its delay.
    f_chk = np.array([100.0, 200.0, 247.0, 300.0])
    H_true = frf_from_model(_Gm(), f_chk).H * np.exp(-2j * np.pi * f_chk * 125e-6)
    np.testing.assert_allclose(fit(f_chk), H_true, rtol=0.02)
    # ... and its python-control form is the same model without the delay.
    tf = fit.to_tf()
    np.testing.assert_allclose(tf(2j * np.pi * f_chk), fit(f_chk) * np.exp(
        2j * np.pi * f_chk * fit.delay_s), rtol=1e-9)


def test_without_delay_term_the_fit_is_biased() -> None:
    # The delay matters: with fit_delay=False the phase of 125 µs biases the mode (why the
    # fit has a delay term). This guards the delay term against being a no-op.
    f = np.linspace(20.0, 1000.0, 1961)
    frf = _noisy(frf_from_model(_Gm(), f), 125e-6, 0.005, 0)
    fit = fit_rational(frf, (80.0, 500.0), 2, 2, integrator=True, fit_delay=False)
    motor, _ = two_inertia_modes(fit)
    assert fit.rms_log_error > 5 * 0.005 or abs(motor.zeta / ZETA_MOTOR - 1) > ZETA_TOL


def test_coherence_weights_discount_bad_bins() -> None:
    # Corrupt a stretch of the FRF (as a drive nonlinearity or leakage would) and flag it
    # with low coherence: the coherence-weighted fit ignores it, a uniform fit does not.
    f = np.linspace(20.0, 1000.0, 1961)
    clean = _noisy(frf_from_model(_Gm(), f), 125e-6, 0.005, 7)
    bad = (f > 225.0) & (f < 240.0)  # just below the motor mode
    H = np.where(bad, 3.0 * clean.H, clean.H)
    coh = np.where(bad, 0.05, 0.9999)
    frf = Frf(f, H, coh)
    motor_w, _ = fit_two_inertia(frf, (80.0, 500.0))
    _assert_mode(motor_w, WN_MOTOR, ZETA_MOTOR)
    motor_u, _ = fit_two_inertia(frf, (80.0, 500.0), weights="uniform")
    assert abs(motor_u.zeta / ZETA_MOTOR - 1) > ZETA_TOL or abs(
        motor_u.wn_rad_s / WN_MOTOR - 1) > WN_TOL
    # The same through an explicit weight array on the whole grid.
    motor_a, _ = fit_two_inertia(frf, (80.0, 500.0), weights=np.where(bad, 0.0, 1.0))
    _assert_mode(motor_a, WN_MOTOR, ZETA_MOTOR)


def test_zoh_sampled_Gm_as_traced_at_8kHz() -> None:
    # The trace holds the torque applied during tick k and ω_m at the end of tick k:
    # H(z) = z·G_zoh(z). ZOH maps poles exactly (z = e^{sT}); the fit must find them.
    Gd = ct.sample_system(_Gm(), TICK_S, "zoh")
    f = np.linspace(20.0, 1000.0, 1961)
    H = frf_from_model(Gd, f).H * np.exp(2j * np.pi * f * TICK_S)
    fit = fit_rational(Frf(f, H), (80.0, 500.0), 2, 2, integrator=True)
    motor, anti = two_inertia_modes(fit)
    _assert_mode(motor, WN_MOTOR, ZETA_MOTOR)
    # The zeros of the sampled system sit at 1262.2 rad/s (ln z / T), not 1261.5.
    zd = np.log(np.asarray(ct.zeros(Gd), dtype=complex)) / TICK_S
    _assert_mode(anti, modes_from_roots(zd)[0].wn_rad_s, ZETA_ZERO)
    assert fit.delay_s == pytest.approx(-TICK_S / 2, abs=5e-6)  # ZOH +T/2, end-of-tick −T


def test_end_to_end_h1_then_fit_on_sampled_time_data() -> None:
    # Torque excitation into the ZOH-sampled G_m, output noise, H1, then the fit.
    rng = np.random.default_rng(3)
    Gd = ct.sample_system(_Gm(), TICK_S, "zoh")
    b = np.asarray(Gd.num[0][0], dtype=float)
    a = np.asarray(Gd.den[0][0], dtype=float)
    n = 24 * 8000
    t = np.arange(8000) * TICK_S
    u = np.tile(signal.chirp(t, 20.0, t[-1], 1000.0), n // 8000) + 0.5 * rng.standard_normal(n)
    y = signal.lfilter(b, a, u)
    y = y + 0.002 * np.std(y) * rng.standard_normal(n)
    frf = h1_frf(u, y, 8000.0, nperseg=8192)
    motor, anti = fit_two_inertia(frf, (100.0, 400.0))
    _assert_mode(motor, WN_MOTOR, ZETA_MOTOR)
    _assert_mode(anti, WN_ZERO, ZETA_ZERO)


@pytest.mark.parametrize("seed", [0, 1])
def test_table_side_Gt(seed: int) -> None:
    # G_t = (cs + k)/(J_L s² + cs + k): the table anti-resonance shows as its pole pair.
    Gt = ct.tf([C, K], [J_L, C, K])
    f = np.linspace(20.0, 1000.0, 1961)
    frf = _noisy(frf_from_model(Gt, f), 125e-6, 0.02, seed)
    fit = fit_rational(frf, (80.0, 500.0), 1, 2)
    _assert_mode(dominant_mode(fit), WN_ZERO, ZETA_ZERO)
    # The real zero −k/c = −34 558 rad/s lies far above the band; in the band it trades
    # off against the delay (1 − s/z ≈ e^{−2s/z}), so only its size is checked.
    assert fit.zeros.size == 1 and abs(fit.zeros[0]) > 2 * np.pi * 2000.0


@pytest.mark.parametrize("seed", [0, 1])
def test_closed_loop_like_frf(seed: int) -> None:
    # Complex pair (1320 rad/s, ζ 11.86 %) + real pole (−2554) + zero pair (1261.5, 1.83 %),
    # unit DC gain: the velocity loop seen at the motor encoder (docs/physics.md §1).
    wn, zeta, p_real = 1320.16, 0.11858, 2554.29
    num = np.polymul([p_real * wn**2 / WN_ZERO**2], _pair(WN_ZERO, ZETA_ZERO))
    den = np.polymul(_pair(wn, zeta), [1.0, p_real])
    frf = _noisy(frf_from_model(ct.tf(num, den), np.linspace(10.0, 1000.0, 1981)), 190e-6,
                 0.02, seed)
    for n_poles in (3, 4):  # the exact order, and the default with one surplus pole
        m = fit_dominant_mode(frf, (50.0, 600.0), n_poles=n_poles)
        _assert_mode(m, wn, zeta)
    fit = fit_rational(frf, (50.0, 600.0), 2, 3)
    assert fit.delay_s == pytest.approx(190e-6, abs=10e-6)
    real = fit.poles[np.abs(fit.poles.imag) < 1e-6]
    assert real.size == 1 and real[0].real == pytest.approx(-p_real, rel=0.05)


def test_active_damping_like_frf_and_peak_attenuation() -> None:
    # Active damping (docs/physics.md §1): pair −788.9 ± j1619.0 (ω 1801, ζ 43.8 %), real −1372.5.
    f = np.linspace(10.0, 1000.0, 1981)
    zeros = _pair(WN_ZERO, ZETA_ZERO)
    ad = ct.tf(np.polymul([1372.5 * 1801.0**2 / WN_ZERO**2], zeros),
               np.polymul(_pair(1801.0, 0.438), [1.0, 1372.5]))
    m = fit_dominant_mode(_noisy(frf_from_model(ad, f), 125e-6, 0.01, 4), (30.0, 700.0))
    _assert_mode(m, 1801.0, 0.438)
    # Peak ratio of two known second-order FRFs: 1/(2ζ√(1−ζ²)) each.
    lo = frf_from_model(ct.tf([1.0], [1.0 / 1320.0**2, 2 * 0.1 / 1320.0, 1.0]), f)
    hi = frf_from_model(ct.tf([1.0], [1.0 / 1320.0**2, 2 * 0.4 / 1320.0, 1.0]), f)
    q = lambda z: 1.0 / (2 * z * np.sqrt(1 - z * z))
    expected = 20 * np.log10(q(0.1) / q(0.4))
    assert peak_attenuation_dB(lo, hi, (10.0, 1000.0)) == pytest.approx(expected, abs=0.01)
    assert peak_attenuation_dB(hi, lo, (10.0, 1000.0)) == pytest.approx(-expected, abs=0.01)


def test_modes_from_roots() -> None:
    roots = [-34.92 + 1553.2j, -34.92 - 1553.2j, -2554.3, -0.7146, -156.55 + 1310.85j,
             -156.55 - 1310.85j]
    modes = modes_from_roots(roots)
    assert [round(m.wn_rad_s, 1) for m in modes] == [1320.2, 1553.6]
    assert modes[0].zeta == pytest.approx(0.1186, abs=1e-4)
    assert modes[1].f_Hz == pytest.approx(1553.6 / (2 * np.pi), rel=1e-4)
    m = Mode.from_root(modes[1].root)
    assert m.wn_rad_s == pytest.approx(modes[1].wn_rad_s) and m.zeta == pytest.approx(
        modes[1].zeta)
    assert modes_from_roots([-1.0, -2.0]) == []


def _compliance(modes: list[tuple[float, float, float]], f: np.ndarray) -> np.ndarray:
    """Σ 1/(m(s² + 2ζωs + ω²)) for (f_Hz, ζ, m_kg) modes: driving point, unit mode shape."""
    s = 2j * np.pi * f
    H = np.zeros_like(s)
    for f_n, z, m in modes:
        w = 2 * np.pi * f_n
        H = H + 1.0 / (m * (s**2 + 2 * z * w * s + w**2))
    return H


@pytest.mark.parametrize("kind", ["compliance", "accelerance"])
def test_fit_modes_two_close_modes_stiffness_and_mass(kind: str) -> None:
    # Rack-and-pinion tool tip (docs/physics.md §2): 32 Hz (1000 kg, ζ 3 %) and the ram mode
    # 35.71 Hz (483 kg, ζ 3.2 %, k = ω²m = 24.31 N/µm), plus a stiff out-of-band mode.
    true = [(32.0, 0.03, 1000.0), (35.71, 0.032, 483.0)]
    f = np.linspace(20.0, 120.0, 2001)
    H = _compliance(true + [(150.0, 0.05, 300.0)], f)
    if kind == "accelerance":
        H = H * (2j * np.pi * f) ** 2
    frf = _noisy(Frf(f, H), 0.0, 0.01, 5)
    fit = fit_modes(frf, (25.0, 60.0), 2, frf_kind=kind)
    assert len(fit.modes) == 2
    for m, (f_n, z, mass) in zip(fit.modes, true, strict=True):
        assert m.f_Hz == pytest.approx(f_n, rel=WN_TOL)
        assert m.zeta == pytest.approx(z, rel=ZETA_TOL)
        assert m.modal_mass_kg == pytest.approx(mass, rel=0.03)
        k_true = (2 * np.pi * f_n) ** 2 * mass
        assert m.modal_stiffness_N_per_m == pytest.approx(k_true, rel=0.03)
    assert fit.modes[1].modal_stiffness_N_per_m == pytest.approx(24.31e6, rel=0.03)
    # The residual terms stand in for the 150 Hz mode above the band (≈ 1/(m ω²)).
    sel = (f > 25) & (f < 60)
    s = 2j * np.pi * f[sel]
    resid = fit.residual_compliance_m_per_N + fit.residual_inverse_mass_per_kg / s**2
    out_of_band = _compliance([(150.0, 0.05, 300.0)], f[sel])
    # Two constant-like terms cannot follow 1/(m(ω² − Ω²)) exactly: ~10 % on average.
    assert np.mean(np.abs(resid / out_of_band - 1)) < 0.15
    # The model callable returns the fitted kind.
    rel = np.abs(fit(f[sel]) / H[sel] - 1)
    assert np.median(rel) < 0.02


def test_errors_name_the_problem() -> None:
    f = np.linspace(10.0, 100.0, 50)
    two = Frf(f, np.ones((50, 2)))
    with pytest.raises(AnalysisError, match="2 outputs"):
        fit_rational(two, (10.0, 100.0), 0, 2)
    with pytest.raises(AnalysisError, match="usable points"):
        fit_rational(Frf(f, np.ones(50)), (10.0, 12.0), 2, 2)
    with pytest.raises(AnalysisError, match="n_zeros = -1"):
        fit_rational(Frf(f, np.ones(50)), (10.0, 100.0), -1, 2)
    with pytest.raises(AnalysisError, match="weights"):
        bogus: Any = "bogus"
        fit_rational(Frf(f, np.ones(50)), (10.0, 100.0), 0, 2, weights=bogus)
    with pytest.raises(AnalysisError, match="frf_kind"):
        kind: Any = "displacement"
        fit_modes(Frf(f, np.ones(50)), (10.0, 100.0), 1, frf_kind=kind)
    with pytest.raises(AnalysisError, match="no complex pole pair"):
        # A first-order lag has no mode.
        fit = fit_rational(frf_from_model(ct.tf([1.0], [1.0 / 300.0, 1.0]), f), (10.0, 100.0),
                           0, 1, fit_delay=False)
        dominant_mode(fit)
