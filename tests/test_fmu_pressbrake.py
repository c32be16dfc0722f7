"""The press-brake FMU (fmus/pressbrake): physics against docs/physics.md §3, solver, bad input.

Figures and tolerances (defaults, docs/physics.md §3; formulas in cosim.analysis.hydraulics):

* hydraulic natural frequency by FRF about mid-stroke: the formula
  √(β(A_A²/V_A + A_B²/V_B)/m) within 5 % (measured 0.03 %) and the FMU's own
  linearisation within 1 %;
* force capacity stalled at the bottom stop at full opening: p_s·A_A within 2 % and
  exactly p_supply·A_A − p_T·A_B within 0.1 %;
* no-load speed: the textbook 69 mm/s is K·√(p_s/2)/A_A, the speed of a symmetric
  cylinder; with a (nearly) symmetric cylinder and no load the FMU runs at it within 2 %
  (supply droop −1.2 %, tank pressure −0.7 %). The real differential cylinder runs at
  the exact steady state of its orifices within 0.5 % (≈ 90 mm/s down, 62 mm/s up);
* lost supply: the counterbalance valves hold the ram to < 0.5 mm over 2 s (leakage
  limited, C_i·Δp/A_B ≈ 0.1 mm/s); without them it falls > 10 mm;
* supply within ±10 % of 210 bar through a full-speed down/up stroke;
* solver: RK4 at h = 62.5 µs, h/2, h/4 agree to 0.1 µm / 0.02 bar; the default matches a
  stiff Radau reference (fmus/pressbrake/reference) to 1 µm / 0.2 bar.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from numpy.testing import assert_allclose

from cosim.analysis import hydraulics as hyd
from cosim.analysis.frf import h1_frf
from cosim.analysis.modal import dominant_mode, fit_rational
from cosim.errors import CosimError, FmuCallError
from cosim.fmu import FmuSlave
from fmus.build import FMUS_DIR, ensure_fmu
from fmus.variables import load_table

TICK_NS = 125_000
TICK_S = 125e-6
FS_HZ = 8000.0
REFERENCE = FMUS_DIR / "pressbrake" / "reference"
BAR = 1e5
OUTPUTS = (
    "y1",
    "y2",
    "v1",
    "v2",
    "heave",
    "tilt",
    "pA1",
    "pB1",
    "pA2",
    "pB2",
    "p_supply",
    "xv1",
    "xv2",
    "F_bend1",
    "F_bend2",
    "y1_enc",
    "y2_enc",
    "F_hyd1",
    "F_hyd2",
    "F_stop1",
    "F_stop2",
    "cbv_open1",
    "cbv_open2",
    "Q_pump",
    "V_acc",
)
P = hyd.PressBrakeParameters.defaults()
A_A, A_B = hyd.areas(P)
G = 9.81


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return ensure_fmu("pressbrake")


@pytest.fixture
def make_rig(fmu_path: Path) -> Iterator[Callable[..., Rig]]:
    """Factory of :class:`Rig` instances, all closed at teardown (also when a test fails)."""
    made: list[Rig] = []

    def make(parameters: dict[str, Any] | None = None, outputs: Sequence[str] = OUTPUTS) -> Rig:
        rig = Rig(fmu_path, parameters, outputs)
        made.append(rig)
        return rig

    yield make
    for rig in made:
        rig.close()


class Rig:
    """One press-brake FMU instance driven in segments of constant inputs.

    After every ``step_ticks`` ticks the outputs are appended to :attr:`rows` and the time
    to :attr:`t`; ``rig[name]`` is one output's record.
    """

    def __init__(
        self, path: Path, parameters: dict[str, Any] | None = None, outputs: Sequence[str] = OUTPUTS
    ) -> None:
        self.fmu = FmuSlave(path)
        self.fmu.initialize(parameters or {})
        self.u = self.fmu.real_port(["u1", "u2"])
        self.flags = self.fmu.boolean_port(["pump_enable", "supply_dump"])
        self.out = self.fmu.real_port(list(outputs))
        self.names = tuple(outputs)
        self.t: list[float] = [0.0]
        self.rows: list[np.ndarray] = [self.fmu.get_port(self.out).copy()]

    def segment(
        self,
        duration_s: float,
        u1: float,
        u2: float | None = None,
        *,
        pump: bool = True,
        dump: bool = False,
        step_ticks: int = 8,
    ) -> None:
        """Hold the inputs for ``duration_s`` (whole steps of ``step_ticks`` ticks)."""
        self.u.values[:] = (u1, u1 if u2 is None else u2)
        self.fmu.set_port(self.u)
        self.flags.values[:] = (pump, dump)
        self.fmu.set_port(self.flags)
        for _ in range(round(duration_s / (step_ticks * TICK_S))):
            self.fmu.do_step(step_ticks * TICK_NS)
            self.t.append(self.fmu.time_ns / 1e9)
            self.rows.append(self.fmu.get_port(self.out).copy())

    def __getitem__(self, name: str) -> np.ndarray:
        return np.array(self.rows)[:, self.names.index(name)]

    @property
    def time_s(self) -> np.ndarray:
        return np.array(self.t)

    def close(self) -> None:
        self.fmu.close()


# ====================================================================== build and table


def test_fmu_validates_with_no_problems(fmu_path: Path) -> None:
    assert validate_fmu(str(fmu_path)) == []


def test_table_defaults_are_physics_md_section_3() -> None:
    t = load_table(FMUS_DIR / "pressbrake" / "variables.toml").by_name()
    expected = {
        "p_s": 210e5,
        "p_T": 3e5,
        "rho": 870.0,
        "beta": 1.0e9,
        "K_valve": 6.75e-7,
        "C_d": 0.61,
        "f_valve": 85.0,
        "stroke": 0.25,
        "V0_A": 0.5e-3,
        "V0_B": 0.5e-3,
        "m_side": 1200.0,
        "F_c": 2e3,
        "b_visc": 1e4,
        "C_i": 1.5e-12,
        "F_b": 250e3,
        "delta_0": 0.5e-3,
        "bend_hardening": 0.1,
        "delta_h": 6e-3,
        "span": 2.6,
        "encoder_resolution": 5e-6,
    }
    for name, value in expected.items():
        assert t[name].start == pytest.approx(value, rel=1e-12), name
    # docs/physics.md: A_A = 0.03142, A_B = 0.01602 m² (bore 200, rod 140 mm)
    assert A_A == pytest.approx(0.03142, rel=2e-4) and A_B == pytest.approx(0.01602, rel=2e-4)
    # 3° over the 2.6 m span is the 136 mm stroke difference; the stop sits beyond it
    assert 2.6 * math.tan(math.radians(3.0)) == pytest.approx(0.136, abs=5e-4)
    tilt_stop = t["tilt_stop"].start
    assert isinstance(tilt_stop, float)
    assert math.radians(3.0) < tilt_stop < math.radians(3.5)


def test_valve_rating_gives_table_flow_gain(fmu_path: Path) -> None:
    # 75.7 L/min (20 gal/min) at 70 bar across the valve, 35 bar per edge
    q_rated = 75.7e-3 / 60.0
    assert hyd.valve_flow_gain(q_rated, 70e5) == pytest.approx(6.75e-7, rel=2e-3)
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        assert fmu.get("valve_Q_rated") == pytest.approx(q_rated, rel=2e-3)
        # K = C_d·w_area·√(2/ρ): the metering area of a 20 gpm valve edge, ≈ 23 mm²
        assert fmu.get("valve_area") == pytest.approx(6.75e-7 / (0.61 * math.sqrt(2 / 870)))
        assert 20e-6 < fmu.get("valve_area") < 26e-6


# ====================================================================== analytic figures


def test_formulas_reproduce_physics_md_values() -> None:
    mid = 0.125
    assert hyd.natural_frequency(mid) == pytest.approx(521.0, rel=2e-3)
    assert hyd.natural_frequency(mid) / (2 * math.pi) == pytest.approx(82.9, abs=0.05)
    assert hyd.natural_frequency_symmetric(mid) == pytest.approx(689.0, rel=2e-3)
    assert hyd.natural_frequency_symmetric() / (2 * math.pi) == pytest.approx(109.7, abs=0.1)
    w_min, y_min = hyd.minimum_natural_frequency()
    assert w_min / (2 * math.pi) == pytest.approx(81.0, abs=0.1)
    assert y_min == pytest.approx(0.157, abs=1e-3)
    assert hyd.stall_force() == pytest.approx(655e3, rel=1e-3)
    assert hyd.stall_force(p_supply_Pa=189e5) == pytest.approx(589e3, rel=1e-3)
    assert hyd.force_capacity() == pytest.approx(210e5 * A_A)
    assert hyd.no_load_speed_symmetric() == pytest.approx(0.069, abs=1e-3)


def test_linearisation_damping_and_gain_limit_at_hold() -> None:
    # docs/physics.md: ζ_h ≈ 0.007 from leakage and viscous friction; K_v < 2ζ_h·ω_h ≈ 9 1/s
    sys = hyd.linearise(0.125, 0.0, include_coulomb=False)
    mode = hyd.hydraulic_mode(sys)
    assert mode.wn_rad_s == pytest.approx(hyd.natural_frequency(0.125), rel=1e-3)
    b_only = P.b_visc / (2 * P.m_side * mode.wn_rad_s)  # viscous share alone, 0.0080
    assert b_only < mode.zeta < 0.011
    assert hyd.position_gain_limit(mode.zeta, mode.wn_rad_s) == pytest.approx(9.0, abs=1.0)
    # linearised Coulomb friction at standstill (F_c/v_s = 2e6 N s/m) overdamps the mode
    with pytest.raises(CosimError, match="overdamped"):
        hyd.hydraulic_mode(hyd.linearise(0.125, 0.0))


def test_analysis_refuses_bad_arguments_naming_them() -> None:
    with pytest.raises(CosimError, match=r"unknown parameter\(s\) \['bulk'\]"):
        hyd.PressBrakeParameters.defaults(bulk=1e9)
    with pytest.raises(ValueError, match=r"beta = -1.0 must be > 0"):
        hyd.PressBrakeParameters.defaults(beta=-1.0)
    with pytest.raises(CosimError, match=r"y_m = 0.3 m must lie within the stroke"):
        hyd.natural_frequency(0.3)
    with pytest.raises(CosimError, match=r"opening = 0.0 must be in \[-1, 1\] and not 0"):
        hyd.steady_speed(0.0)
    with pytest.raises(CosimError, match=r"the load 1000000.0 N stalls the piston"):
        hyd.steady_speed(1.0, load_N=1e6)  # more than the 655 kN the cylinder can push


# ====================================================================== state and kinematics


def test_starts_at_rest_holding_the_weight(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig({"y1_start": 0.05, "y2_start": 0.06})
    pa, pb = hyd.hold_pressures()
    assert rig["pA1"][0] == pytest.approx(pa) and rig["pB2"][0] == pytest.approx(pb)
    # pA + pB = p_s + p_T and the cylinder force carries m g (69.5 / 143.5 bar)
    assert pa / BAR == pytest.approx(69.46, abs=0.01) and pb / BAR == pytest.approx(
        143.54, abs=0.01
    )
    assert rig["F_hyd1"][0] == pytest.approx(-P.m_side * G, abs=1e-6)
    rig.segment(0.01, 0.0)
    # no start-up jolt; with the zero-lap valve shut only cross-piston leakage (B -> A,
    # C_i·74 bar = 11 mL/s) lets the ram creep, < 1 mm/s, less than an encoder count here
    assert abs(rig["y1"][-1] - 0.05) < 5e-6 and abs(rig["y2"][-1] - 0.06) < 5e-6
    assert 0.0 < rig["v1"][-1] < 1e-3
    assert rig["tilt"][0] == pytest.approx(math.asin(0.01 / 2.6), rel=1e-12)


def test_encoders_quantise_to_5_um(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig({"y1_start": 0.1, "y2_start": 0.1})
    rig.segment(0.05, 0.05, 0.03, step_ticks=1)
    y, enc = rig["y1"], rig["y1_enc"]
    res = 5e-6
    assert np.all(enc <= y + 1e-15) and np.all(y - enc < res)
    assert_allclose(enc / res, np.round(enc / res), atol=1e-6)
    steps = np.unique(np.round(np.diff(enc) / res))
    assert set(steps) <= {0.0, 1.0} and 1.0 in steps  # moving down a quantum at a time
    assert np.ptp(rig["y2_enc"]) > 10 * res


def test_tilt_is_limited_by_the_stop(make_rig: Callable[..., Rig]) -> None:
    # opposite commands tilt the ram; the mechanical stop beyond 3° (0.0559 rad) holds it
    rig = make_rig({"y1_start": 0.125, "y2_start": 0.125, "F_b": 0.0})
    rig.segment(1.4, -1.0, 1.0)
    tilt, y1, y2 = rig["tilt"], rig["y1"], rig["y2"]
    stop = 0.05585
    assert tilt.max() > math.radians(3.0)  # the programmable 3° (136 mm) is reachable
    assert tilt.max() < stop + 2e-4  # ... and the stop holds (k_tilt_stop 1.69e10 N m/rad)
    assert np.ptp(tilt[-100:]) < 1e-5  # resting against it
    # the kinematics of the rigid ram
    assert_allclose(rig["heave"], 0.5 * (y1 + y2), atol=1e-12)
    assert_allclose(np.sin(tilt), (y2 - y1) / 2.6, atol=1e-12)


# ====================================================================== hydraulic mode


def _frf_run(fmu_path: Path, parameters: dict[str, Any]) -> tuple[float, float, float]:
    """Move down slowly through mid-stroke with a multisine on both valves.

    Moving keeps the tanh Coulomb friction saturated (at standstill its F_c/v_s slope would
    overdamp the mode). The FRF is velocity over *spool position*: the valve's own
    dynamics (85 Hz, close to the mode) drop out, and the fitted pole pair is the oil
    column's. Returns (f_measured_Hz, coherence_min_in_band, mean y_m).
    """
    u0, amp, period_s, periods = 0.2, 0.0015, 0.25, 4
    freqs = np.arange(40.0, 140.0 + 1e-9, 4.0)  # lines on the 4 Hz grid of one period
    phases = np.random.default_rng(1).uniform(0.0, 2 * np.pi, freqs.size)
    n_period = round(period_s * FS_HZ)
    n_settle, n_meas = 3 * n_period, periods * n_period
    k = np.arange(n_settle + n_meas)
    exc = amp * np.sin(2 * np.pi * freqs[None, :] * (k[:, None] / FS_HZ) + phases).sum(axis=1)
    exc[: 2 * n_period] = 0.0  # settle onto the ramp first, then one periodic warm-up period
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({"y1_start": 0.105, "y2_start": 0.105, "F_b": 0.0, **parameters})
        pin = fmu.real_port(["u1", "u2"])
        pout = fmu.real_port(["xv1", "v1", "y1"])
        rec = np.empty((n_meas, 3))
        for i in range(k.size):
            pin.values[:] = u0 + exc[i]
            fmu.set_port(pin)
            fmu.do_step(TICK_NS)
            if i >= n_settle:
                rec[i - n_settle] = fmu.get_port(pout)
    assert rec[:, 1].min() > 6e-3  # still moving down: friction saturated throughout
    # periodic excitation, one period per segment, no window: leakage-free lines
    frf = h1_frf(rec[:, 0], rec[:, 1], FS_HZ, nperseg=n_period, noverlap=0, window="boxcar")
    band = (40.0, 140.0)
    fit = fit_rational(frf, band, 0, 2, fit_delay=False)
    mode = dominant_mode(fit)
    lines = np.isin(np.round(frf.f_Hz, 6), np.round(freqs, 6))
    assert frf.coherence is not None
    return mode.f_Hz, float(frf.coherence[lines].min()), float(rec[:, 2].mean())


def test_hydraulic_natural_frequency_by_frf(fmu_path: Path) -> None:
    f_meas, coherence, y_mean = _frf_run(fmu_path, {})
    assert 0.10 < y_mean < 0.15  # about mid-stroke
    assert coherence > 0.8
    f_formula = hyd.natural_frequency(y_mean) / (2 * math.pi)  # 82.5 Hz at y = 0.129 m
    assert f_meas == pytest.approx(f_formula, rel=0.05)  # within 5 %
    # the FMU's own linearisation at the operating point (K_c of the open valve included)
    lin = hyd.hydraulic_mode(hyd.linearise(y_mean, 0.2))  # spool ≈ u0 = 0.2
    assert f_meas == pytest.approx(lin.f_Hz, rel=0.01)
    # ... and it is the oil column, not the 85 Hz valve: a 200 Hz valve leaves it in place,
    # halving β lowers it by √2
    f_fast_valve, _, _ = _frf_run(fmu_path, {"f_valve": 200.0})
    assert f_fast_valve == pytest.approx(f_meas, rel=0.005)
    f_soft, _, _ = _frf_run(fmu_path, {"beta": 0.5e9})
    assert f_soft == pytest.approx(f_meas / math.sqrt(2.0), rel=0.01)


# ====================================================================== capacity and speed


@pytest.mark.parametrize("p_s", [210e5, 189e5])
def test_force_capacity_stalled_at_bottom_stop(make_rig: Callable[..., Rig], p_s: float) -> None:
    rig = make_rig({"p_s": p_s, "y1_start": 0.235, "y2_start": 0.235, "F_b": 0.0})
    rig.segment(0.6, 1.0)  # full opening into the bottom end stop, then stalled
    assert rig["y1"][-1] == pytest.approx(0.25, abs=1e-4)  # on the stop (k_stop 1e10 N/m)
    assert abs(rig["v1"][-1]) < 1e-5
    for side in ("1", "2"):
        force = rig["F_hyd" + side][-1]
        # p_s·A_A within 2 % (655 kN at 210 bar, 589 kN at 189 bar)
        assert force == pytest.approx(p_s * A_A, rel=0.02)
        # exactly: cap side at supply, rod side at tank
        assert force == pytest.approx(rig["p_supply"][-1] * A_A - 3e5 * A_B, rel=1e-3)
        # the rigid stop takes the cylinder force and the weight
        assert rig["F_stop" + side][-1] == pytest.approx(-(force + P.m_side * G), rel=1e-3)
    assert rig["p_supply"][-1] == pytest.approx(p_s, rel=2e-3)  # pump back at the setting


def test_no_load_speed_symmetric_cylinder_is_textbook_69_mm_s(make_rig: Callable[..., Rig]) -> None:
    # K·√(p_s/2)/A_A = 69.6 mm/s is a symmetric cylinder's no-load speed: a thin rod, no
    # gravity, friction or counterbalance valve
    rig = make_rig(
        {
            "d_rod": 0.01,
            "g": 0.0,
            "F_c": 0.0,
            "b_visc": 0.0,
            "cbv_enable": False,
            "F_b": 0.0,
            "y1_start": 0.02,
            "y2_start": 0.02,
        },
    )
    rig.segment(1.0, 1.0)
    t, v, ps = rig.time_s, rig["v1"], rig["p_supply"]
    window = (t > 0.5) & (t < 0.9)
    v_meas = float(v[window].mean())
    assert v_meas == pytest.approx(0.069, rel=0.02)
    a_a = math.pi * 0.2**2 / 4
    a_b = a_a - math.pi * 0.01**2 / 4
    exact = 6.75e-7 * math.sqrt((ps[window].mean() * a_a - 3e5 * a_b) / (a_a**3 + a_b**3))
    assert v_meas == pytest.approx(exact, rel=2e-3)


@pytest.mark.parametrize("opening", [1.0, -1.0])
def test_no_load_speed_differential_cylinder(make_rig: Callable[..., Rig], opening: float) -> None:
    start = 0.02 if opening > 0 else 0.23
    rig = make_rig({"F_b": 0.0, "y1_start": start, "y2_start": start})
    rig.segment(1.0, opening)
    t, v, ps = rig.time_s, rig["v1"], rig["p_supply"]
    window = (t > 0.6) & (t < 0.9)
    v_meas = float(v[window].mean())
    exact = hyd.steady_speed(opening, p_supply_Pa=float(ps[window].mean()))
    assert v_meas == pytest.approx(exact, rel=5e-3)
    # ≈ 90 mm/s down (gravity helps, small rod-side drop), ≈ 62 mm/s up
    assert abs(v_meas) == pytest.approx(0.090 if opening > 0 else 0.0624, rel=0.03)


# ====================================================================== supply


def test_supply_within_10_percent_during_fast_stroke(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig({"F_b": 0.0, "y1_start": 0.02, "y2_start": 0.02})
    rig.segment(1.9, 1.0)  # full speed down 170 mm: 5.8 L/s against a 5 L/s pump
    assert rig["y1"][-1] > 0.18
    rig.segment(2.6, -1.0)  # and back up
    assert rig["y1"][-1] < 0.05
    ps, v_acc, q = rig["p_supply"], rig["V_acc"], rig["Q_pump"]
    assert 0.9 * 210e5 <= ps.min() and ps.max() <= 1.1 * 210e5
    assert ps.min() < 200e5  # the stroke really loaded the supply...
    assert v_acc.min() < v_acc[0] - 1e-3  # ... the accumulator gave more than 1 L
    assert q.max() == pytest.approx(5e-3, rel=1e-3)  # at full pump displacement
    assert ps[-1] > 205e5  # and recovers


@pytest.mark.parametrize("cbv", [True, False])
def test_lost_supply_counterbalance_valve_holds(make_rig: Callable[..., Rig], cbv: bool) -> None:
    rig = make_rig({"y1_start": 0.1, "y2_start": 0.1, "F_b": 0.0, "cbv_enable": cbv})
    rig.segment(0.1, 0.0)
    # pump off, accumulator dumped, and the valves left open downwards (worst case)
    rig.segment(3.2, 1.0, pump=False, dump=True)
    t, y, ps = rig.time_s, rig["y1"], rig["p_supply"]
    lost = np.flatnonzero(ps < 10e5)
    assert lost.size and t[lost[0]] < 1.0  # the supply is gone within 0.9 s
    # from 0.3 s after the loss (the ram has stopped) over 2 s
    i0, i1 = np.searchsorted(t, t[lost[0]] + 0.3), np.searchsorted(t, t[lost[0]] + 2.3)
    drift = y[i1] - y[i0]
    if cbv:
        # stopped where the supply went (the B-side pressure spike rebounds it a little)...
        assert np.max(np.abs(y[lost[0] :] - y[lost[0]])) < 1e-3
        # ... and held: the rod side is sealed, only cross-piston leakage C_i·Δp lets it
        # creep at C_i (pB - pA)/A_B ≈ 0.1 mm/s
        assert 0.0 < drift < 0.5e-3
        creep = P.C_i * (rig["pB1"][i1] - rig["pA1"][i1]) / A_B * 2.0
        assert drift == pytest.approx(creep, rel=0.1)
        assert rig["cbv_open1"][i0] == 0.0 and rig["cbv_open2"][i1] == 0.0
    else:
        assert drift > 10e-3  # the ram falls


# ====================================================================== sheet


def test_bending_force_follows_the_law_and_springs_back(make_rig: Callable[..., Rig]) -> None:
    top = 0.2
    rig = make_rig({"y1_start": 0.195, "y2_start": 0.195, "sheet_top": top})
    rig.segment(0.25, 1.0, step_ticks=1)
    rig.segment(0.10, -1.0, step_ticks=1)
    delta, force = rig["y1"] - top, rig["F_bend1"]
    law = 250e3 * (1 - np.exp(-delta / 0.5e-3)) * (1 + 0.1 * delta / 6e-3)
    d_max = np.maximum.accumulate(np.maximum(delta, 0.0))
    loading = (delta > 0) & (delta >= d_max)
    assert loading.sum() > 1000 and d_max[-1] > 5e-3  # pressed several mm
    assert_allclose(force[loading], law[loading], rtol=1e-9)
    # unloading: elastic with k_sheet_unload from the deepest point, then free
    unload = (delta < d_max) & (delta > 0)
    peak = 250e3 * (1 - np.exp(-d_max / 0.5e-3)) * (1 + 0.1 * d_max / 6e-3)
    expected = np.maximum(peak - 1e9 * (d_max - delta), 0.0)
    assert_allclose(force[unload], expected[unload], atol=1.0)
    assert force[-1] == 0.0 and delta[-1] > 0  # lifted off the bent sheet


# ====================================================================== solver


def _solver_experiment(make_rig: Callable[..., Rig], max_substep: float) -> Rig:
    """Bend to the bottom stop (impact, stall), reverse, and lose the supply."""
    rig = make_rig(
        {"y1_start": 0.21, "y2_start": 0.21, "sheet_top": 0.215, "max_substep": max_substep},
    )
    rig.segment(0.75, 1.0, 0.95)
    rig.segment(0.20, -1.0)
    # supply falling but the accumulator not yet empty (test_matches_stiff_reference has
    # the collapse of the emptied line)
    rig.segment(0.25, 0.3, pump=False, dump=True)
    return rig


def test_substep_convergence(make_rig: Callable[..., Rig]) -> None:
    # the chosen h = 62.5 µs (2 RK4 sub-steps per tick) against h/2 and h/4
    h = load_table(FMUS_DIR / "pressbrake" / "variables.toml").by_name()["max_substep"].start
    assert h == 62.5e-6
    runs = [_solver_experiment(make_rig, h / d) for d in (1, 2, 4)]
    assert runs[0]["F_stop1"].min() < -200e3 and runs[0]["F_bend1"].max() > 300e3
    tol = {
        "y1": 1e-7,
        "y2": 1e-7,
        "tilt": 1e-7,
        "pA1": 2e3,
        "pB1": 2e3,
        "pA2": 2e3,
        "pB2": 2e3,
        "p_supply": 2e3,
        "v1": 5e-4,
    }  # m, rad, Pa, m/s
    for name, limit in tol.items():
        d_h = np.max(np.abs(runs[0][name] - runs[2][name]))
        d_h2 = np.max(np.abs(runs[1][name] - runs[2][name]))
        assert d_h <= limit, f"{name}: h vs h/4 differ by {d_h:.3g}"
        assert d_h2 <= d_h + 1e-12 * limit, f"{name}: no convergence ({d_h2:.3g} > {d_h:.3g})"


def test_matches_stiff_reference(make_rig: Callable[..., Rig]) -> None:
    # fmus/pressbrake/reference/make_reference.py: NumPy twin, Radau IIA, rtol 1e-10
    data = np.genfromtxt(REFERENCE / "lost_supply_bend.csv", delimiter=",", names=True)
    rig = make_rig({"y1_start": 0.19, "y2_start": 0.19, "sheet_top": 0.20})
    rig.segment(0.25, 1.0, 0.9)
    rig.segment(0.15, -1.0)
    rig.segment(0.60, 0.5, pump=False, dump=True)
    assert_allclose(rig.time_s, data["t_s"], atol=1e-12)
    # the accumulator empties at 0.76 s and the supply line collapses at 4e9 Pa/s: there a
    # 10 µs shift is 0.4 bar, hence the looser supply bound overall
    calm = data["t_s"] < 0.75
    tol = {
        "y1": 1e-6,
        "y2": 1e-6,
        "v1": 1e-3,
        "v2": 1e-3,
        "tilt": 1e-6,
        "pA1": 2e4,
        "pB1": 2e4,
        "pA2": 2e4,
        "pB2": 2e4,
        "p_supply": 2e5,
        "xv1": 1e-6,
        "F_bend1": 500.0,
        "F_bend2": 500.0,
    }
    for name, limit in tol.items():
        err = np.abs(rig[name] - data[name])
        assert err.max() <= limit, f"{name}: {err.max():.3g} > {limit}"
        assert err[calm].max() <= limit / 10, f"{name} before 0.75 s: {err[calm].max():.3g}"
    assert data["p_supply"][-1] < 5e5 and data["cbv_open1"][-1] == 0.0  # lost and held


def test_one_ms_step_equals_eight_ticks(make_rig: Callable[..., Rig]) -> None:
    start = {"y1_start": 0.19, "y2_start": 0.19}
    a, b = make_rig(start), make_rig(start)
    a.segment(0.05, 1.0, 0.8, step_ticks=8)
    b.segment(0.05, 1.0, 0.8, step_ticks=1)
    assert np.array_equal(np.array(a.rows)[-1], np.array(b.rows)[-1])


# ====================================================================== bad input


@pytest.mark.parametrize(
    ("parameters", "message"),
    [
        ({"beta": -1e9}, r"beta = -1e\+09 must be > 0"),
        ({"d_rod": 0.25}, r"d_rod = 0.25 must be smaller than d_bore"),
        ({"y1_start": 0.3}, r"y1_start = 0.3 m must lie within the stroke"),
        ({"y2_start": 0.2}, r"y2_start - y1_start = 0.2 m exceeds the tilt stop"),
        ({"acc_p0": 250e5}, r"acc_p0 = 2.5e\+07 Pa must be below the supply setting"),
        ({"m_side": 1e6}, r"m_side = 1e\+06 kg needs a rod-side holding pressure"),
        ({"k_sheet_unload": 1e8}, r"k_sheet_unload = 1e\+08 N/m must be >="),
        ({"V0_A": 1e-5, "max_substep": 125e-6}, r"a chamber .* too stiff .* lower max_substep"),
    ],
)
def test_bad_parameter_named_at_exit_initialization(
    fmu_path: Path, parameters: dict[str, float], message: str
) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.set_parameters(parameters)
        fmu.enter_initialization()
        with pytest.raises(FmuCallError, match=r"fmi2ExitInitializationMode.*" + message):
            fmu.exit_initialization()


def test_nan_input_is_refused_naming_it(fmu_path: Path) -> None:
    fmu = FmuSlave(fmu_path)
    fmu.initialize()
    with pytest.raises(FmuCallError, match=r"u1 = nan is not finite") as info:
        fmu.set("u1", float("nan"))
    assert isinstance(info.value, CosimError) and isinstance(info.value, RuntimeError)
    with pytest.raises(FmuCallError, match="failed earlier"):
        fmu.do_step(TICK_NS)
    fmu.close()
    with FmuSlave(fmu_path) as again:  # a fresh instance steps normally
        again.initialize()
        again.do_step(TICK_NS)
        assert again.get("p_supply") == pytest.approx(210e5, rel=1e-3)
        with pytest.raises(FmuCallError, match=r"F_ext2 = -inf is not finite"):
            again.set("F_ext2", float("-inf"))
