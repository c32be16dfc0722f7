"""The linear rack-and-pinion model (cosim.analysis.rackpinion_model): docs/physics.md §2 poles,
the paper's Table 2 trend from the tool-tip compliance, static gains, and the model against
a closed-loop FMU run."""

from __future__ import annotations

import itertools
import math
import tomllib
from pathlib import Path

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

from cosim.analysis import rackpinion_model as rm
from cosim.analysis.modal import Mode
from cosim.errors import AnalysisError, CosimError
from cosim.firmware_channels import FmuFirmwareChannel
from cosim.fmu import FmuSlave
from drivers.firmware import PlantSignalNames
from drivers.firmware_api import FirmwareGains, FirmwareMode
from fmus.build import FMUS_DIR, ensure_fmu
from fmus.variables import load_table

REF = tomllib.loads((FMUS_DIR / "rackpinion" / "reference" / "modes.toml").read_text())
TOL = REF["tolerance"]
KPS = (0.5, 1.0, 2.5, 5.0)
TICK_S = 125e-6


def _mode35(modes: list[Mode]) -> Mode:
    (m,) = [m for m in modes if 33.5 < m.f_Hz < 38.0]
    return m


def _mode32(modes: list[Mode]) -> Mode:
    (m,) = [m for m in modes if 30.0 < m.f_Hz < 33.5]
    return m


# ====================================================================== continuous poles


def test_continuous_closed_loop_poles_are_physics_md() -> None:
    """The 35 Hz closed-loop pole pair of the continuous loop (Ti 10 ms, Kv 1, preload PI
    0.1 / 50 ms) is docs/physics.md's 35.66/3.20 -> 35.75/2.92 -> 35.81/2.72 -> 35.82/2.66, and
    the 32 Hz mode stays at 32.00 Hz, 3.0 %. This pins the plant (2 % mesh damping of the
    motor's equivalent mass, the floating-frame ram) and the corrected controller."""
    ref = REF["continuous"]
    assert tuple(ref["Kp_Nms_per_rad"]) == KPS
    for kp, f, z in zip(KPS, ref["f_Hz"], ref["zeta_percent"], strict=True):
        modes = rm.closed_loop_modes(c=rm.ControllerSettings(Kp=kp, sampled=False))
        m35, m32 = _mode35(modes), _mode32(modes)
        assert m35.f_Hz == pytest.approx(f, abs=TOL["continuous_f_Hz"]), kp
        assert 100 * m35.zeta == pytest.approx(z, abs=TOL["continuous_zeta_pp"]), kp
        assert m32.f_Hz == pytest.approx(ref["f_32_Hz"], abs=0.005)
        assert 100 * m32.zeta == pytest.approx(ref["zeta_32_percent"], abs=0.005)


def test_static_gains_of_the_closed_loop() -> None:
    """M_T -> τ1 = +1, τ2 = −1 (opposite static torques, no net force); the scale follows
    x_set; a static tool force F is held by both motors with −r·F/2 each."""
    sys = rm.closed_loop_ss()
    dc = ct.dcgain(sys)
    out = {name: i for i, name in enumerate(sys.output_labels)}
    inp = {name: i for i, name in enumerate(sys.input_labels)}
    assert dc[out["torque1"], inp["M_T"]] == pytest.approx(1.0, abs=1e-9)
    assert dc[out["torque2"], inp["M_T"]] == pytest.approx(-1.0, abs=1e-9)
    assert dc[out["x_scale"], inp["M_T"]] == pytest.approx(0.0, abs=1e-12)
    assert dc[out["x_scale"], inp["x_set"]] == pytest.approx(1.0, abs=1e-9)
    r = 0.002
    assert dc[out["torque1"], inp["F_tool"]] == pytest.approx(-r / 2, rel=1e-6)
    assert dc[out["torque2"], inp["F_tool"]] == pytest.approx(-r / 2, rel=1e-6)
    # the closed loop is stable for all four gains of Table 2
    for kp in KPS:
        assert np.all(ct.poles(rm.closed_loop_ss(c=rm.ControllerSettings(Kp=kp))).real < 0)


