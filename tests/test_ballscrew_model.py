"""Analytic ballscrew model (cosim.analysis.ballscrew_model) against docs/physics.md §1.

The continuous values must equal the printed digits of docs/physics.md §1. The discrete loops
are checked against an independent per-tick simulation of the firmware algorithm of
``fmus/common/drive_firmware.c`` (RK4 plant, backward-difference encoder velocity, Tustin PI).
"""

from __future__ import annotations

import json
from dataclasses import replace

import control as ct
import numpy as np
import pytest

from cosim.analysis.ballscrew_model import (
    CONTROLLER_PARAMETER_PREFIXES,
    IRRELEVANT_PARAMETERS,
    MODELLED_PARAMETERS,
    NONLINEAR_PARAMETERS,
    BallscrewParameters,
    analytic_summary,
    ballscrew_parameters_from_plant,
    closed_loop_poles,
    motor_tf,
    open_loop_discrete_ss,
    open_loop_ss,
    peak_attenuation_dB,
    table_tf,
    velocity_loop_discrete_ss,
    velocity_loop_ss,
)
from cosim.analysis.frf import frf_from_model
from cosim.analysis.modal import fit_dominant_mode, modes_from_roots
from cosim.errors import AnalysisError
from cosim.fmu import FmuSlave
from fmus.build import FMUS_DIR, ensure_fmu
from fmus.variables import load_table

P = BallscrewParameters()
TICK_S = 125e-6


def test_defaults_are_physics_md() -> None:
    assert (P.J_m, P.J_L, P.k, P.c, P.h_p) == (5.0853e-4, 2.6274e-4, 418.15, 0.0121, 0.020)
    assert (P.Ka, P.Kt, P.Kp, P.Ki, P.omega0) == (0.887, 0.72, 700.0, 500.0, 1553.6)
    # Loop coefficients printed in docs/physics.md: r_g·Ka·Kt·Kp = 1.4230, ·Ki = 1.0164.
    assert round(P.r_g * P.loop_gain * P.Kp, 4) == 1.4230
    assert round(P.r_g * P.loop_gain * P.Ki, 4) == 1.0164


def test_open_loop_modes_to_the_printed_digits() -> None:
    s = analytic_summary()["continuous"]["open_loop"]
    mm, ar = s["motor_mode"], s["table_antiresonance"]
    assert round(mm["wn_rad_s"], 1) == 1553.6
    assert round(100 * mm["zeta"], 3) == 2.248
    assert round(ar["wn_rad_s"], 1) == 1261.5
    assert round(100 * ar["zeta"], 2) == 1.83
    assert round(mm["f_Hz"], 1) == 247.3
    # Pole −34.92 ± j1553.2 (docs/physics.md).
    ev = np.linalg.eigvals(open_loop_ss().A)
    pole = ev[np.argmax(ev.imag)]
    assert (round(pole.real, 2), round(pole.imag, 1)) == (-34.92, 1553.2)
    assert np.min(np.abs(ev)) < 1e-9  # the rigid-body mode of G_m


def test_velocity_loop_poles_to_the_printed_digits() -> None:
    p = closed_loop_poles()
    assert p.size == 4  # no spurious rigid-body pole: the angle is not a state
    assert round(p[0].real, 1) == -2554.3 and p[0].imag == 0
    pair = p[np.abs(p.imag) > 1][0]
    assert (round(pair.real, 2), round(abs(pair.imag), 2)) == (-156.55, 1310.85)
    slow = p[np.argmin(np.abs(p))]
    assert round(slow.real, 4) == -0.7146 and slow.imag == 0
    vl = analytic_summary()["continuous"]["velocity_loop"]
    assert round(100 * vl["zeta"], 2) == 11.86
    assert vl["wn_rad_s"] == pytest.approx(1320.2, abs=0.05)


def test_active_damping_poles_and_peak_drop_to_the_printed_digits() -> None:
    p = closed_loop_poles(active_damping=True)
    real = np.sort(p[np.abs(p.imag) < 1e-9].real)
    assert round(real[0], 1) == -1372.5
    pair = p[p.imag > 1][0]
    assert (round(pair.real, 1), round(pair.imag, 1)) == (-788.9, 1619.0)
    ad = analytic_summary()["continuous"]["velocity_loop_active_damping"]
    assert round(100 * ad["zeta"], 1) == 43.8
    assert round(ad["wn_rad_s"]) == 1801
    assert round(ad["peak_attenuation_dB"], 2) == 11.57
    assert round(peak_attenuation_dB(), 2) == 11.57


