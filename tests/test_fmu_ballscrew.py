"""The ballscrew FMU: FMI glue behaviour and the plant physics (docs/physics.md §1)."""

from __future__ import annotations

import itertools
import math
import re
import tomllib
import zipfile
from pathlib import Path

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

from cosim.errors import CosimError, FmuCallError
from cosim.fmu import FmuSlave
from fmus.build import FMUS_DIR, ensure_fmu

TICK_NS = 125_000
TICK_S = 125e-6
REFERENCE = FMUS_DIR / "ballscrew" / "reference"
# docs/physics.md §1 defaults
J_M, J_L, K_T, C, H_P = 5.0853e-4, 2.6274e-4, 418.15, 0.0121, 0.020
R_G = H_P / (2.0 * math.pi)


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return ensure_fmu("ballscrew")


def _run_torque(fmu: FmuSlave, torque: np.ndarray, names: list[str]) -> np.ndarray:
    """Apply one torque sample per tick (plant-only mode) and record ``names`` per tick."""
    pin = fmu.real_port(["T_m"])
    pout = fmu.real_port(names)
    out = np.empty((len(torque), len(names)))
    for k, u in enumerate(torque):
        pin.values[0] = u
        fmu.set_port(pin)
        fmu.do_step(TICK_NS)
        out[k] = fmu.get_port(pout)
    return out


# ====================================================================== glue