def test_lft_of_the_continuous_controller_equals_the_state_space() -> None:
    f = np.linspace(20.0, 120.0, 41)
    for kp in (0.5, 5.0):
        c = rm.ControllerSettings(Kp=kp, sampled=False)
        frf = rm.closed_loop_frf(c=c, f_Hz=f)
        sys = rm.closed_loop_ss(c=c)
        H = sys(2j * np.pi * f)  # (n_out, n_in, n_f)
        for name in ("x_tool", "x_scale", "torque1", "torque2", "omega_m1"):
            want = H[sys.output_labels.index(name), 0]
            assert_allclose(frf.output(name).H, want, rtol=1e-9, atol=1e-14 * np.abs(want).max())


# ====================================================================== Table 2


@pytest.fixture(scope="module")
def table2() -> dict[float, list[Mode]]:
    """Modal fit (fit_modes, 2 modes + residuals, 25–100 Hz) of the tool-tip compliance of
    the sampled model: Tustin PIs at 8 kHz, P loop at 1 kHz with a one-cycle delay, Ti 10 ms,
    Kv 1 (m/min)/mm, M_T 10 %."""
    out = {}
    for kp in KPS:
        c = rm.ControllerSettings(Kp=kp, Ti_s=0.010, Kv=rm.kv_from_m_per_min_per_mm(1.0),
                                  tension_torque_Nm=7.0)  # fmt: skip
        out[kp] = rm.tool_tip_modes(c=c)
    return out


def test_table2_damping_falls_with_kp(table2: dict[float, list[Mode]]) -> None:
    zetas = [100 * _mode35(table2[kp]).zeta for kp in KPS]
    assert all(a > b for a, b in itertools.pairwise(zetas))  # monotonically falling
    for z, want in zip(zetas, REF["table2"]["zeta_percent"], strict=True):
        assert z == pytest.approx(want, abs=TOL["table2_zeta_pp"])


def test_table2_frequency_and_modal_stiffness(table2: dict[float, list[Mode]]) -> None:
    for kp in KPS:
        m = _mode35(table2[kp])
        assert m.modal_stiffness_N_per_m is not None and m.modal_mass_kg is not None
        assert m.f_Hz == pytest.approx(TOL["table2_f_ref_Hz"], rel=TOL["table2_f_rel"]), kp
        k_um = m.modal_stiffness_N_per_m / 1e6
        assert TOL["modal_stiffness_lo_N_per_um"] <= k_um <= TOL["modal_stiffness_hi_N_per_um"]
        # modal mass consistent with k = ω²·m, and of the paper's order (479–492 kg)
        assert m.modal_mass_kg == pytest.approx(m.modal_stiffness_N_per_m / m.wn_rad_s**2)
        assert 430.0 < m.modal_mass_kg < 540.0


def test_the_32_Hz_mode_stays(table2: dict[float, list[Mode]]) -> None:
    for kp in KPS:
        m = _mode32(table2[kp])
        assert m.f_Hz == pytest.approx(32.0, abs=TOL["f_32_Hz"])
        assert 100 * m.zeta == pytest.approx(3.0, abs=0.3)


def test_ti_and_kv_change_the_mode_much_less_than_kp() -> None:
    """Paper figs. 12–13: at Kp 2.5, Ti 5–50 ms and Kv 0.5–2 (m/min)/mm move f and ζ of the
    35 Hz mode by less than a third of what Kp 0.5 -> 5 does."""
    def mode(**kw: float) -> Mode:
        return _mode35(rm.tool_tip_modes(c=rm.ControllerSettings(**kw)))  # type: ignore[arg-type]

    kp = [mode(Kp=k) for k in (0.5, 5.0)]
    ti = [mode(Kp=2.5, Ti_s=t) for t in (0.005, 0.01, 0.02, 0.05)]
    kv = [mode(Kp=2.5, Kv=rm.kv_from_m_per_min_per_mm(k)) for k in (0.5, 1.0, 2.0)]
    dz_kp = abs(kp[0].zeta - kp[1].zeta)
    df_kp = abs(kp[0].f_Hz - kp[1].f_Hz)
    assert dz_kp > 0.004 and df_kp > 0.1  # Kp matters: ~0.5 pp and ~0.17 Hz
    for group in (ti, kv):
        assert np.ptp([m.zeta for m in group]) < dz_kp / 3
        assert np.ptp([m.f_Hz for m in group]) < df_kp / 3