def test_transfer_functions_match_the_state_space_model() -> None:
    f = np.array([5.0, 150.0, 200.78, 247.27, 600.0])
    ss = frf_from_model(open_loop_ss(), f)
    np.testing.assert_allclose(frf_from_model(motor_tf(), f).H, ss.output("omega_m").H,
                               rtol=1e-9)
    np.testing.assert_allclose(frf_from_model(table_tf(), f).H,
                               ss.output("omega_L").H / ss.output("omega_m").H, rtol=1e-9)
    # Integral action: unit DC gain of the closed loop, both outputs.
    for ad in (False, True):
        dc = frf_from_model(velocity_loop_ss(active_damping=ad), [1e-3]).H[0]
        np.testing.assert_allclose(dc, [1.0, 1.0], rtol=1e-4)


def _firmware_simulation(
    v_set: np.ndarray, p: BallscrewParameters, tick_s: float, acc_gain_s: float,
    substeps: int = 16,
) -> dict[str, np.ndarray]:
    """Per-tick firmware (steps 1–5 of ``fmus/common/drive_firmware.c``, without quantisation)
    on an RK4 plant.

    Written independently of the state-space code: full state [θm, θL, ωm, ωL].
    Returns values at each tick start (before that tick's torque is applied).
    """
    def deriv(x: np.ndarray, torque: float) -> np.ndarray:
        th_m, th_l, w_m, w_l = x
        t_spring = p.k * (th_m - th_l) + p.c * (w_m - w_l)
        return np.array([w_m, w_l, (torque - t_spring) / p.J_m, t_spring / p.J_L])

    x = np.zeros(4)
    th_prev = 0.0
    integ, e_prev = 0.0, 0.0
    h = tick_s / substeps
    out = {k: np.zeros(v_set.size) for k in ("v_motor", "v_table", "v_fb")}
    for k, vs in enumerate(v_set):
        v_fb = p.r_g * (x[0] - th_prev) / tick_s
        th_prev = x[0]
        out["v_motor"][k] = p.r_g * x[2]
        out["v_table"][k] = p.r_g * x[3]
        out["v_fb"][k] = v_fb
        a_table = p.r_g * deriv(x, 0.0)[3]  # table acceleration at tick start
        e = vs - (v_fb + acc_gain_s * a_table)
        integ += p.Ki * tick_s / 2.0 * (e + e_prev)
        e_prev = e
        torque = p.Ka * p.Kt * (p.Kp * e + integ)
        for _ in range(substeps):  # ZOH: torque held over the tick
            k1 = deriv(x, torque)
            k2 = deriv(x + h / 2 * k1, torque)
            k3 = deriv(x + h / 2 * k2, torque)
            k4 = deriv(x + h * k3, torque)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out


@pytest.mark.parametrize("active_damping", [False, True])
def test_discrete_loop_equals_per_tick_firmware_simulation(active_damping: bool) -> None:
    n = 480  # 60 ms: the step response rings down several times
    rng = np.random.default_rng(0)
    v_set = np.r_[np.zeros(8), np.full(200, 0.01), 0.01 + 0.002 * rng.standard_normal(n - 208)]
    sim = _firmware_simulation(v_set, P, TICK_S, 1.0 / P.omega0 if active_damping else 0.0)
    sysd = velocity_loop_discrete_ss(P, TICK_S, active_damping=active_damping)
    resp = ct.forced_response(sysd, U=v_set)
    for i, name in enumerate(sysd.output_labels):
        # RK4 with 16 sub-steps of 7.8 µs is accurate to ~1e-10 of the 1553 rad/s mode.
        np.testing.assert_allclose(resp.outputs[i], sim[name], rtol=0, atol=1e-9 * 0.01,
                                   err_msg=name)
    # The loop did move (guards against comparing two zero vectors).
    assert np.max(sim["v_table"]) > 0.01


