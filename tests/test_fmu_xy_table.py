"""The X–Y table FMU (docs/physics.md §4): two independent ballscrew axes in one plant.

Each axis is measured from the FMU as a user would: the motor-side FRF ω_m/T_m from a
periodic multisine gives the antiresonance (its minimum) and the resonance (its maximum),
against the two-inertia formulas ω_a = √(k/J_L) and ω_r = √(k (J_m + J_L)/(J_m J_L)) within
1 %; a slow constant-velocity move under the embedded velocity loop needs the friction torque
F_c h_p/(2π) within 5 %; driving one axis leaves the other exactly at rest. The last test runs
``cosim run xy_table`` (shortened) and requires its checks to pass.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from cosim.cli import main
from cosim.errors import FmuCallError
from cosim.fmu import FmuSlave
from cosim.scenario import load_scenario
from fmus.build import FMUS_DIR, ensure_fmu

TICK_NS = 125_000
TICK_S = 125e-6
AXES = ("x", "y")
#: the per-axis outputs of the plant
OUTPUTS = ("theta_m", "omega_m", "x_table", "v_table", "a_table", "x_scale", "torque")


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return ensure_fmu("xy_table")


def _start_values() -> dict[str, float]:
    table = tomllib.loads((FMUS_DIR / "xy_table" / "variables.toml").read_text())
    return {r["name"]: r["start"] for r in table["variables"]
            if r.get("causality") == "parameter"}


def _axis(axis: str) -> dict[str, float]:
    """The axis's parameters as the FMU starts with them (kg m², N m/rad, m, N)."""
    p = _start_values()
    return {k: float(p[f"{k}_{axis}"]) for k in ("J_m", "J_L", "k_t", "c", "h_p", "F_c")}


# ====================================================================== the FMU itself


def test_fmu_validates_with_no_problems(fmu_path: Path) -> None:
    assert validate_fmu(str(fmu_path)) == []