def test_sampling_shifts_the_mode_only_slightly() -> None:
    """Tustin PIs, holds and the 1 kHz loop vs continuous control: < 0.05 pp and 0.05 Hz."""
    for kp in (0.5, 5.0):
        a = _mode35(rm.tool_tip_modes(c=rm.ControllerSettings(Kp=kp)))
        b = _mode35(rm.tool_tip_modes(c=rm.ControllerSettings(Kp=kp, sampled=False)))
        assert abs(a.zeta - b.zeta) < 5e-4 and abs(a.f_Hz - b.f_Hz) < 0.05


# ====================================================================== model vs FMU


def _fmu_compliance(fmu_path: Path, kp: float, lines_Hz: np.ndarray) -> np.ndarray:
    """Tool-tip compliance of the FMU in closed loop (fast path, both drives CSV, the slave
    following, preload 10 %), with the CNC's P loop (Kv 1 (m/min)/mm) on the scale at 1 kHz
    using the value latched one cycle earlier (docs/architecture.md "One bus cycle"). Periodic
    multisine force at the tool tip per tick (F_exc), 0.5 s period, 6 periods; the last one
    analysed. Returns X_tool/F at the lines, x sampled at the end of each tick."""
    n_per, period, r, kv = 6, 4000, 0.002, 1000.0 / 60.0
    k = np.arange(period)
    ph = np.random.default_rng(0).uniform(0, 2 * np.pi, lines_Hz.size)
    force = (40.0 / np.sqrt(lines_Hz.size)
             * np.sin(2 * np.pi * lines_Hz[:, None] * k * TICK_S + ph[:, None])).sum(0)
    g = FirmwareGains(Kp=kp, Ki=kp / 0.010, Ka=1.0, Kt=1.0, torque_limit_Nm=210.0,
                      feedback_scale=1.0, encoder_counts=1 << 22)  # fmt: skip
    x_tool = []
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({"fw1_enable": True, "fw2_enable": True})
        chans = []
        for i in (1, 2):
            sig = PlantSignalNames(theta_m=f"theta_m{i}", omega_m=f"omega_m{i}",
                                   x_load="x_carriage", v_load="v_carriage",
                                   a_load="a_carriage", x_scale="x_scale")  # fmt: skip
            ch = FmuFirmwareChannel(fmu, f"fw{i}_", signals=sig, torque_output=f"torque{i}")
            ch.set_gains(g)
            chans.append(ch)
        fmu.set("pl_M_T", 7.0)
        exc = fmu.real_port([f"F_exc_{j + 1}" for j in range(8)])
        trace = fmu.real_port([f"tr_x_tool_{j + 1}" for j in range(8)])
        x_latched = x_now = 0.0
        for c in range(n_per * period // 8):
            chans[0].set_command(FirmwareMode.CSV, velocity_target=kv * (0.0 - x_latched) / r)
            chans[1].set_command(FirmwareMode.CSV)
            exc.values[:] = force[(8 * c + np.arange(8)) % period]
            fmu.set_port(exc)
            for ch in chans:
                ch.write_inputs()
            fmu.do_step(1_000_000)
            for ch in chans:
                ch.read_outputs()
            x_latched, x_now = x_now, chans[0].actual.x_scale_m
            if c >= (n_per - 1) * period // 8:
                x_tool.append(fmu.get_port(trace).copy())
    bins = np.round(lines_Hz * period * TICK_S).astype(int)
    return np.fft.rfft(np.concatenate(x_tool))[bins] / np.fft.rfft(force)[bins]


@pytest.mark.parametrize("kp", [0.5, 5.0])
def test_model_matches_the_closed_loop_fmu(kp: float) -> None:
    """The LFT model with Tustin controllers and holds is the FMU's closed loop: within
    1e-3 of the peak compliance over 24–100 Hz (measured 2–3e-4). The FMU's force is held
    over each tick and x_tool read at the tick's end, which multiplies the continuous-input
    compliance by e^{jωT}·H_zoh(jω) (a half-tick advance: 1.4 % at 100 Hz if ignored)."""
    lines = np.arange(24.0, 101.0, 2.0)
    got = _fmu_compliance(ensure_fmu("rackpinion"), kp, lines)
    w = 2 * np.pi * lines
    timing = np.exp(1j * w * TICK_S) * (1 - np.exp(-1j * w * TICK_S)) / (1j * w * TICK_S)
    want = rm.tool_tip_compliance(c=rm.ControllerSettings(Kp=kp), f_Hz=lines).H * timing
    peak = np.abs(want).max()
    assert peak > 5e-8  # the 35 Hz resonance: ~1e-7 m/N
    assert_allclose(got, want, rtol=0, atol=1e-3 * peak)


# ====================================================================== plant and errors


def test_plant_modes_and_fmu_parameter_names() -> None:
    p = rm.RackPinionParameters()
    poles = ct.poles(rm.plant_ss(p))
    # one rigid-body pole at 0 (position), one real pole −b/m_total (guideway damping)
    m_total = 6400.0 + 448.0 + 2 * 0.0025 / 0.002**2
    assert np.sum(np.abs(poles) < 1e-6) == 1
    real = poles[(np.abs(poles.imag) < 1e-9) & (np.abs(poles) > 1e-6)]
    assert real.size == 1 and real[0].real == pytest.approx(-1e5 / m_total, rel=1e-3)
    # the 32 Hz row is uncoupled from the carriage: an exact pole pair
    assert np.min(np.abs(np.abs(poles) - 2 * np.pi * 32.0)) < 1e-6
    names = p.fmu_parameters()
    assert names["n_modes"] == 2 and names["mode1_phi_carriage"] == 1.0
    assert names["mode2_phi_carriage"] == 0.0 and names["k_mesh2"] == 28.5e6
    assert rm.kv_from_m_per_min_per_mm(1.0) == pytest.approx(16.6667, rel=1e-4)
    assert math.isclose(p.c_mesh1, 2 * 0.02 * math.sqrt(30e6 * 625.0))


def test_backlash_needs_a_tension_torque() -> None:
    p = rm.RackPinionParameters(backlash1=20e-6, backlash2=20e-6)
    with pytest.raises(AnalysisError, match=r"tension torque 0.0 N m") as info:
        rm.closed_loop_frf(p, rm.ControllerSettings(tension_torque_Nm=0.0))
    assert isinstance(info.value, CosimError) and isinstance(info.value, ValueError)
    # preloaded, the pinions stay engaged and the linear model holds
    frf = rm.closed_loop_frf(p, rm.ControllerSettings(tension_torque_Nm=7.0), [35.0])
    assert np.isfinite(frf.H).all()


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: rm.RackPinionParameters(m_carriage=-1.0), "m_carriage = -1.0 must be > 0"),
        (lambda: rm.RackPinionParameters(zeta_mesh=float("nan")), "zeta_mesh = nan"),
        (lambda: rm.RackPinionParameters(modes=(rm.ModeRow(-1.0, 1e7, 0.02),)), "mode 1"),
        (lambda: rm.RackPinionParameters(modes=rm.DEFAULT_MODES * 5), "the table holds 8"),
        (lambda: rm.ControllerSettings(Ti_s=0.0), "Ti_s = 0.0 must be > 0"),
        (lambda: rm.ControllerSettings(Kp=-1.0), "Kp = -1.0"),
        (lambda: rm.ControllerSettings(position_delay_cycles=-1), "position_delay_cycles"),
        (lambda: rm.closed_loop_frf(f_Hz=[0.0, 10.0]), "frequencies > 0 Hz"),
    ],
)
def test_bad_model_inputs_are_named(make: object, message: str) -> None:
    with pytest.raises(AnalysisError, match=message):
        make()  # type: ignore[operator]