def test_discrete_values_and_their_shift() -> None:
    s = analytic_summary(tick_s=TICK_S)
    d, c = s["discrete"], s["continuous"]
    # ZOH maps the open-loop poles exactly; the sampled zeros move up by ~0.05 %.
    assert d["open_loop"]["motor_mode"]["wn_rad_s"] == pytest.approx(
        c["open_loop"]["motor_mode"]["wn_rad_s"], rel=1e-9)
    assert d["open_loop"]["table_antiresonance"]["wn_rad_s"] == pytest.approx(1262.2, abs=0.1)
    # The expected discrete velocity loop: ≈ 1301 rad/s, ζ ≈ 13 %.
    assert d["velocity_loop"]["wn_rad_s"] == pytest.approx(1301.4, abs=0.1)
    assert 100 * d["velocity_loop"]["zeta"] == pytest.approx(13.12, abs=0.01)
    ad = d["velocity_loop_active_damping"]
    assert ad["wn_rad_s"] == pytest.approx(1737.4, abs=0.1)
    assert 100 * ad["zeta"] == pytest.approx(59.50, abs=0.01)
    assert ad["peak_attenuation_dB"] == pytest.approx(11.36, abs=0.01)
    # JSON-serialisable, nested as documented.
    again = json.loads(json.dumps(s))
    assert set(again["continuous"]) == {"open_loop", "velocity_loop",
                                        "velocity_loop_active_damping"}
    assert set(again["discrete"]["open_loop"]) == {"motor_mode", "table_antiresonance"}


@pytest.mark.parametrize("active_damping", [False, True])
def test_modal_fit_of_the_discrete_loop_frf_finds_the_expected_mode(active_damping: bool) -> None:
    # What `cosim run ballscrew` does with the measured loop: fit the encoder velocity over
    # the velocity setpoint, sampled at 8 kHz, and compare with the discrete prediction.
    sysd = velocity_loop_discrete_ss(P, TICK_S, active_damping=active_damping)
    frf = frf_from_model(sysd, np.arange(1.0, 4000.0)).output("v_fb")
    m = fit_dominant_mode(frf, (50.0, 600.0))
    key = "velocity_loop_active_damping" if active_damping else "velocity_loop"
    exp = analytic_summary(tick_s=TICK_S)["discrete"][key]
    assert m.wn_rad_s == pytest.approx(exp["wn_rad_s"], rel=0.003)
    assert m.zeta == pytest.approx(exp["zeta"], rel=0.03)


def test_discrete_loop_tends_to_the_continuous_loop() -> None:
    for ad in (False, True):
        cont = modes_from_roots(closed_loop_poles(active_damping=ad))
        fine = modes_from_roots(closed_loop_poles(active_damping=ad, tick_s=1e-7))
        dom_c = min(cont, key=lambda m: m.zeta)
        dom_f = min((m for m in fine if m.wn_rad_s < 1e4), key=lambda m: m.zeta)
        assert dom_f.wn_rad_s == pytest.approx(dom_c.wn_rad_s, rel=1e-3)
        assert dom_f.zeta == pytest.approx(dom_c.zeta, rel=1e-3)
    zd = modes_from_roots(
        np.log(np.asarray(ct.zeros(open_loop_discrete_ss(P, 1e-7)[0, 0]), dtype=complex)) / 1e-7
    )
    assert zd[0].wn_rad_s == pytest.approx(1261.55, abs=0.01)


@pytest.mark.parametrize(("Kp", "Ki"), [(700.0, 500.0), (300.0, 500.0), (1500.0, 5000.0)])
def test_poles_equal_the_characteristic_polynomial(Kp: float, Ki: float) -> None:
    # Independent route: G_m = N/(s·D), PI = (Kp s + Ki)/s, indirect feedback r_g·ω_m:
    # s²·D(s) + Ka·Kt·r_g·(Kp s + Ki)·N(s) = 0.
    p = replace(P, Kp=Kp, Ki=Ki)
    N = np.array([p.J_L, p.c, p.k])
    D = np.array([p.J_m * p.J_L, p.c * (p.J_m + p.J_L), p.k * (p.J_m + p.J_L)])
    char = np.polyadd(np.polymul([1.0, 0.0, 0.0], D),
                      p.loop_gain * p.r_g * np.polymul([Kp, Ki], N))
    expected = np.sort_complex(np.roots(char))
    got = np.sort_complex(closed_loop_poles(p))
    np.testing.assert_allclose(got, expected, rtol=1e-8)


