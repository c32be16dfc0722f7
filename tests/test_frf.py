"""H1 estimator, coherence and model FRFs (cosim.analysis.frf)."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from scipy import signal

from cosim.analysis.frf import Frf, frf_from_model, h1_frf
from cosim.errors import AnalysisError, CosimError

FS_HZ = 8000.0
T_S = 1.0 / FS_HZ


def _resonator() -> tuple[np.ndarray, np.ndarray]:
    """A discrete 2nd-order system: 400 Hz, ζ 5 %, ZOH-sampled at 8 kHz (b, a of z⁻¹)."""
    wn, z = 2 * np.pi * 400.0, 0.05
    sysd = ct.sample_system(ct.tf([wn**2], [1, 2 * z * wn, wn**2]), T_S, "zoh")
    b = np.asarray(sysd.num[0][0], dtype=float)
    a = np.asarray(sysd.den[0][0], dtype=float)
    return b, a


def _true_H(b: np.ndarray, a: np.ndarray, f_Hz: np.ndarray) -> np.ndarray:
    return signal.freqz(b, a, worN=f_Hz, fs=FS_HZ)[1]


def _excitation(n: int, rng: np.random.Generator) -> np.ndarray:
    """Repeated 1 s linear chirps 10 -> 2000 Hz plus white noise (a stationary-ish mix).

    A single slow sweep cut into Welch segments is not stationary: at a ζ = 5 % resonance
    it biases H1 by 2-3 % even at γ² > 0.99 (measured while writing this test), so the
    chirp is repeated, as the paper's shaker test repeats its sweep.
    """
    t = np.arange(int(FS_HZ)) * T_S
    chirp = signal.chirp(t, f0=10.0, t1=t[-1], f1=2000.0)
    reps = -(-n // chirp.size)
    return np.tile(chirp, reps)[:n] + 0.5 * rng.standard_normal(n)


def test_h1_recovers_known_discrete_system_within_1_percent() -> None:
    rng = np.random.default_rng(0)
    b, a = _resonator()
    n = 32 * 8000  # 32 s at 8 kHz
    u = _excitation(n, rng)
    y = signal.lfilter(b, a, u) + 0.003 * rng.standard_normal(n)
    frf = h1_frf(u, y, FS_HZ, nperseg=8192)
    band = (frf.f_Hz >= 10.0) & (frf.f_Hz <= 1200.0)
    good = band & (frf.coherence > 0.99)
    # The test must look at most of the band, not a handful of lucky bins.
    assert np.count_nonzero(good) > 0.9 * np.count_nonzero(band)
    H_true = _true_H(b, a, frf.f_Hz[good])
    rel = np.abs(frf.H[good] - H_true) / np.abs(H_true)
    assert np.max(rel) < 0.01
    # The resonance itself (ζ 5 %, 400 Hz) is among the checked bins.
    assert np.any(np.abs(frf.f_Hz[good] - 400.0) < 2.0)


def test_coherence_follows_theory_and_drops_with_output_noise() -> None:
    # White input through H with white output noise: γ² = |H|²σu² / (|H|²σu² + σn²).
    rng = np.random.default_rng(1)
    b, a = _resonator()
    n = 16 * 8000
    u = rng.standard_normal(n)
    y_clean = signal.lfilter(b, a, u)
    means = []
    for sigma_n in (0.01, 0.3, 1.0):
        y = y_clean + sigma_n * rng.standard_normal(n)
        frf = h1_frf(u, y, FS_HZ, nperseg=1024)
        band = (frf.f_Hz > 50) & (frf.f_Hz < 2000)
        Habs2 = np.abs(_true_H(b, a, frf.f_Hz[band])) ** 2
        theory = Habs2 / (Habs2 + sigma_n**2)
        # 250 averaged segments: the estimate's bias/scatter is a few hundredths at most.
        assert np.mean(np.abs(frf.coherence[band] - theory)) < 0.03
        means.append(float(np.mean(frf.coherence[band])))
        # H1 stays unbiased by output noise where the coherence is still decent.
        ok = theory > 0.5
        H_true = _true_H(b, a, frf.f_Hz[band][ok])
        rel = np.abs(frf.H[band][ok] - H_true) / np.abs(H_true)
        assert np.median(rel) < 0.05
    assert means[0] > 0.97
    assert means[0] > means[1] > means[2]


def test_two_outputs_at_once_equal_separate_estimates() -> None:
    rng = np.random.default_rng(2)
    b, a = _resonator()
    u = _excitation(16000, rng)
    y1 = signal.lfilter(b, a, u)
    y2 = 3.0 * u + 0.01 * rng.standard_normal(u.size)
    both = h1_frf(u, np.column_stack([y1, y2]), FS_HZ, nperseg=1024,
                  output_labels=["omega_m", "v_load"], output_units=["rad/s", "m/s"],
                  input_label="torque", input_unit="N m")
    assert both.H.shape == (513, 2) and both.n_outputs == 2
    one = h1_frf(u, y1, FS_HZ, nperseg=1024)
    np.testing.assert_allclose(both.output("omega_m").H, one.H, rtol=1e-12)
    np.testing.assert_allclose(both.output(1).coherence, h1_frf(u, y2, FS_HZ,
                               nperseg=1024).coherence, rtol=1e-12)
    # A pure gain of 3 is recovered everywhere with input power.
    np.testing.assert_allclose(np.abs(both.output("v_load").H[1:]), 3.0, rtol=0.01)
    assert both.output(1).output_units == ("m/s",)
    # G_t-style ratio of two outputs of the same experiment: (3u)/(H u) = 3/H.
    ratio = both.output(1).ratio(both.output(0))
    sub = ratio.band(20, 800)
    ok = sub.coherence > 0.999  # leakage at the resonance lowers coherence: skip those bins
    assert np.count_nonzero(ok) > 0.6 * sub.f_Hz.size
    np.testing.assert_allclose(sub.H[ok], 3.0 / _true_H(b, a, sub.f_Hz[ok]), rtol=0.02)


def test_frf_views_band_magnitude_phase() -> None:
    f = np.array([1.0, 10.0, 100.0, 1000.0])
    H = np.array([10.0, 1.0j, -0.1, -0.01j])
    frf = Frf(f, H)
    np.testing.assert_allclose(frf.magnitude_dB(), [20.0, 0.0, -20.0, -40.0])
    np.testing.assert_allclose(frf.phase_deg(), [0.0, 90.0, 180.0, 270.0])
    np.testing.assert_allclose(frf.phase_deg(unwrap=False), [0.0, 90.0, 180.0, -90.0])
    sub = frf.band(5.0, 200.0)
    np.testing.assert_array_equal(sub.f_Hz, [10.0, 100.0])
    with pytest.raises(AnalysisError, match="holds no frequency"):
        frf.band(2000.0, 3000.0)
    with pytest.raises(AnalysisError, match="no output"):
        frf.output("nope")


def test_frf_from_model_continuous_and_discrete() -> None:
    wn, z = 1553.6, 0.02248
    sys = ct.tf([wn**2], [1, 2 * z * wn, wn**2])
    f = np.array([10.0, 247.26, 1000.0])
    frf = frf_from_model(sys, f)
    s = 2j * np.pi * f
    np.testing.assert_allclose(frf.H, wn**2 / (s**2 + 2 * z * wn * s + wn**2), rtol=1e-12)
    assert frf.coherence is None
    sysd = ct.sample_system(sys, T_S, "zoh")
    frfd = frf_from_model(sysd, f)
    zz = np.exp(s * T_S)
    num, den = np.asarray(sysd.num[0][0]), np.asarray(sysd.den[0][0])
    np.testing.assert_allclose(frfd.H, np.polyval(num, zz) / np.polyval(den, zz), rtol=1e-12)
    # Two outputs of a state-space model come out as columns.
    ss2 = ct.ss(ct.ss(sys).A, ct.ss(sys).B, np.vstack([ct.ss(sys).C, 2 * ct.ss(sys).C]),
                [[0.0], [0.0]])
    frf2 = frf_from_model(ss2, f)
    np.testing.assert_allclose(frf2.H[:, 1], 2 * frf2.H[:, 0], rtol=1e-12)
    with pytest.raises(AnalysisError, match="Nyquist"):
        frf_from_model(sysd, [100.0, 4100.0])
    with pytest.raises(AnalysisError, match="single-input"):
        frf_from_model(ct.ss(np.eye(1), np.ones((1, 2)), np.ones((1, 1)), np.zeros((1, 2))), f)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"u": np.ones(100), "y": np.ones(99)}, "u has 100 samples but y has 99"),
        ({"u": np.r_[np.ones(50), np.nan, np.ones(49)], "y": np.ones(100)}, r"u holds 1 non-finite"),
        ({"u": np.arange(100.0), "y": np.r_[np.ones(98), np.inf, 1.0]}, r"y holds 1 non-finite"),
        ({"u": np.ones(100), "y": np.ones(100)}, "no power"),
        ({"u": np.arange(100.0), "y": np.ones(100), "fs_Hz": 0.0}, r"fs_Hz = 0.0"),
        ({"u": np.arange(100.0), "y": np.ones(100), "fs_Hz": np.nan}, r"fs_Hz = nan"),
        ({"u": np.arange(100.0), "y": np.ones(100), "nperseg": 200}, r"nperseg = 200"),
        ({"u": np.arange(100.0), "y": np.ones(100), "nperseg": 50, "noverlap": 50}, r"noverlap = 50"),
    ],
)
def test_h1_rejects_bad_data(kwargs: dict, match: str) -> None:
    kwargs.setdefault("fs_Hz", FS_HZ)
    with pytest.raises(AnalysisError, match=match) as info:
        h1_frf(**kwargs)
    # Part of the package error tree and a ValueError, as the conventions require.
    assert isinstance(info.value, CosimError) and isinstance(info.value, ValueError)