# ====================================================================== from the plant's values


def _table_parameters() -> dict[str, float | int | bool]:
    """Every parameter of the rack-and-pinion FMU's variable table at its start value."""
    table = load_table(FMUS_DIR / "rackpinion" / "variables.toml")
    return {v.name: v.start for v in table.variables if v.causality == "parameter"}


def _is_mode_column(name: str) -> bool:
    head, _, field = name.partition("_")
    return (head.startswith("mode") and head[4:].isdigit()
            and 1 <= int(head[4:]) <= rm.MAX_MODES and field in rm.MODE_FIELDS)  # fmt: skip


def test_every_parameter_of_the_variable_table_is_accounted_for() -> None:
    """Each parameter of fmus/rackpinion/variables.toml is used by the model (a scalar or a
    modal-table column), checked as nonlinear, without effect on the linear dynamics, or a
    controller parameter; the lists name no parameter the table does not have. At the
    start values the model is docs/physics.md's and nothing is reported."""
    values = _table_parameters()
    groups = [set(rm.MODELLED_PARAMETERS), set(rm.NONLINEAR_PARAMETERS),
              set(rm.IRRELEVANT_PARAMETERS)]  # fmt: skip
    assert sum(len(g) for g in groups) == len(set().union(*groups))  # disjoint
    for name in values:
        known = (any(name in g for g in groups) or _is_mode_column(name)
                 or name.startswith(rm.CONTROLLER_PARAMETER_PREFIXES))  # fmt: skip
        assert known, f"{name}: neither modelled, nonlinear, irrelevant nor a controller's"
    assert set().union(*groups) <= set(values)
    assert sum(_is_mode_column(n) for n in values) == rm.MAX_MODES * len(rm.MODE_FIELDS)
    p, unmodelled = rm.rackpinion_parameters_from_plant(values)
    assert unmodelled == []
    assert p == rm.RackPinionParameters()