@pytest.mark.parametrize(("field", "value"), [("J_m", -1.0), ("k", 0.0), ("c", -0.1),
                                              ("omega0", float("nan"))])
def test_bad_parameters_are_named(field: str, value: float) -> None:
    with pytest.raises(AnalysisError, match=field):
        BallscrewParameters(**{field: value})
    with pytest.raises(AnalysisError, match="tick_s"):
        velocity_loop_discrete_ss(P, 0.0)


# ====================================================================== from the plant's values

_GAINS = {"Ka": P.Ka, "Kt": P.Kt, "Kp": P.Kp, "Ki": P.Ki, "omega0": P.omega0}


def _table_parameters() -> dict[str, float | int | bool]:
    """Every parameter of the ballscrew FMU's variable table at its start value."""
    table = load_table(FMUS_DIR / "ballscrew" / "variables.toml")
    return {v.name: v.start for v in table.variables if v.causality == "parameter"}


def test_every_parameter_of_the_variable_table_is_accounted_for() -> None:
    """Each parameter of fmus/ballscrew/variables.toml is used by the model, checked as
    nonlinear, without effect on the linear dynamics, or a firmware parameter; the lists
    name no parameter the table does not have. At the start values the model is
    docs/physics.md's and nothing is reported."""
    values = _table_parameters()
    groups = [set(MODELLED_PARAMETERS), set(NONLINEAR_PARAMETERS), set(IRRELEVANT_PARAMETERS)]
    assert sum(len(g) for g in groups) == len(set().union(*groups))  # disjoint
    for name in values:
        known = any(name in g for g in groups) or name.startswith(CONTROLLER_PARAMETER_PREFIXES)
        assert known, f"{name}: neither modelled, nonlinear, irrelevant nor firmware"
    assert set().union(*groups) <= set(values)
    p, unmodelled = ballscrew_parameters_from_plant(values, **_GAINS)
    assert unmodelled == []
    assert p == P


def test_a_new_plant_parameter_is_reported_by_default() -> None:
    values = {**_table_parameters(), "k_guideway": 2.5e3}
    _, unmodelled = ballscrew_parameters_from_plant(values, **_GAINS)
    assert len(unmodelled) == 1
    assert unmodelled[0].startswith("k_guideway = 2500 ") and "not modelled" in unmodelled[0]


def test_coulomb_friction_is_reported_and_viscous_friction_modelled() -> None:
    values = {**_table_parameters(), "T_c_m": 0.05, "F_c_L": 3.0, "B_m": 2e-3, "b_L": 50.0}
    p, unmodelled = ballscrew_parameters_from_plant(values, **_GAINS)
    assert (p.B_m, p.b_L) == (2e-3, 50.0)
    assert len(unmodelled) == 2
    assert unmodelled[0].startswith("T_c_m = 0.05 N m (motor Coulomb friction")
    assert unmodelled[1].startswith("F_c_L = 3 N (table Coulomb friction")
    assert all("nonlinear, not modelled" in u for u in unmodelled)


def test_missing_or_bad_plant_values_are_named() -> None:
    values = _table_parameters()
    del values["J_L"]
    with pytest.raises(AnalysisError, match="J_L"):
        ballscrew_parameters_from_plant(values, **_GAINS)
    with pytest.raises(AnalysisError, match="stiffness_model = 2"):
        ballscrew_parameters_from_plant({**_table_parameters(), "stiffness_model": 2}, **_GAINS)
    with pytest.raises(AnalysisError, match="outside the screw"):
        ballscrew_parameters_from_plant({**_table_parameters(), "stiffness_model": 1},
                                        x_table_m=0.5, **_GAINS)  # fmt: skip


