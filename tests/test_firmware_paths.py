"""Drive firmware: the C fast path inside the FMU against the Python path, and the
algorithm's own behaviour (encoder, interpolation, current loop, limit, anti-windup)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cosim.errors import FmuCallError
from cosim.firmware_channels import FmuFirmwareChannel
from cosim.fmu import FmuSlave
from cosim.plant import PlantStepper, TorquePlantPorts
from drivers.errors import DriversError, FirmwareError
from drivers.firmware import PythonFirmware, PythonFirmwareChannel
from drivers.firmware_api import ExcitationPoint, FirmwareGains, FirmwareMode
from fmus.build import ensure_fmu

TICK_S = 125e-6
N_TICKS = 8
CYCLES = 500  # 0.5 s of simulated time
R_G = 0.020 / (2 * math.pi)


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return ensure_fmu("ballscrew")


def _command(mode: str, c: int) -> dict[str, float]:
    """A deterministic command sequence per mode: smooth targets plus a step."""
    if mode == "CST":
        return {"torque_target_Nm": 0.3 * math.sin(c / 15.0) + (0.2 if c > 250 else 0.0),
                "torque_offset_Nm": 0.05}  # fmt: skip
    if mode == "CSV":
        return {"velocity_target": 0.02 * math.sin(c / 25.0) + (0.01 if c > 250 else 0.0),
                "velocity_offset": 1e-3}  # fmt: skip
    return {"position_target": 2e-4 * math.sin(c / 40.0) + (5e-5 if c > 250 else 0.0),
            "velocity_offset": 1e-4, "torque_offset_Nm": 0.01}  # fmt: skip


def _run(fmu_path: Path, python_path: bool, mode: str, gains: FirmwareGains,
         exc_point: ExcitationPoint, exc_amp: float, cycles: int = CYCLES) -> dict[str, np.ndarray]:  # fmt: skip
    rng = np.random.default_rng(42)
    fw_mode = FirmwareMode[mode]
    with PlantStepper(fmu_path, python_path=python_path, gains={"fw_": gains}) as plant:
        ch = plant.channel("fw_")
        rec: dict[str, list] = {"omega_m": [], "x_table": [], "x_scale": [], "torque": [],
                                "limited": [], "trace": []}  # fmt: skip
        for c in range(cycles):
            ch.set_command(fw_mode, **_command(mode, c))
            if c % 3 == 0:  # excitation on some cycles only: tests the one-cycle latch too
                ch.set_excitation(exc_point, exc_amp * rng.standard_normal(N_TICKS))
            plant.set_input("F_load", 20.0 * math.sin(c / 9.0))
            plant.step_cycle()
            a = ch.actual
            rec["omega_m"].append(a.omega_m_rad_s)
            rec["x_table"].append(a.x_load_m)
            rec["x_scale"].append(a.x_scale_m)
            rec["torque"].append(a.torque_Nm)
            rec["limited"].append(a.torque_limited)
            rec["trace"].append(ch.trace.copy())
        assert plant.time_ns == cycles * 1_000_000
    return {k: np.array(v) for k, v in rec.items()}


_SCENARIOS = {
    "CST": ("CST", FirmwareGains(), ExcitationPoint.TORQUE, 0.05),
    "CSV": ("CSV", FirmwareGains(), ExcitationPoint.VELOCITY, 2e-3),
    "CSV_acc_gain": ("CSV", FirmwareGains(acc_gain_s=1 / 1553.6), ExcitationPoint.VELOCITY, 2e-3),
    "CSV_current_lag": ("CSV", FirmwareGains(current_tau_s=2e-4), ExcitationPoint.TORQUE, 0.05),
    "CSP": ("CSP", FirmwareGains(Kv_pos=60.0), ExcitationPoint.VELOCITY, 1e-3),
    "CSP_limited": ("CSP", FirmwareGains(Kv_pos=60.0, torque_limit_Nm=0.6),
                    ExcitationPoint.TORQUE, 0.3),
}  # fmt: skip


@pytest.mark.parametrize("name", list(_SCENARIOS))
def test_fast_and_python_paths_agree(fmu_path: Path, name: str) -> None:
    mode, gains, point, amp = _SCENARIOS[name]
    fast = _run(fmu_path, False, mode, gains, point, amp)
    slow = _run(fmu_path, True, mode, gains, point, amp)
    # the run is not trivial: the axis moves and the torque varies
    assert np.max(np.abs(fast["omega_m"])) > 0.5
    assert np.std(fast["torque"]) > 1e-3
    for key in ("omega_m", "x_table", "x_scale", "torque", "trace"):
        scale = np.max(np.abs(fast[key]))
        assert_allclose(slow[key], fast[key], rtol=1e-9, atol=1e-12 * scale, err_msg=key)
    assert np.array_equal(slow["limited"], fast["limited"])
    if name == "CSP_limited":
        assert fast["limited"].any() and not fast["limited"].all()


def test_trace_rows_are_the_per_tick_signals(fmu_path: Path) -> None:
    fast = _run(fmu_path, False, "CSV", FirmwareGains(), ExcitationPoint.TORQUE, 0.05, 50)
    tr = fast["trace"]
    assert tr.shape == (50, 4, N_TICKS)
    # the last slot of each cycle is the end-of-cycle value
    assert_allclose(tr[:, 1, -1], fast["omega_m"], rtol=0, atol=0)
    assert_allclose(tr[:, 0, -1], fast["torque"], rtol=0, atol=0)
    assert np.std(tr[:, 0, :], axis=1).max() > 0  # torque changes within cycles


def test_torque_limit_and_anti_windup(fmu_path: Path) -> None:
    """A large CSV step saturates the torque; the integral is frozen while clipped, so the
    velocity settles without the overshoot a wound-up integrator would cause (with this
    Ki = 20000, integrating through the clip gives ~25 % overshoot; frozen, ~1.5 %)."""
    limit = 3.0
    gains = FirmwareGains(Ki=20000.0, torque_limit_Nm=limit)
    v_target = 0.2  # m/s = 62.8 rad/s: ~16 ms at the limit
    results = {}
    for python_path in (False, True):
        with PlantStepper(fmu_path, python_path=python_path, gains={"fw_": gains}) as plant:
            ch = plant.channel()
            torque, limited, v, integ = [], [], [], []
            for _ in range(200):
                ch.set_command(FirmwareMode.CSV, velocity_target=v_target)
                plant.step_cycle()
                torque.append(ch.trace[0].copy())
                limited.append(ch.actual.torque_limited)
                v.append(ch.actual.v_load_m_s)
                if isinstance(ch, PythonFirmwareChannel):
                    integ.append(ch.firmware.integrator)
            results[python_path] = (np.array(torque), np.array(limited), np.array(v), integ)
    torque, limited, v, _ = results[False]
    assert_allclose(results[True][0], torque, rtol=1e-9, atol=1e-12)
    assert np.array_equal(results[True][1], limited)
    # saturated at exactly +limit first, never beyond
    assert np.all(torque[:10] == limit) and np.all(limited[:10])
    assert np.max(np.abs(torque)) <= limit
    n_sat = int(np.argmin(limited))
    assert 10 < n_sat < 40 and not limited[n_sat:].any()
    # the integral did not grow while clipped (it was 0 before the step)
    integ = results[True][3]
    assert integ[: n_sat - 1] == [0.0] * (n_sat - 1)
    # and the velocity settles at the target with little overshoot (< 5 %)
    assert v[-1] == pytest.approx(v_target, rel=1e-3)
    assert v.max() < 1.05 * v_target


def test_excitation_applies_to_the_next_cycle_only(fmu_path: Path) -> None:
    samples = np.linspace(-0.4, 0.4, N_TICKS)
    for python_path in (False, True):
        with PlantStepper(fmu_path, python_path=python_path) as plant:
            ch = plant.channel()
            ch.set_command(FirmwareMode.CST, torque_target_Nm=0.0)
            ch.set_excitation(ExcitationPoint.TORQUE, samples)
            plant.step_cycle()
            assert_allclose(ch.trace[0], samples, rtol=0, atol=0)
            ch.set_command(FirmwareMode.CST, torque_target_Nm=0.0)
            plant.step_cycle()
            assert_allclose(ch.trace[0], 0.0, rtol=0, atol=0)


def test_off_mode_gives_zero_torque(fmu_path: Path) -> None:
    for python_path in (False, True):
        with PlantStepper(fmu_path, python_path=python_path,
                          parameters={"F_load": 0.0}) as plant:  # fmt: skip
            ch = plant.channel()
            ch.set_command(FirmwareMode.CSV, velocity_target=0.05)
            plant.step_cycle()
            assert ch.actual.torque_Nm != 0.0
            ch.set_command(FirmwareMode.OFF, velocity_target=0.05)
            plant.step_cycle()
            assert np.all(ch.trace[0] == 0.0) and ch.actual.torque_Nm == 0.0


def test_set_gains_reaches_the_fmu_and_rejects_bad_values(fmu_path: Path) -> None:
    with PlantStepper(fmu_path) as plant:
        ch = plant.channel()
        ch.set_gains(FirmwareGains(Kp=123.0, encoder_counts=4096))
        assert plant.slave.get("fw_Kp") == 123.0
        assert plant.slave.get("fw_encoder_counts") == 4096
        with pytest.raises(FirmwareError, match=r"Ka = -1\.0 must be finite and > 0") as info:
            ch.set_gains(FirmwareGains(Ka=-1.0))
        assert isinstance(info.value, DriversError) and isinstance(info.value, ValueError)
        assert plant.slave.get("fw_Ka") == 0.887  # nothing written
        with pytest.raises(FirmwareError, match="Kp = nan"):
            ch.set_gains(FirmwareGains(Kp=float("nan")))
        with pytest.raises(FirmwareError, match="shape"):
            ch.set_excitation(ExcitationPoint.TORQUE, np.zeros(5))
        with pytest.raises(FirmwareError, match="mode = 3"):
            ch.set_command(3)  # type: ignore[arg-type]
        with pytest.raises(FirmwareError, match="velocity_target = nan"):
            ch.set_command(FirmwareMode.CSV, velocity_target=float("nan"))


def test_fast_path_needs_the_firmware_enabled(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()  # fw_enable defaults to false
        with pytest.raises(FirmwareError, match="fw_enable is false"):
            FmuFirmwareChannel(fmu)
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({"fw_enable": True})
        with pytest.raises(FirmwareError, match="ticks_per_cycle = 20"):
            FmuFirmwareChannel(fmu, ticks_per_cycle=20)
        with pytest.raises(FirmwareError, match="lacks a fast-path variable.*fw2_enable"):
            FmuFirmwareChannel(fmu, prefix="fw2_")


def test_python_path_with_a_users_port_names(fmu_path: Path) -> None:
    """Any torque-in FMU works on the Python path; missing sensors are handled."""
    ports = TorquePlantPorts(torque_in="T_m", a_load=None, x_scale=None)
    with pytest.raises(FirmwareError, match="acc_gain_s = 0.001 needs a load acceleration"):
        PlantStepper(fmu_path, python_path=True, drives={"fw_": ports},
                     gains={"fw_": FirmwareGains(acc_gain_s=1e-3)})  # fmt: skip
    with PlantStepper(fmu_path, python_path=True, drives={"fw_": ports}) as plant:
        ch = plant.channel()
        for _ in range(20):
            ch.set_command(FirmwareMode.CSV, velocity_target=0.01)
            plant.step_cycle()
        assert ch.actual.x_scale_m == ch.actual.x_load_m  # no scale: the load position
        assert np.all(ch.trace[3] == 0.0)  # no acceleration signal
        assert ch.actual.v_load_m_s > 0.005
        assert plant.output("x_table") == ch.actual.x_load_m


def test_stepper_inputs_and_outputs_by_name(fmu_path: Path) -> None:
    with PlantStepper(fmu_path) as plant:
        assert plant.output("k_eff") == 418.15
        with pytest.raises(KeyError, match="tr_torque_1"):
            plant.output("tr_torque_1")  # traces are read through the channel
        with pytest.raises(KeyError, match="'T_x'"):
            plant.set_input("T_x", 1.0)
        plant.set_input("F_load", 30.0)
        plant.channel().set_command(FirmwareMode.OFF)
        for _ in range(10):
            plant.step_cycle()
        assert plant.output("v_table") > 0  # pushed by +F_load with the drive off
        plant.set_input("F_load", float("nan"))
        with pytest.raises(FmuCallError, match="F_load = nan"):
            plant.step_cycle()


# ------------------------------------------------------------------ PythonFirmware alone


def _unit_gains(**kw: float) -> FirmwareGains:
    base = FirmwareGains(Kp=1.0, Ki=0.0, Ka=1.0, Kt=1.0, torque_limit_Nm=1e9,
                         feedback_scale=1.0, encoder_counts=1000)  # fmt: skip
    return replace(base, **kw)


def test_encoder_is_quantised_and_differentiated() -> None:
    fw = PythonFirmware(_unit_gains(), TICK_S)
    fw.set_command(FirmwareMode.CSV, velocity_target=0.0)
    count = 2 * math.pi / 1000
    # first tick after OFF: no previous angle, zero feedback
    assert fw.tick(0, 8, 10.3 * count, 0.0) == 0.0
    # moves within the same increment: still zero velocity
    assert fw.tick(1, 8, 10.9 * count, 0.0) == 0.0
    # crosses two increments: v_fb = 2 counts / dt, torque = -Kp·v_fb
    assert fw.tick(2, 8, 12.1 * count, 0.0) == pytest.approx(-2 * count / TICK_S, rel=1e-12)


def test_pi_is_tustin_and_acc_feedback_adds() -> None:
    fw = PythonFirmware(_unit_gains(Kp=2.0, Ki=100.0, acc_gain_s=0.01), TICK_S)
    fw.set_command(FirmwareMode.CSV, velocity_target=1.0)
    t0 = fw.tick(0, 8, 0.0, 5.0)  # v_fb = 0.01·5 = 0.05, e = 0.95
    e0 = 0.95
    assert t0 == pytest.approx(2.0 * e0 + 100.0 * TICK_S / 2 * e0, rel=1e-12)
    t1 = fw.tick(1, 8, 0.0, 0.0)  # e = 1.0
    assert fw.integrator == pytest.approx(100.0 * TICK_S / 2 * (e0 + e0 + 1.0), rel=1e-12)
    assert t1 == pytest.approx(2.0 * 1.0 + fw.integrator, rel=1e-12)


def test_csp_interpolates_the_target_across_the_cycle() -> None:
    fw = PythonFirmware(_unit_gains(Kv_pos=1.0), TICK_S)
    fw.set_command(FirmwareMode.CSP, position_target=1.0)
    first = [fw.tick(k, 4, 0.0, 0.0) for k in range(4)]
    assert first == [1.0] * 4  # entering CSP: no jump from a stale previous target
    fw.set_command(FirmwareMode.CSP, position_target=2.0)
    ramp = [fw.tick(k, 4, 0.0, 0.0) for k in range(4)]
    assert_allclose(ramp, [1.25, 1.5, 1.75, 2.0], rtol=1e-15)


def test_current_loop_lag_is_tustin() -> None:
    tau = 1e-3
    fw = PythonFirmware(_unit_gains(current_tau_s=tau), TICK_S)
    fw.set_command(FirmwareMode.CSV, velocity_target=1.0)
    got = [fw.tick(k, 8, 0.0, 0.0) for k in range(8)]
    a = (2 * tau - TICK_S) / (2 * tau + TICK_S)
    b = TICK_S / (2 * tau + TICK_S)
    want, i_prev, w_prev = [], 0.0, 0.0
    for _ in range(8):
        i_prev = a * i_prev + b * (1.0 + w_prev)
        w_prev = 1.0
        want.append(i_prev)
    assert_allclose(got, want, rtol=1e-12)
    # DC gain 1: the lag approaches Ka·u
    for k in range(2000):
        last = fw.tick(k % 8, 8, 0.0, 0.0)
    assert last == pytest.approx(1.0, rel=1e-9)


def test_cst_and_off_reset_the_integrator() -> None:
    fw = PythonFirmware(_unit_gains(Ki=50.0), TICK_S)
    fw.set_command(FirmwareMode.CSV, velocity_target=1.0)
    for k in range(8):
        fw.tick(k, 8, 0.0, 0.0)
    assert fw.integrator > 0
    fw.set_command(FirmwareMode.CST, torque_target_Nm=0.3, torque_offset_Nm=0.1)
    assert fw.tick(0, 8, 0.0, 0.0) == pytest.approx(0.4, rel=1e-15)
    assert fw.integrator == 0.0
    fw.set_command(FirmwareMode.CSV, velocity_target=1.0)
    fw.tick(0, 8, 0.0, 0.0)
    fw.set_command(FirmwareMode.OFF)
    assert fw.tick(1, 8, 0.0, 0.0) == 0.0
    assert fw.integrator == 0.0 and fw.first


def test_python_firmware_rejects_bad_input() -> None:
    with pytest.raises(FirmwareError, match="encoder_counts = 0"):
        PythonFirmware(FirmwareGains(encoder_counts=0))
    with pytest.raises(FirmwareError, match="tick_s = -1"):
        PythonFirmware(FirmwareGains(), -1.0)
    fw = PythonFirmware()
    with pytest.raises(FirmwareError, match="mode = 7"):
        fw.set_command(7)  # type: ignore[arg-type]


# ------------------------------------------------------------------ a user's own plant FMU

_RIGID_TOML = """
modelIdentifier = "rigid"
description = "rigid inertia, torque in (a stand-in for a user's own plant FMU)"
tick_s = 125e-6
variables = [
  { name = "tick", vr = 1, type = "Real", causality = "parameter", unit = "s" },
  { name = "max_substep", vr = 2, type = "Real", causality = "parameter", start = 1e-4 },
  { name = "J", vr = 3, type = "Real", causality = "parameter", start = 1e-3, unit = "kg.m2" },
  { name = "r", vr = 4, type = "Real", causality = "parameter", start = 0.005, unit = "m/rad" },
  { name = "tau", vr = 10, type = "Real", causality = "input", start = 0.0, unit = "N.m" },
  { name = "phi", vr = 20, type = "Real", causality = "output", unit = "rad" },
  { name = "w", vr = 21, type = "Real", causality = "output", unit = "rad/s" },
  { name = "pos", vr = 22, type = "Real", causality = "output", unit = "m" },
  { name = "vel", vr = 23, type = "Real", causality = "output", unit = "m/s" },
]
"""

_RIGID_C = r"""
#include "model.h"
const ModelInfo MODEL_INFO = {2, 0};
void model_set_defaults(ModelInstance *m) { (void)m; }
bool model_check_parameters(ModelInstance *m) {
    if (!(m->v.J > 0.0)) { model_log_error(m, "J = %g must be > 0", m->v.J); return false; }
    return true;
}
static void outputs(ModelInstance *m) {
    m->v.phi = m->x[0]; m->v.w = m->x[1]; m->v.pos = m->v.r * m->x[0]; m->v.vel = m->v.r * m->x[1];
}
void model_initialize(ModelInstance *m) { m->x[0] = m->x[1] = 0.0; outputs(m); }
void model_derivatives(const ModelInstance *m, const double *x, double *dx) {
    dx[0] = x[1]; dx[1] = m->v.tau / m->v.J;
}
bool model_tick(ModelInstance *m, int k, int n) { (void)m; (void)k; (void)n; return true; }
bool model_outputs(ModelInstance *m, int k, int n) { (void)k; (void)n; outputs(m); return true; }
"""

_RIGID_PORTS = TorquePlantPorts(torque_in="tau", theta_m="phi", omega_m="w", x_load="pos",
                                v_load="vel", a_load=None, x_scale=None)  # fmt: skip


@pytest.fixture(scope="module")
def rigid_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fmus.build import build_fmu

    root = tmp_path_factory.mktemp("plants")
    (root / "rigid").mkdir()
    (root / "rigid" / "variables.toml").write_text(_RIGID_TOML)
    (root / "rigid" / "model.c").write_text(_RIGID_C)
    return build_fmu("rigid", root / "out", plants_dir=root)


def test_python_path_drives_a_users_torque_in_fmu(rigid_fmu: Path) -> None:
    gains = FirmwareGains(feedback_scale=0.005, Kp=20.0, Ki=1000.0, Ka=1.0, Kt=1.0)
    with PlantStepper(rigid_fmu, python_path=True, drives={"fw_": _RIGID_PORTS},
                      gains={"fw_": gains}, disturbances=[]) as plant:  # fmt: skip
        ch = plant.channel()
        for _ in range(100):  # 0.1 s of constant torque: w = T t / J exactly (RK4, linear)
            ch.set_command(FirmwareMode.CST, torque_target_Nm=0.01)
            plant.step_cycle()
        assert ch.actual.omega_m_rad_s == pytest.approx(0.01 * 0.1 / 1e-3, rel=1e-12)
        assert ch.actual.v_load_m_s == pytest.approx(0.005 * 1.0, rel=1e-12)
        assert ch.actual.x_scale_m == ch.actual.x_load_m
        for c in range(1000):  # then hold 2 mm/s in CSV
            ch.set_command(FirmwareMode.CSV, velocity_target=0.002)
            plant.step_cycle()
            if c == 500:
                x_mid = ch.actual.x_load_m
        # the encoder quantum is 0.24 mm/s at 8 kHz, so judge the mean velocity over 0.5 s
        mean_v = (ch.actual.x_load_m - x_mid) / 0.499
        assert mean_v == pytest.approx(0.002, rel=1e-3)
        assert abs(ch.actual.v_load_m_s - 0.002) < 2.5e-4
        assert plant.output("pos") == ch.actual.x_load_m


def test_fast_path_refuses_an_fmu_without_firmware(rigid_fmu: Path) -> None:
    with pytest.raises(FirmwareError, match="has no fw_enable.*python_path=True"):
        PlantStepper(rigid_fmu, drives={"fw_": _RIGID_PORTS})