def test_both_drives_firmware_and_ports_are_in_the_fmu(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        names = set(fmu.variable_names)
    for prefix in ("fwx_", "fwy_"):
        for member in ("enable", "Kp", "Ki", "mode", "velocity_target", "exc_16",
                       "torque_limited"):
            assert prefix + member in names
    for axis in AXES:
        for out in OUTPUTS:
            assert f"{out}_{axis}" in names
        for trace in ("tr_torque", "tr_omega_m", "tr_v_table", "tr_a_table"):
            assert f"{trace}_{axis}_16" in names
        assert {f"T_m_{axis}", f"F_load_{axis}", f"F_c_{axis}"} <= names


def test_machine_file_states_the_fmu_defaults() -> None:
    """The [plant] of cosim/scenarios/xy_table.toml is the FMU's own defaults, so the file
    documents the plant that runs."""
    starts = _start_values()
    plant = load_scenario("xy_table").plant
    assert plant, "the machine file states the plant parameters"
    for name, value in plant.items():
        assert starts[name] == pytest.approx(value, rel=1e-12), name
    x, y = _axis("x"), _axis("y")
    assert x == {"J_m": 5.0853e-4, "J_L": 2.6274e-4, "k_t": 418.15, "c": 0.0121,
                 "h_p": 0.020, "F_c": 40.0}
    assert y["J_L"] == pytest.approx(1.5 * x["J_L"], rel=1e-4) and y["k_t"] < x["k_t"]


def test_bad_axis_parameter_is_named(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.set_parameters({"J_L_y": -1.0})
        fmu.enter_initialization()
        with pytest.raises(FmuCallError, match="J_L_y = -1 must be > 0"):
            fmu.exit_initialization()


def test_friction_too_stiff_for_rk4_is_refused_naming_the_axis(fmu_path: Path) -> None:
    # X, checked first: F_c r_g/(w_s J_L) h = 40 N · 3.18 mm/(1e-3 rad/s · 2.63e-4 kg m²)
    # · 31.25 µs = 15 > 2.5
    with FmuSlave(fmu_path) as fmu:
        fmu.set_parameters({"w_s": 1e-3})
        fmu.enter_initialization()
        with pytest.raises(FmuCallError, match="X axis: the table friction"):
            fmu.exit_initialization()


# ====================================================================== physics per axis


def _multisine(n_period: int, f_lo: float, f_hi: float, amplitude: float,
               seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A periodic multisine of ``n_period`` ticks on every FFT line in [f_lo, f_hi] Hz,
    random phases, peak ``amplitude``: (samples of one period, line indices)."""
    df = 1.0 / (n_period * TICK_S)
    lines = np.arange(math.ceil(f_lo / df), math.floor(f_hi / df) + 1)
    phases = np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi, len(lines))
    t = np.arange(n_period) * TICK_S
    u = np.sum(np.cos(2.0 * math.pi * np.outer(lines * df, t) + phases[:, None]), axis=0)
    return amplitude * u / np.max(np.abs(u)), lines


def _motor_frf(fmu_path: Path, axis: str) -> tuple[np.ndarray, np.ndarray]:
    """ω_m/T_m of ``axis`` on the lines of a 0.5 Hz multisine, 80..320 Hz, in open loop with
    the table's Coulomb friction off (a nonlinearity an FRF does not describe): one period
    to settle (the modes decay in < 0.1 s), one measured. Returns (f_Hz, |G_m|)."""
    n = 16_000  # 2 s: 0.5 Hz lines
    u, lines = _multisine(n, 80.0, 320.0, 0.5, seed=1 if axis == "x" else 2)
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"F_c_x": 0.0, "F_c_y": 0.0})
        pin = fmu.real_port([f"T_m_{axis}"])
        pout = fmu.real_port([f"omega_m_{axis}"])
        w = np.empty(n)
        for period in range(2):
            for k in range(n):
                pin.values[0] = u[k]
                fmu.set_port(pin)
                fmu.do_step(TICK_NS)
                if period == 1:
                    w[k] = fmu.get_port(pout)[0]
    g = np.fft.rfft(w)[lines] / np.fft.rfft(u)[lines]
    return lines / (n * TICK_S), np.abs(g)


def _extremum_rad_s(f: np.ndarray, mag: np.ndarray, i: int) -> float:
    """The extremum near line i, refined by a parabola through log|G| of its neighbours."""
    y0, y1, y2 = np.log(mag[i - 1 : i + 2])
    shift = 0.5 * (y0 - y2) / (y0 - 2.0 * y1 + y2)
    return 2.0 * math.pi * (f[i] + shift * (f[1] - f[0]))


@pytest.mark.parametrize("axis", AXES)
def test_motor_frf_has_the_two_inertia_antiresonance_and_resonance(fmu_path: Path,
                                                                   axis: str) -> None:
    p = _axis(axis)
    w_a = math.sqrt(p["k_t"] / p["J_L"])
    w_r = math.sqrt(p["k_t"] * (p["J_m"] + p["J_L"]) / (p["J_m"] * p["J_L"]))
    f, mag = _motor_frf(fmu_path, axis)
    i_min = int(np.argmin(mag))
    i_max = int(np.argmax(mag[i_min:])) + i_min  # the resonance lies above the antiresonance
    measured_a = _extremum_rad_s(f, mag, i_min)
    measured_r = _extremum_rad_s(f, mag, i_max)
    # damping ζ ≈ 2 % moves the extrema by O(ζ²), the 0.5 Hz lines are interpolated: 1 %
    assert measured_a == pytest.approx(w_a, rel=0.01), (measured_a, w_a)
    assert measured_r == pytest.approx(w_r, rel=0.01), (measured_r, w_r)


def test_the_axes_have_different_modes() -> None:
    x, y = _axis("x"), _axis("y")
    assert math.sqrt(y["k_t"] / y["J_L"]) < 0.8 * math.sqrt(x["k_t"] / x["J_L"])


def _constant_velocity_torque(fmu_path: Path, axis: str, v_m_s: float) -> float:
    """Mean motor torque (N m) over the last 0.25 s of a 0.5 s move at ``v_m_s`` under the
    axis's embedded velocity PI (CSV, the firmware's start gains)."""
    prefix = f"fw{axis}_"
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={prefix + "enable": True})
        fmu.set(prefix + "mode", 9)  # CSV
        fmu.set(prefix + "velocity_target", v_m_s)
        trace = fmu.real_port([f"tr_torque_{axis}_{k + 1}" for k in range(8)])
        v = fmu.real_port([f"v_table_{axis}"])
        torques = []
        for cycle in range(500):  # 1 ms cycles
            fmu.do_step(8 * TICK_NS)
            if cycle >= 250:
                torques.append(fmu.get_port(trace).copy())
        assert fmu.get_port(v)[0] == pytest.approx(v_m_s, rel=0.05)
    return float(np.mean(torques))


@pytest.mark.parametrize("axis", AXES)
def test_coulomb_friction_needs_its_torque_at_constant_velocity(fmu_path: Path,
                                                                axis: str) -> None:
    p = _axis(axis)
    t_c = p["F_c"] * p["h_p"] / (2.0 * math.pi)
    v = 0.01  # m/s: 3.1 rad/s at the motor, 314 w_s, so tanh(w/w_s) = 1
    forward = _constant_velocity_torque(fmu_path, axis, v)
    backward = _constant_velocity_torque(fmu_path, axis, -v)
    # no viscous terms by default: the steady torque is the Coulomb friction, its sign the
    # direction of travel (the step at a reversal); the mean over 2000 ticks: 5 %
    assert forward == pytest.approx(t_c, rel=0.05), (forward, t_c)
    assert backward == pytest.approx(-t_c, rel=0.05), (backward, t_c)


@pytest.mark.parametrize("moving, still", [("x", "y"), ("y", "x")])
def test_moving_one_axis_leaves_the_other_at_rest(fmu_path: Path, moving: str,
                                                  still: str) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={f"fw{still}_enable": True})
        fmu.set(f"fw{still}_mode", 9)  # the still axis under its velocity loop at v = 0
        pin = fmu.real_port([f"T_m_{moving}", f"F_load_{moving}"])
        pm = fmu.real_port([f"x_table_{moving}"])
        ps = fmu.real_port([f"{out}_{still}" for out in OUTPUTS])
        t = np.arange(4000) * TICK_S
        for k, tk in enumerate(t):
            pin.values[:] = (2.0 * math.sin(2.0 * math.pi * 30.0 * tk) + 0.5,
                             100.0 * math.cos(2.0 * math.pi * 7.0 * tk))
            fmu.set_port(pin)
            fmu.do_step(TICK_NS)
            if k % 500 == 0:
                assert not np.any(fmu.get_port(ps)), "the still axis moved"
        assert abs(fmu.get_port(pm)[0]) > 1e-3  # the moving table travelled over a mm
        assert not np.any(fmu.get_port(ps))


def test_scales_are_floor_quantised(fmu_path: Path) -> None:
    res = 1e-7
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(parameters={"T_m_x": 0.3, "T_m_y": -0.3})
        p = fmu.real_port(["x_table_x", "x_scale_x", "x_table_y", "x_scale_y"])
        for _ in range(100):
            fmu.do_step(8 * TICK_NS)
        x, sx, y, sy = fmu.get_port(p)
    assert x > 1e-3 and y < -1e-3
    assert sx == math.floor(x / res) * res and 0 <= x - sx < res
    assert sy == math.floor(y / res) * res and 0 <= y - sy < res


# ====================================================================== the commissioning


@pytest.mark.slow
def test_cosim_run_xy_table_passes_its_checks(tmp_path: Path) -> None:
    """The shipped machine file, its chirps shortened to one 1 s sweep each (about 8 s
    simulated for both axes): exit 0, every verdict passed, both axes' mechanics measured
    at their two-inertia modes within 1 % (0.15 % measured: the 3 N m chirp keeps the
    friction's distortion small)."""
    out = tmp_path / "xy"
    short = [f"experiments.{e}.{k}={v}" for e in ("mechanics", "velocity_loop")
             for k, v in (("duration_s", 1.0), ("repeats", 1))]
    args = ["run", "xy_table", "--out", str(out), "--no-progress"]
    for item in short:
        args += ["--set", item]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["machine_type"] == "torque_axes"
    assert summary["simulated_time_s"] < 60.0
    failed = [v for v in summary["verdicts"] if not v["passed"]]
    assert failed == []
    bus = [v for v in summary["verdicts"] if v["criterion"].startswith("bus fit")]
    assert len(bus) == 2
    assert set(summary["axes"]) == {"x", "y"}
    for axis in AXES:
        p = _axis(axis)
        w_a = math.sqrt(p["k_t"] / p["J_L"])
        w_r = math.sqrt(p["k_t"] * (p["J_m"] + p["J_L"]) / (p["J_m"] * p["J_L"]))
        ol = summary["axes"][axis]["open_loop"]
        assert ol["motor_mode"]["wn_rad_s"] == pytest.approx(w_r, rel=0.01)
        assert ol["table_antiresonance"]["wn_rad_s"] == pytest.approx(w_a, rel=0.01)
        assert summary["axes"][axis]["move"]["max_following_error_m"] < 50e-6