def test_do_step_before_initialization_is_refused(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        with pytest.raises(
            FmuCallError, match="fmi2DoStep.*must not be called in state 'instantiated'"
        ):
            fmu.do_step(TICK_NS)
        assert fmu.failed


def test_guid_mismatch_is_refused_at_instantiation(fmu_path: Path, tmp_path: Path) -> None:
    forged = tmp_path / "forged.fmu"
    with zipfile.ZipFile(fmu_path) as src, zipfile.ZipFile(forged, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = re.sub(
                    rb'guid="[^"]+"', b'guid="{00000000-0000-0000-0000-000000000000}"', data
                )
            dst.writestr(item, data)
    with pytest.raises(
        FmuCallError, match="GUID '{00000000-0000-0000-0000-000000000000}' does not"
    ):
        FmuSlave(forged)


def test_get_before_initialization_is_refused(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu, pytest.raises(FmuCallError, match="fmi2GetReal"):
        fmu.get("omega_m")


def test_step_not_a_whole_tick_is_refused(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        fmu.do_step(2 * TICK_NS)  # whole ticks are fine
        with pytest.raises(FmuCallError, match=r"100000 ns\) is not a whole number of ticks"):
            fmu.do_step(100_000)


def test_step_must_start_at_current_time(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        fmu._time_ns = 5 * TICK_NS  # the importer's clock disagrees with the FMU's
        with pytest.raises(FmuCallError, match="is not the FMU's current time"):
            fmu.do_step(TICK_NS)


def test_nan_input_is_refused_and_instance_survives(fmu_path: Path) -> None:
    fmu = FmuSlave(fmu_path)
    fmu.initialize()
    with pytest.raises(FmuCallError, match=r"T_m = nan is not finite") as info:
        fmu.set("T_m", float("nan"))
    assert isinstance(info.value, CosimError) and isinstance(info.value, RuntimeError)
    # only close is allowed now, and it works
    with pytest.raises(FmuCallError, match="failed earlier"):
        fmu.do_step(TICK_NS)
    fmu.close()
    fmu.close()  # idempotent
    # the process is fine: a new instance steps normally
    with FmuSlave(fmu_path) as again:
        again.initialize()
        again.set("T_m", 0.01)
        again.do_step(TICK_NS)
        assert again.get("omega_m") > 0.0


def test_inf_disturbance_is_refused(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        with pytest.raises(FmuCallError, match="F_load = inf is not finite"):
            fmu.set("F_load", float("inf"))


def test_negative_inertia_named_at_exit_initialization(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.set("J_m", -1.0)
        fmu.enter_initialization()
        with pytest.raises(FmuCallError, match=r"fmi2ExitInitializationMode.*J_m = -1 must be > 0"):
            fmu.exit_initialization()


def test_fixed_parameter_after_initialization_is_refused(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        with pytest.raises(FmuCallError, match="k_t is a fixed parameter and cannot be set after"):
            fmu.set("k_t", 500.0)


def test_tunable_parameter_checked_when_set(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        fmu.set("fw_Kp", 100.0)  # tunable: allowed in step mode
        assert fmu.get("fw_Kp") == 100.0
        with pytest.raises(FmuCallError, match="fw_Kp = -5 must be >= 0"):
            fmu.set("fw_Kp", -5.0)


def test_output_cannot_be_set(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        with pytest.raises(FmuCallError, match="omega_m is an output and cannot be set"):
            fmu.set("omega_m", 1.0)


def test_unknown_firmware_mode_named(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.set("fw_enable", True)
        fmu.initialize()
        fmu.set("fw_mode", 5)
        with pytest.raises(FmuCallError, match="fw_mode = 5 is not a firmware mode"):
            fmu.do_step(8 * TICK_NS)


def test_start_time_is_whole_ticks(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.enter_initialization(start_ns=1_000_050)
        with pytest.raises(FmuCallError, match="start time 1000050 ns is not a whole number"):
            fmu.exit_initialization()
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(start_ns=3 * TICK_NS)
        fmu.do_step(TICK_NS)
        assert fmu.time_ns == 4 * TICK_NS


def test_reset_restores_start_values(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.set("T_m", 0.2)
        fmu.initialize()
        fmu.do_step(8 * TICK_NS)
        assert fmu.get("theta_m") != 0.0
        fmu.reset()
        assert fmu.time_ns == 0
        fmu.enter_initialization()
        assert fmu.get("T_m") == 0.0
        assert fmu.get("theta_m") == 0.0


def test_nut_running_off_the_screw_is_an_error(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"x_nut0": 0.8199, "T_m": 0.5})
        with pytest.raises(FmuCallError, match=r"x_nut = 0\.82.*ran off the screw"):
            for _ in range(2000):
                fmu.do_step(8 * TICK_NS)


def test_friction_too_stiff_for_rk4_is_refused(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.set("T_c_m", 1.0)  # 1 N m over w_s = 1e-3 rad/s: lambda = 2e6 1/s
        fmu.enter_initialization()
        with pytest.raises(FmuCallError, match="T_c_m = 1 N.m with w_s = 0.001"):
            fmu.exit_initialization()


# ====================================================================== physics


def linear_model(k: float = K_T) -> ct.StateSpace:
    """Two-inertia model of docs/physics.md §1: states [θm, ωm, θL, ωL], input T_m; outputs
    ωm, x_table, v_table, a_table."""
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-k / J_M, -C / J_M, k / J_M, C / J_M],
            [0.0, 0.0, 0.0, 1.0],
            [k / J_L, C / J_L, -k / J_L, -C / J_L],
        ]
    )
    b = np.array([[0.0], [1.0 / J_M], [0.0], [0.0]])
    c = np.vstack([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, R_G, 0.0], [0.0, 0.0, 0.0, R_G], R_G * a[3]])
    return ct.ss(a, b, c, np.zeros((4, 1)))


def _modes() -> dict:
    return tomllib.loads((REFERENCE / "modes.toml").read_text())


def test_linearization_gives_physics_md_modes() -> None:
    ref = _modes()
    tol = ref["tolerance"]
    sys = linear_model()
    poles = ct.poles(sys)
    osc = poles[np.abs(poles) > 1.0]
    assert len(osc) == 2  # plus the rigid-body double pole at 0
    wn = np.abs(osc[0])
    zeta = -osc[0].real / wn
    assert wn == pytest.approx(ref["open_loop_pole"]["omega_n_rad_s"], rel=tol["omega_rel"])
    assert zeta == pytest.approx(ref["open_loop_pole"]["zeta"], abs=tol["zeta_abs"])
    assert wn / (2 * math.pi) == pytest.approx(ref["open_loop_pole"]["frequency_hz"], abs=0.05)
    # zeros of ω_m/T_m: (J_L s² + c s + k) -> the motor-locked table mode
    zeros = ct.zeros(ct.ss(sys.A, sys.B, sys.C[:1], sys.D[:1]))
    zosc = zeros[np.abs(zeros) > 1.0]
    zn = np.abs(zosc[0])
    assert zn == pytest.approx(ref["open_loop_zero"]["omega_n_rad_s"], rel=tol["omega_rel"])
    assert -zosc[0].real / zn == pytest.approx(
        ref["open_loop_zero"]["zeta"], abs=tol["zeta_zero_abs"]
    )


def test_fmu_parameters_are_the_linearized_ones(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        for name, value in {"J_m": J_M, "J_L": J_L, "k_t": K_T, "c": C, "h_p": H_P}.items():
            assert fmu.get(name) == value
        assert fmu.get("k_eff") == K_T


def _multisine(n: int, seed: int = 3) -> np.ndarray:
    t = np.arange(n) * TICK_S
    freqs = np.array([30.0, 110.0, 190.0, 201.0, 247.0, 255.0, 480.0, 900.0])
    ph = np.random.default_rng(seed).uniform(0, 2 * np.pi, len(freqs))
    return 0.015 * np.sin(2 * np.pi * freqs[:, None] * t + ph[:, None]).sum(axis=0)


def test_open_loop_multisine_matches_zoh_linearization(fmu_path: Path) -> None:
    """RK4 at 4 sub-steps/tick vs the exact ZOH discretisation: 1e-5 of each signal's peak
    (measured ~1.5e-6)."""
    n = 2400  # 0.3 s
    u = _multisine(n)
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        got = _run_torque(fmu, u, ["omega_m", "x_table", "v_table", "a_table", "torque"])
    sysd = ct.sample_system(linear_model(), TICK_S, "zoh")
    x = np.zeros(4)
    want = np.empty((n, 4))
    for k in range(n):
        x = sysd.A @ x + sysd.B[:, 0] * u[k]
        want[k] = sysd.C @ x + sysd.D[:, 0] * u[k]
    peak = np.abs(want).max(axis=0)
    assert np.all(peak > 0)
    for j in range(4):
        assert_allclose(got[:, j], want[:, j], rtol=0, atol=1e-5 * peak[j])
    assert_allclose(got[:, 4], u, rtol=0, atol=0)  # torque output: the value held


def test_open_loop_matches_stored_reference(fmu_path: Path) -> None:
    ref = np.loadtxt(REFERENCE / "open_loop_multisine.csv", delimiter=",", skiprows=1)
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        got = _run_torque(fmu, ref[:, 1], ["omega_m", "x_table", "v_table", "a_table"])
    for j in range(4):
        peak = np.abs(ref[:, 2 + j]).max()
        assert_allclose(got[:, j], ref[:, 2 + j], rtol=0, atol=1e-5 * peak)


def _free_vibration(fmu: FmuSlave, n: int = 1600) -> tuple[float, float]:
    """Kick the motor for one tick, then fit ω_n and ζ of θm − θL from the FMU alone."""
    u = np.zeros(n)
    u[0] = 0.5
    theta = _run_torque(fmu, u, ["theta_m", "x_table"])
    twist = theta[:, 0] - theta[:, 1] / fmu.get("h_p") * 2 * math.pi
    t = (np.arange(n) + 1) * TICK_S
    # zero crossings (linear interpolation) give the damped period
    s = np.sign(twist[5:])
    idx = np.flatnonzero(s[:-1] != s[1:]) + 5
    tc = t[idx] - twist[idx] * (t[idx + 1] - t[idx]) / (twist[idx + 1] - twist[idx])
    wd = math.pi / np.mean(np.diff(tc))
    # log decrement of the envelope: fit log|peaks| against time
    peaks = [np.max(np.abs(twist[a:b])) for a, b in itertools.pairwise(idx)]
    tp = [t[a + np.argmax(np.abs(twist[a:b]))] for a, b in itertools.pairwise(idx)]
    sigma = -np.polyfit(tp, np.log(peaks), 1)[0]
    wn = math.hypot(wd, sigma)
    return wn, sigma / wn


def test_free_vibration_of_the_fmu_has_the_open_loop_mode(fmu_path: Path) -> None:
    ref = _modes()["open_loop_pole"]
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        wn, zeta = _free_vibration(fmu)
    # crossings quantised by the 125 µs samples, linearly interpolated: 0.1 % and 2 %
    assert wn == pytest.approx(ref["omega_n_rad_s"], rel=1e-3)
    assert zeta == pytest.approx(ref["zeta"], rel=0.02)


def _k_formula(x_nut: float, preloaded: bool = True) -> float:
    """Series/parallel stiffness (docs/physics.md §1, DIN 69051-6), independent of the C code."""
    k_b, k_s, length, k_n, k_c = 6000.0, 1437.0, 0.82, 1300.0, 6500.0

    def series(*ks: float) -> float:
        return 1.0 / sum(1.0 / k for k in ks)

    left = series(k_b, k_s * length / max(x_nut, 1e-3))
    right = series(k_b, k_s * length / max(length - x_nut, 1e-3))
    return series(left + right if preloaded else left, k_n, k_c)


@pytest.mark.parametrize("x_nut0", [0.05, 0.41, 0.75])
@pytest.mark.parametrize("preloaded", [True, False])
def test_position_dependent_stiffness(fmu_path: Path, x_nut0: float, preloaded: bool) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"stiffness_model": 1, "x_nut0": x_nut0,
                                   "bearing_right_preloaded": preloaded})  # fmt: skip
        assert fmu.get("k_eff") == pytest.approx(_k_formula(x_nut0, preloaded), rel=1e-12)


def test_stiffness_follows_the_table_position(fmu_path: Path) -> None:
    """k_eff moves with x_table (x_nut = x_nut0 + x_table), not only with x_nut0."""
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"stiffness_model": 1, "x_nut0": 0.2, "T_m": 0.05})
        for _ in range(400):
            fmu.do_step(8 * TICK_NS)
        x = fmu.get("x_table")
        assert x > 0.01  # moved by more than a centimetre
        assert fmu.get("k_eff") == pytest.approx(_k_formula(0.2 + x), rel=1e-12)


def test_mode_0_is_constant_and_mode_1_changes_the_dynamics(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"x_nut0": 0.05, "bearing_right_preloaded": False})
        assert fmu.get("k_eff") == K_T  # stiffness_model 0 ignores position
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"stiffness_model": 1, "x_nut0": 0.41})
        wn, _ = _free_vibration(fmu)
    k = _k_formula(0.41)
    assert wn == pytest.approx(math.sqrt(k * (1 / J_M + 1 / J_L)), rel=2e-3)


def test_coulomb_friction_holds_below_breakaway(fmu_path: Path) -> None:
    t_c = 0.02  # N m; T_c/(w_s J_m) h = 1.2 < 2.5, inside the RK4 check
    w_s = 1e-3
    n = 1600  # 0.2 s
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"T_c_m": t_c})
        below = _run_torque(fmu, np.full(n, 0.5 * t_c), ["omega_m", "theta_m"])
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"T_c_m": t_c})
        above = _run_torque(fmu, np.full(n, 2.0 * t_c), ["omega_m", "theta_m"])
    # held: only the tanh creep w_s·atanh(T/T_c) = 0.55 mrad/s remains
    creep = w_s * math.atanh(0.5)
    assert np.max(np.abs(below[n // 2 :, 0])) < 1.05 * creep
    # angle moved in 0.2 s: at most the creep rate times the time (0.11 mrad), whereas
    # without friction 0.01 N m would turn it by T t²/(2 J) = 0.26 rad
    assert abs(below[-1, 1]) < 1.05 * creep * n * TICK_S
    # above breakaway: accelerates at (T - T_c)/(J_m + J_L)
    assert above[-1, 0] == pytest.approx(t_c / (J_M + J_L) * n * TICK_S, rel=0.02)


def test_viscous_load_friction_decelerates(fmu_path: Path) -> None:
    """b_L acts on the table: steady velocity T/(b_L r_g²) under constant torque."""
    b_l = 2e4  # N s/m -> b_L r_g² = 0.2026 N m s/rad, time constant 3.8 ms
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"b_L": b_l})
        got = _run_torque(fmu, np.full(800, 0.1), ["omega_m", "v_table"])
    assert got[-1, 0] == pytest.approx(0.1 / (b_l * R_G**2), rel=1e-3)
    assert got[-1, 1] == pytest.approx(0.1 / (b_l * R_G), rel=1e-3)


def test_load_force_pushes_the_table(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"F_load": 50.0})
        got = _run_torque(fmu, np.zeros(800), ["v_table", "omega_m"])
    # rigid-body: a = r_g² F/(J_m + J_L) in m/s², positive in +x
    a = R_G**2 * 50.0 / (J_M + J_L)
    assert got[-1, 0] == pytest.approx(a * 800 * TICK_S, rel=0.02)
    assert got[-1, 1] > 0


def test_scale_is_floor_quantised(fmu_path: Path) -> None:
    res = 1e-7
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        got = _run_torque(fmu, 20 * _multisine(1600), ["x_table", "x_scale"])
    x, xs = got[:, 0], got[:, 1]
    assert np.ptp(x) > 200 * res  # many quanta travelled
    assert_allclose(xs, np.floor(x / res) * res, rtol=0, atol=0)
    assert np.all(x - xs >= -1e-18) and np.all(x - xs < res)
    counts = xs / res
    assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
    assert len(np.unique(xs)) > 100