def test_friction_to_ground_in_the_model() -> None:
    """B_m and b_L (reflected b_L·r_g²) brake the rigid body: DC gain of ω_m/T_m is
    1/(B_m + b_L·r_g²), the transfer functions still equal the state space, and the
    anti-resonance zeros are those of J_L s² + (c + b_L·r_g²) s + k."""
    p = replace(P, B_m=2e-3, b_L=50.0)
    b = p.B_m + p.b_L * p.r_g**2
    assert motor_tf(p).dcgain() == pytest.approx(1.0 / b, rel=1e-12)
    f = np.array([0.5, 5.0, 150.0, 200.78, 247.27, 600.0])
    ss = frf_from_model(open_loop_ss(p), f)
    np.testing.assert_allclose(frf_from_model(motor_tf(p), f).H, ss.output("omega_m").H,
                               rtol=1e-9)
    np.testing.assert_allclose(frf_from_model(table_tf(p), f).H,
                               ss.output("omega_L").H / ss.output("omega_m").H, rtol=1e-9)
    ev = np.linalg.eigvals(open_loop_ss(p).A)
    rigid = ev[np.argmin(np.abs(ev))]
    assert rigid.imag == 0 and rigid.real == pytest.approx(-b / (p.J_m + p.J_L), rel=0.01)
    zeros = analytic_summary(p)["continuous"]["open_loop"]["table_antiresonance"]
    wn = np.sqrt(p.k / p.J_L)
    assert zeros["wn_rad_s"] == pytest.approx(wn, rel=1e-12)
    assert zeros["zeta"] == pytest.approx((p.c + p.b_L * p.r_g**2) / (2 * p.J_L * wn), rel=1e-9)


def test_model_from_the_fmus_values_is_the_fmus_linear_dynamics() -> None:
    """The model built from the values read back from the FMU (viscous friction on both
    sides, position-dependent stiffness) against the FMU in open loop: a torque multisine
    held over each tick, ZOH model vs RK4 FMU within 1e-5 of each signal's peak. This
    fixes the units and signs of B_m and b_L against model.c, and the stiffness formula
    (the stiffness entry is reported with the FMU's own k_eff)."""
    overrides = {"B_m": 2e-3, "b_L": 50.0, "stiffness_model": 1, "x_nut0": 0.41}
    n = 2400
    t = np.arange(n) * TICK_S
    lines = np.array([30.0, 110.0, 190.0, 247.0, 300.0, 480.0, 900.0])
    ph = np.random.default_rng(3).uniform(0, 2 * np.pi, lines.size)
    u = 0.015 * np.sin(2 * np.pi * lines[:, None] * t + ph[:, None]).sum(axis=0)
    with FmuSlave(ensure_fmu("ballscrew")) as fmu:
        fmu.initialize(parameters=overrides)
        values = {name: fmu.get(name) for name in _table_parameters()}
        k_eff = fmu.get("k_eff")
        pin, pout = fmu.real_port(["T_m"]), fmu.real_port(["omega_m", "v_table"])
        got = np.empty((n, 2))
        for k in range(n):
            pin.values[0] = u[k]
            fmu.set_port(pin)
            fmu.do_step(125_000)
            got[k] = fmu.get_port(pout)
    p, unmodelled = ballscrew_parameters_from_plant(values, **_GAINS)
    assert p.k == pytest.approx(k_eff, rel=1e-12)
    assert len(unmodelled) == 1 and unmodelled[0].startswith("stiffness_model = 1")
    assert f"k = {k_eff:.6g} N m/rad" in unmodelled[0]
    sysd = open_loop_discrete_ss(p, TICK_S)
    x = np.zeros(3)
    want = np.empty((n, 2))
    for k in range(n):
        x = sysd.A @ x + sysd.B[:, 0] * u[k]
        want[k] = sysd.C @ x
    want[:, 1] *= p.r_g  # omega_L -> v_table
    for j in range(2):
        peak = np.abs(want[:, j]).max()
        np.testing.assert_allclose(got[:, j], want[:, j], rtol=0, atol=1e-5 * peak)
    # the same run without the friction in the model misses by far more
    bare = open_loop_discrete_ss(replace(p, B_m=0.0, b_L=0.0), TICK_S)
    x = np.zeros(3)
    err = 0.0
    for k in range(n):
        x = bare.A @ x + bare.B[:, 0] * u[k]
        err = max(err, abs((bare.C @ x)[0] - got[k, 0]))
    assert err > 1e-2 * np.abs(got[:, 0]).max()
