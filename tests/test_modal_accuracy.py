"""Accuracy of the tool-tip modal fit against the closed-loop eigenvalues, and the
stabilisation diagram it is chosen from.

The plants are the randomised rack-and-pinion loops of ``benchmarks/modal_fit_accuracy.py``
(the same generator and truth, seeded): for each, ``fit_modes`` on the tool-tip accelerance
over the commissioning's band must give the structural mode's closed-loop eigenvalue within
0.1 % in f and 0.1 percentage points in ζ. The stabilisation diagram must find the poles of
a synthetic sum of modes and mark them stable.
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
from cosim.analysis.modes import Mode
from cosim.analysis.stabilisation import mark_stability, stabilisation_diagram
from cosim.modal_plots import STABILITY_MARKERS, stabilisation_figure

ROOT = Path(__file__).resolve().parents[1]
N_PLANTS, SEED = 8, 7
DF_PERCENT, DZETA_PP = 0.1, 0.1


def _study() -> ModuleType:
    path = ROOT / "benchmarks" / "modal_fit_accuracy.py"
    spec = importlib.util.spec_from_file_location("modal_fit_accuracy", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


STUDY = _study()
CASES = STUDY.accuracy_cases(N_PLANTS, SEED)


def test_the_plants_cover_the_hard_cases() -> None:
    """The seeded set holds a well-damped structural mode (ζ 5–8 %) with a servo mode
    within 15 % in frequency, and spans 1–8 % damping."""
    zetas = np.array([c.truth.zeta for c in CASES])
    assert np.all((zetas >= 0.01) & (zetas <= 0.08))
    hard = [c for c in CASES if 0.05 <= c.truth.zeta <= 0.08 and c.servo_gap <= 0.15]
    assert len(hard) >= 2
    assert zetas.min() < 0.03 and zetas.max() > 0.07


@pytest.mark.parametrize("i", range(N_PLANTS))
def test_fit_recovers_the_closed_loop_eigenvalue(i: int) -> None:
    case = CASES[i]
    frf = STUDY.tool_tip_accelerance(case)
    fit = fit_modes(frf, (25.0, 100.0), 2, frf_kind="accelerance", order="stabilised")
    assert len(fit.modes) == 2
    m = min(fit.modes, key=lambda x: abs(x.f_Hz - case.truth.f_Hz))
    df = 100.0 * (m.f_Hz / case.truth.f_Hz - 1.0)
    dz = 100.0 * (m.zeta - case.truth.zeta)
    assert abs(df) <= DF_PERCENT, (i, case.truth, m)
    assert abs(dz) <= DZETA_PP, (i, case.truth, m)
    # The other mode is the tool-tip-only one, decoupled from the loop: its plant values.
    other = next(x for x in fit.modes if x is not m)
    assert other.f_Hz == pytest.approx(case.tool_only.f_Hz, rel=1e-3)
    assert other.zeta == pytest.approx(case.tool_only.zeta, abs=1e-3)
    assert other.modal_mass_kg == pytest.approx(case.plant.modes[1].m, rel=0.01)
    # More poles than the two modes, and a model that reproduces the FRF.
    assert fit.n_poles > 4
    assert fit.extra_pairs.shape == (fit.n_poles // 2 - 2, 2)
    assert fit.rms_rel_error < 1e-3
    sel = (frf.f_Hz >= 25.0) & (frf.f_Hz <= 100.0)
    rel = np.abs(fit(frf.f_Hz[sel]) / frf.H.reshape(-1)[sel] - 1.0)
    assert np.max(rel) < 1e-2


def test_default_plant_at_low_gain_matches_the_continuous_poles() -> None:
    """Kp 0.5 (servo modes at 40–42 Hz, ζ ~ 38 %): the fitted 35 Hz mode is the continuous
    closed loop's 35.66 Hz, 3.20 % (the minimal order gives 3.11 %)."""
    c = rm.ControllerSettings(Kp=0.5, sampled=False)
    want = min(rm.closed_loop_modes(c=c), key=lambda x: abs(x.f_Hz - 35.7))
    frf = rm.tool_tip_compliance(c=c)
    modes = fit_modes(frf, (25.0, 100.0), 2, weights="uniform", order="stabilised").modes
    got = min(modes, key=lambda x: abs(x.f_Hz - 35.7))
    assert got.f_Hz == pytest.approx(want.f_Hz, rel=1e-3)
    assert 100 * got.zeta == pytest.approx(100 * want.zeta, abs=0.02)
    assert 100 * want.zeta == pytest.approx(3.20, abs=0.01)


# ------------------------------------------------------------------- stabilisation diagram