def test_a_mode_table_override_moves_the_tool_tip_mode() -> None:
    """mode1_k and mode1_zeta reach the model: the ram row changes, the 35.7 Hz tool-tip
    mode moves up by about sqrt(1.2) (39.1 Hz) and is the mode of the same table built by
    hand; the rows beyond n_modes are ignored, as the FMU ignores them."""
    k1 = 1.2 * rm.DEFAULT_MODES[0].k
    values = {**_table_parameters(), "mode1_k": k1, "mode1_zeta": 0.03, "mode5_k": 1.0}
    p, unmodelled = rm.rackpinion_parameters_from_plant(values)
    assert unmodelled == []
    ram = rm.ModeRow(448.0, k1, 0.03, 1.0, 1.0)
    assert p.modes == (ram, rm.DEFAULT_MODES[1])

    def ram_mode(modes: list[Mode]) -> Mode:
        (m,) = [m for m in modes if 33.5 < m.f_Hz < 45.0]
        return m

    before = ram_mode(rm.tool_tip_modes())
    after = ram_mode(rm.tool_tip_modes(p))
    assert after.f_Hz / before.f_Hz == pytest.approx(math.sqrt(1.2), rel=2e-3)
    # the fit of the model's FRF is the closed-loop eigenvalue (39.154 Hz) within 0.05 %
    (eig,) = [m for m in rm.closed_loop_modes(p) if 33.5 < m.f_Hz < 45.0]
    assert eig.f_Hz == pytest.approx(39.15, abs=0.01)
    assert after.f_Hz == pytest.approx(eig.f_Hz, rel=5e-4)
    assert after.zeta > before.zeta
    by_hand = ram_mode(rm.tool_tip_modes(rm.RackPinionParameters(modes=(ram, rm.DEFAULT_MODES[1]))))
    assert after.f_Hz == by_hand.f_Hz and after.zeta == by_hand.zeta
    # n_modes selects the rows in use
    p1, _ = rm.rackpinion_parameters_from_plant({**values, "n_modes": 1})
    assert p1.modes == (ram,)
    p3, _ = rm.rackpinion_parameters_from_plant({**values, "n_modes": 3, "mode3_phi_tip": 0.5})
    assert p3.modes[2] == rm.ModeRow(1000.0, 1e7, 0.02, 0.5, 0.0)


def test_backlash_and_unknown_parameters_are_reported() -> None:
    values = {**_table_parameters(), "backlash1": 2e-5, "k_rack_new": 5.0}
    p, unmodelled = rm.rackpinion_parameters_from_plant(values)
    assert p.backlash1 == 2e-5  # kept: closed_loop_frf checks the operating point with it
    assert len(unmodelled) == 2
    assert unmodelled[0].startswith("backlash1 = 2e-05 m (dead zone of pinion 1: nonlinear")
    assert unmodelled[1].startswith("k_rack_new = 5 ") and "not modelled" in unmodelled[1]
    del values["k_mesh2"]
    with pytest.raises(AnalysisError, match="k_mesh2"):
        rm.rackpinion_parameters_from_plant(values)
    with pytest.raises(AnalysisError, match="n_modes = 9"):
        rm.rackpinion_parameters_from_plant({**_table_parameters(), "n_modes": 9})
