"""The stabilised modal fit on noisy FRFs: no noise poles, no split modes, f and ζ close.

The FRFs are simulated H1 measurements with two averages (``noisy_h1`` of
``benchmarks/modal_fit_noise.py``: noise entering with the force plus a sensor noise floor,
and the coherence estimated from the same two averages) of the randomised rack-and-pinion
plants of ``benchmarks/modal_fit_accuracy.py`` and of the commissioning's plant at
Kv = 2 (m/min)/mm, fitted as the commissioning fits them (accelerance, 25–100 Hz, two
modes, coherence weights). Seeds are fixed. Tolerances are about twice the largest error
the fit was measured to give on these seeds (σ = 5 %: 0.15 % in f, 0.24 percentage points
in ζ; σ = 20 %: 0.35 %, 0.19 percentage points; σ = 1 %: 0.02 %, 0.03 percentage points
where the minimal fit is off by up to 0.51 %), and a split or misplaced mode fails on the
count of modes near each true one (2 % or 3 % in f, about the half-power half-width).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from cosim.analysis import rackpinion_model as rm
from cosim.analysis.frf import Frf
from cosim.analysis.modal import fit_modes
from cosim.analysis.modal_fit import NOISE_POLE_STEPS, ModelOrder, _noise_pairs
from drivers.preload import PreloadGains

ROOT = Path(__file__).resolve().parents[1]
BAND = (25.0, 100.0)


def _noise_study() -> ModuleType:
    path = ROOT / "benchmarks" / "modal_fit_noise.py"
    spec = importlib.util.spec_from_file_location("modal_fit_noise", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


NOISE = _noise_study()
N_PLANTS = 4
CASES = NOISE.ACC.accuracy_cases(N_PLANTS, 7)
#: σ = 5 %: relative error of the H1 estimate where |H| is at its median.
SIGMA = 0.05
DF_PERCENT, DZETA_PP = 0.3, 0.5


def _grid_step(frf: Frf) -> float:
    return float(np.median(np.diff(frf.f_Hz)))


@pytest.mark.parametrize("i", range(N_PLANTS))
def test_stabilised_fit_of_a_noisy_frf(i: int) -> None:
    case = CASES[i]
    frf = NOISE.noisy_h1(NOISE.ACC.tool_tip_accelerance(case), SIGMA, 2,
                         np.random.default_rng(100 + i))
    fit = fit_modes(frf, BAND, 2, frf_kind="accelerance", order="stabilised")
    mode, spurious = NOISE.classify(fit.modes, case.truth, case.tool_only)
    assert not spurious, (i, fit.modes, case.truth, case.tool_only)
    assert mode is not None
    df = 100.0 * (mode.f_Hz / case.truth.f_Hz - 1.0)
    dz = 100.0 * (mode.zeta - case.truth.zeta)
    assert abs(df) <= DF_PERCENT, (i, df, dz)
    assert abs(dz) <= DZETA_PP, (i, df, dz)
    # no reported mode is a peak too sharp for the grid
    step = _grid_step(frf)
    assert all(m.zeta * m.f_Hz >= NOISE_POLE_STEPS * step for m in fit.modes)
    # nor any extra pair in the band
    if fit.extra_pairs.size:
        assert not np.any(_noise_pairs(fit.extra_pairs, BAND, step))


def _commissioning_frf(kv_m_min_mm: float) -> Frf:
    """Tool-tip accelerance of the linear model of the commissioning's plant and controller
    (Kp 2.5 N m s/rad, Ti 10 ms, M_T 10 %, sampled at 8 kHz/1 kHz) on its 0.05 Hz grid."""
    c = rm.ControllerSettings(
        Kp=2.5, Ti_s=0.01, Kv=rm.kv_from_m_per_min_per_mm(kv_m_min_mm), tension_torque_Nm=7.0,
        preload=PreloadGains(Kp=0.1, Ti_s=0.05, K_TM=0.5, K_TS=0.5),
        velocity_tick_s=125e-6, position_cycle_s=1e-3,
    )
    return rm.closed_loop_frf(rm.RackPinionParameters(), c,
                              np.arange(25.0, 100.0001, 0.05)).output("a_tool")


@pytest.mark.parametrize("seed", range(3))
def test_short_shaker_test_like_noise_does_not_split_the_mode(seed: int) -> None:
    """Kv = 2 (m/min)/mm with σ = 20 % (the short shaker test's relative error): one mode
    near 35.8 Hz and one near 32 Hz; the 35.8 Hz one within 0.7 % in f and 0.4 percentage
    points in ζ of the fit of the noise-free FRF (35.797 Hz, 2.653 %)."""
    clean = _commissioning_frf(2.0)
    ref = fit_modes(clean, BAND, 2, frf_kind="accelerance", order="stabilised")
    ref_mode = min(ref.modes, key=lambda m: abs(m.f_Hz - 35.8))
    assert ref_mode.f_Hz == pytest.approx(35.797, abs=0.005)
    assert 100 * ref_mode.zeta == pytest.approx(2.653, abs=0.005)
    frf = NOISE.noisy_h1(clean, 0.2, 2, np.random.default_rng(seed))
    fit = fit_modes(frf, BAND, 2, frf_kind="accelerance", order="stabilised")
    near = [m for m in fit.modes if abs(m.f_Hz / 35.8 - 1.0) < 0.03]
    assert len(near) == 1, fit.modes
    assert len([m for m in fit.modes if abs(m.f_Hz / 32.0 - 1.0) < 0.03]) == 1, fit.modes
    assert near[0].f_Hz == pytest.approx(ref_mode.f_Hz, rel=0.007)
    assert 100 * near[0].zeta == pytest.approx(100 * ref_mode.zeta, abs=0.4)


#: The plants among the first 14 whose minimal fit is biased by more than 0.15 % in f by
#: the servo modes near the structural mode (at σ = 1 %, seeds 200 + i).
BIASED = (1, 3, 7, 8, 13)


def test_light_noise_still_gets_the_servo_modes_poles() -> None:
    """σ = 1 %: the stabilised fit is never worse than the minimal one and removes most of
    its bias (median |Δf| 0.019 % against 0.21 %)."""
    cases = NOISE.ACC.accuracy_cases(max(BIASED) + 1, 7)
    orders: tuple[ModelOrder, ...] = ("minimal", "stabilised")
    errs: dict[str, list[np.ndarray]] = {o: [] for o in orders}
    for i in BIASED:
        case = cases[i]
        frf = NOISE.noisy_h1(NOISE.ACC.tool_tip_accelerance(case), 0.01, 2,
                             np.random.default_rng(200 + i))
        for order in orders:
            fit = fit_modes(frf, BAND, 2, frf_kind="accelerance", order=order)
            mode, spurious = NOISE.classify(fit.modes, case.truth, case.tool_only)
            assert not spurious and mode is not None, (i, order, fit.modes)
            errs[order].append(np.abs(NOISE.ACC.FitResult(mode).errors(case.truth)))
    mn, st = np.array(errs["minimal"]), np.array(errs["stabilised"])
    assert np.all(st <= mn + 0.01), (mn, st)
    assert np.median(mn[:, 0]) > 0.15
    assert np.median(st[:, 0]) < 0.04 and np.median(st[:, 1]) < 0.06


def test_stabilised_is_the_default() -> None:
    case = CASES[0]
    frf = NOISE.ACC.tool_tip_accelerance(case)
    default = fit_modes(frf, BAND, 2, frf_kind="accelerance")
    assert default.stabilisation is not None and default.n_poles > 4


def test_noise_pairs_are_the_peaks_too_sharp_for_the_grid() -> None:
    w = 2 * np.pi
    wz = np.array([
        [w * 36.0, 0.001],  # ζ·f = 0.036 Hz < 2 steps of 0.1 Hz: noise
        [w * 36.0, 0.01],  # 0.36 Hz: a mode
        [w * 150.0, 0.0001],  # sharp, but far outside the band
        [w * 60.0, 1.5],  # a pair of real poles
    ])
    assert _noise_pairs(wz, BAND, 0.1).tolist() == [True, False, False, False]