TRUE_MODES = [(40.0, 0.02, 200.0), (55.0, 0.04, 500.0), (80.0, 0.01, 300.0)]  # f, ζ, m


def _compliance(f: np.ndarray) -> np.ndarray:
    s = 2j * np.pi * f
    H = np.zeros_like(s)
    for f_n, z, m in TRUE_MODES:
        w = 2 * np.pi * f_n
        H = H + 1.0 / (m * (s**2 + 2 * z * w * s + w**2))
    return H


def test_stabilisation_diagram_finds_and_marks_the_modes() -> None:
    f = np.linspace(20.0, 120.0, 1001)
    d = stabilisation_diagram(Frf(f, _compliance(f)), (20.0, 120.0), orders=range(2, 15, 2))
    assert [o.n_poles for o in d.orders] == list(range(2, 15, 2))
    assert d.f_tol == 0.01 and d.zeta_tol == 0.05
    assert all(not p.stable_f for p in d.orders[0].poles)  # nothing to compare with
    for order in d.orders:
        if order.n_poles < 6:
            assert len(order.poles) < 3  # too few poles for three modes
            continue
        assert order.rms_rel_error < 1e-6
        # from the order after the first exact one on, the three modes are stable
        for f_n, z, _ in TRUE_MODES:
            hit = min(order.poles, key=lambda p: abs(p.mode.f_Hz - f_n))
            assert hit.mode.f_Hz == pytest.approx(f_n, rel=1e-6)
            assert hit.mode.zeta == pytest.approx(z, abs=1e-6)
            assert hit.stable == (order.n_poles > 6)
    stable = d.stable_modes()
    for f_n, z, _ in TRUE_MODES:
        assert min(abs(m.f_Hz - f_n) for m in stable) < 1e-4
    # the fit uses the same diagram: its 2 dominant modes are the 40 and 80 Hz ones
    # (compliance peaks 1/(2ζk): 40 Hz 1.98, 80 Hz 0.66, 55 Hz 0.21 µm/N), with all six poles
    fit = fit_modes(Frf(f, _compliance(f)), (20.0, 120.0), 2, order="stabilised")
    assert [round(m.f_Hz, 6) for m in fit.modes] == [40.0, 80.0]
    assert [round(m.modal_mass_kg or 0.0, 3) for m in fit.modes] == [200.0, 300.0]
    assert fit.stabilisation is not None and fit.n_poles == 6


def test_mark_stability_applies_the_tolerances() -> None:
    w = 2 * np.pi * 50.0

    def root(f_rel: float, z: float) -> complex:
        return Mode(w * f_rel, z).root

    sets = [
        (2, np.array([root(1.0, 0.02)]), 0.1),
        (4, np.array([root(1.005, 0.0205), -10.0 + 0j]), 0.05),  # 0.5 % in f, 2.5 % in ζ
        (6, np.array([root(1.005, 0.025), root(1.6, 0.01)]), 0.01),  # ζ +22 %; a new pole
        (8, np.array([root(1.03, 0.025)]), 0.001),  # 2.5 % in f
    ]
    d = mark_stability(sets, (20.0, 100.0))
    flags = [[(p.stable_f, p.stable_zeta) for p in o.poles] for o in d.orders]
    assert flags == [[(False, False)], [(True, True)], [(True, False), (False, False)],
                     [(False, False)]]
    assert d.orders[2].poles[1].mode.f_Hz == pytest.approx(80.0)
    assert [o.rms_rel_error for o in d.orders] == [0.1, 0.05, 0.01, 0.001]
    assert d.stable_modes(4)[0].f_Hz == pytest.approx(50.25)
    assert d.stable_modes(6) == []


def test_stabilisation_figure_draws_every_pole() -> None:
    f = np.linspace(20.0, 120.0, 501)
    frf = Frf(f, _compliance(f))
    fit = fit_modes(frf, (20.0, 120.0), 2, order="stabilised")
    assert fit.stabilisation is not None
    fig = stabilisation_figure(fit.stabilisation, frf, fit)
    ax = fig.axes[0]
    n_drawn = sum(np.asarray(c.get_offsets()).shape[0] for c in ax.collections)
    assert n_drawn == sum(len(o.poles) for o in fit.stabilisation.orders)
    legend = ax.get_legend()
    assert legend is not None
    labels = [t.get_text() for t in legend.get_texts()]
    assert set(STABILITY_MARKERS) <= set(labels)
    assert f"chosen order ({fit.n_poles} poles)" in labels
    assert ax.get_xlabel() == "f [Hz]" and ax.get_ylabel() == "model order [poles]"
    assert len(fig.axes) == 2  # the FRF's magnitude on a twin axis
