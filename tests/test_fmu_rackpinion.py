"""The rack-and-pinion FMU: glue checks, plant physics against its linearisation (docs/physics.md
§2), the modal table, the backlash dead zone and parameter errors."""

from __future__ import annotations

import math
from pathlib import Path

import control as ct
import numpy as np
import pytest
from fmpy.validation import validate_fmu
from numpy.testing import assert_allclose

from cosim.analysis.rackpinion_model import PLANT_OUTPUTS, ModeRow, RackPinionParameters, plant_ss
from cosim.errors import FmuCallError
from cosim.firmware_channels import FmuFirmwareChannel
from cosim.fmu import FmuSlave
from drivers.firmware import PlantSignalNames
from drivers.firmware_api import FirmwareGains, FirmwareMode
from fmus.build import FMUS_DIR, ensure_fmu

TICK_NS = 125_000
TICK_S = 125e-6
CYCLE_NS = 1_000_000
REFERENCE = FMUS_DIR / "rackpinion" / "reference"
R = 0.002  # m/rad, docs/physics.md §2


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return ensure_fmu("rackpinion")


def _multisine(freqs: tuple[float, ...], amp: float, n: int, seed: int) -> np.ndarray:
    t = np.arange(n) * TICK_S
    ph = np.random.default_rng(seed).uniform(0, 2 * np.pi, len(freqs))
    return amp * np.sin(2 * np.pi * np.array(freqs)[:, None] * t + ph[:, None]).sum(axis=0)


def _inputs(n: int) -> np.ndarray:
    return np.column_stack([
        _multisine((20.0, 35.0, 50.0, 120.0), 2.0, n, 1),
        _multisine((25.0, 33.0, 70.0, 200.0), 2.0, n, 2),
        _multisine((30.0, 36.0, 80.0, 300.0), 100.0, n, 3),
    ])  # fmt: skip


def _run_open_loop(fmu: FmuSlave, u: np.ndarray, names: list[str]) -> np.ndarray:
    """T_m1, T_m2, F_tool held over each tick (firmware off); ``names`` after each tick."""
    pin = fmu.real_port(["T_m1", "T_m2", "F_tool"])
    pout = fmu.real_port(names)
    out = np.empty((u.shape[0], len(names)))
    for k in range(u.shape[0]):
        pin.values[:] = u[k]
        fmu.set_port(pin)
        fmu.do_step(TICK_NS)
        out[k] = fmu.get_port(pout)
    return out


def _zoh_response(p: RackPinionParameters, u: np.ndarray) -> np.ndarray:
    """Exact ZOH discretisation of the python-control plant, outputs PLANT_OUTPUTS."""
    sysd = ct.sample_system(plant_ss(p), TICK_S, method="zoh")
    x = np.zeros(sysd.nstates)
    y = np.empty((u.shape[0], sysd.noutputs))
    for k in range(u.shape[0]):
        x = sysd.A @ x + sysd.B @ u[k]
        y[k] = sysd.C @ x + sysd.D @ u[k]
    return y


# ====================================================================== build and defaults


def test_fmu_validates_with_no_problems(fmu_path: Path) -> None:
    assert validate_fmu(str(fmu_path)) == []


def test_defaults_are_the_table2_plant(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        expected = RackPinionParameters().fmu_parameters()
        assert expected["n_modes"] == 2
        for name, value in expected.items():
            assert fmu.get(name) == pytest.approx(value, rel=1e-15), name
        # docs/physics.md §2 numbers, independent of the model module
        assert fmu.get("J_m1") / fmu.get("r_pinion") ** 2 == pytest.approx(625.0)
        assert fmu.get("k_mesh2") / fmu.get("k_mesh1") == pytest.approx(0.95)
        assert math.sqrt(fmu.get("mode2_k") / fmu.get("mode2_m")) / (2 * math.pi) == (
            pytest.approx(32.0, rel=1e-12)
        )
        assert fmu.get("fw1_enable") is False and fmu.get("pl_Kp") == 0.1
        assert fmu.get("pl_Ti") == 0.05 and fmu.get("tick") == TICK_S


# ====================================================================== open-loop physics


def test_open_loop_matches_zoh_linearization(fmu_path: Path) -> None:
    """RK4 (one sub-step per tick) vs the exact ZOH discretisation of the python-control
    plant: 1e-6 of each signal's peak (measured ~1e-7); the scale within one quantum."""
    n = 1600  # 0.2 s
    u = _inputs(n)
    names = list(PLANT_OUTPUTS)
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        got = _run_open_loop(fmu, u, names + ["torque1", "torque2", "tr_F_tool_1"])
    want = _zoh_response(RackPinionParameters(), u)
    for j, name in enumerate(names):
        peak = np.abs(want[:, j]).max()
        assert peak > 0, name
        if name == "x_scale":
            assert np.all(want[:, j] - got[:, j] >= -1e-6 * peak)
            assert np.all(want[:, j] - got[:, j] < 1e-9 + 1e-6 * peak)
        else:
            assert_allclose(got[:, j], want[:, j], rtol=0, atol=1e-6 * peak, err_msg=name)
    # the held inputs come back unchanged
    assert_allclose(got[:, -3:], u, rtol=0, atol=0)


def test_open_loop_matches_stored_reference(fmu_path: Path) -> None:
    ref = np.loadtxt(REFERENCE / "open_loop_multisine.csv", delimiter=",", skiprows=1)
    header = (REFERENCE / "open_loop_multisine.csv").read_text().splitlines()[0].split(",")
    stored = header[4:]
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        got = _run_open_loop(fmu, ref[:, 1:4], stored)
    for j, name in enumerate(stored):
        peak = np.abs(ref[:, 4 + j]).max()
        assert_allclose(got[:, j], ref[:, 4 + j], rtol=0, atol=1e-6 * peak, err_msg=name)


def test_static_force_balance(fmu_path: Path) -> None:
    """Both motors hold opposite torques of 7 N m: the pinions push the rack with +-3500 N,
    deflected by F/k_i, and the carriage does not move (physics of the preload)."""
    n = 24000  # 3 s: the mesh and ram modes ring down (ζ 2-3 %), guideway b damps x_c
    u = np.zeros((n, 3))
    u[:, 0], u[:, 1] = 7.0, -7.0
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        got = _run_open_loop(fmu, u, ["F_mesh1", "F_mesh2", "theta_m1", "theta_m2",
                                      "x_carriage", "v_carriage"])  # fmt: skip
    f1, f2, th1, th2, xc, vc = got[-1]
    assert f1 == pytest.approx(7.0 / R, rel=1e-4)
    assert f2 == pytest.approx(-7.0 / R, rel=1e-4)
    assert R * th1 - xc == pytest.approx(3500.0 / 30e6, rel=1e-4)
    assert R * th2 - xc == pytest.approx(-3500.0 / 28.5e6, rel=1e-4)
    assert abs(vc) < 1e-9


# ====================================================================== modal table


def _table8() -> tuple[ModeRow, ...]:
    """Eight distinct rows, so a mix-up of any row or column shows."""
    rows = []
    for j in range(8):
        f = 28.0 + 9.0 * j
        m = 300.0 + 170.0 * j
        rows.append(ModeRow(m, m * (2 * np.pi * f) ** 2, 0.015 + 0.004 * j,
                            1.0 - 0.11 * j, 0.9 - 0.13 * j))  # fmt: skip
    return tuple(rows)


@pytest.mark.parametrize("n_rows", [8, 0])
def test_full_modal_table_loads(fmu_path: Path, n_rows: int) -> None:
    """All eight rows (or none: F_tool then acts on the carriage) against the model."""
    p = RackPinionParameters(modes=_table8()[:n_rows])
    n = 1200
    u = _inputs(n)
    names = ["x_tool", "a_tool", "x_carriage", "omega_m1"]
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(p.fmu_parameters())
        assert fmu.get("n_modes") == n_rows
        got = _run_open_loop(fmu, u, names)
    want = _zoh_response(p, u)[:, [PLANT_OUTPUTS.index(nm) for nm in names]]
    for j, name in enumerate(names):
        peak = np.abs(want[:, j]).max()
        assert_allclose(got[:, j], want[:, j], rtol=0, atol=1e-6 * peak, err_msg=name)
    # and the table matters: the default table gives another tool-tip response
    default = _zoh_response(RackPinionParameters(), u)[:, PLANT_OUTPUTS.index("x_tool")]
    assert np.abs(default - want[:, 0]).max() > 0.1 * np.abs(want[:, 0]).max()


def _free_tool_vibration(fmu_path: Path, k: float, m: float = 1000.0,
                         zeta: float = 0.03) -> float:  # fmt: skip
    """Damped frequency (Hz) of a tool-tip-only mode after a one-tick F_tool kick, from the
    zero crossings of x_tool − x_carriage (= φ_tip·q for this one-row table)."""
    n = 2400
    params = {"n_modes": 1, "mode1_m": m, "mode1_k": k, "mode1_zeta": zeta,
              "mode1_phi_tip": 1.0, "mode1_phi_carriage": 0.0}  # fmt: skip
    u = np.zeros((n, 3))
    u[0, 2] = 500.0
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(params)
        got = _run_open_loop(fmu, u, ["x_tool", "x_carriage"])
    q = got[:, 0] - got[:, 1]
    t = (np.arange(n) + 1) * TICK_S
    s = np.sign(q[4:])
    idx = np.flatnonzero(s[:-1] != s[1:]) + 4
    tc = t[idx] - q[idx] * (t[idx + 1] - t[idx]) / (q[idx + 1] - q[idx])
    return float(0.5 / np.mean(np.diff(tc)))


def test_mode_stiffness_moves_the_tool_tip_resonance_as_sqrt_k_over_m(fmu_path: Path) -> None:
    m, zeta = 1000.0, 0.03
    k0 = m * (2 * np.pi * 32.0) ** 2
    f = {scale: _free_tool_vibration(fmu_path, scale * k0, m, zeta) for scale in (1.0, 2.0, 4.0)}
    # f_d = sqrt(k/m)·sqrt(1 − ζ²)/2π; crossings interpolated on 125 µs samples: 0.1 %
    assert f[1.0] == pytest.approx(32.0 * math.sqrt(1 - zeta**2), rel=1e-3)
    assert f[2.0] / f[1.0] == pytest.approx(math.sqrt(2.0), rel=1e-3)
    assert f[4.0] / f[1.0] == pytest.approx(2.0, rel=1e-3)


# ====================================================================== backlash


def _fast_channels(fmu: FmuSlave, gains: FirmwareGains) -> list[FmuFirmwareChannel]:
    chans = []
    for i in (1, 2):
        sig = PlantSignalNames(theta_m=f"theta_m{i}", omega_m=f"omega_m{i}", x_load="x_carriage",
                               v_load="v_carriage", a_load="a_carriage", x_scale="x_scale")  # fmt: skip
        ch = FmuFirmwareChannel(fmu, f"fw{i}_", signals=sig, torque_output=f"torque{i}")
        ch.set_gains(gains)
        chans.append(ch)
    return chans


_GAINS = FirmwareGains(Kp=2.5, Ki=250.0, Ka=1.0, Kt=1.0, torque_limit_Nm=210.0,
                       feedback_scale=1.0, encoder_counts=1 << 22)  # fmt: skip


def _reversing_run(fmu_path: Path, backlash_m: float, M_T_Nm: float) -> dict[str, np.ndarray]:
    """Both drives in CSV, the slave following a reversing speed setpoint (±1 mm/s at the
    rack, 0.5 Hz) for 4 s; per-tick mesh deflections r·θ_i − x_c and forces."""
    params = {"fw1_enable": True, "fw2_enable": True, "backlash1": backlash_m,
              "backlash2": backlash_m}  # fmt: skip
    cycles = 4000
    rec: dict[str, list[np.ndarray]] = {"d1": [], "d2": [], "F1": [], "F2": []}
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize(params)
        ch1, ch2 = _fast_channels(fmu, _GAINS)
        fmu.set("pl_M_T", M_T_Nm)
        out = fmu.real_port(["theta_m1", "theta_m2", "x_carriage", "F_mesh1", "F_mesh2"])
        for c in range(cycles):
            v_rack = 1e-3 * math.sin(2 * math.pi * 0.5 * c * 1e-3)
            ch1.set_command(FirmwareMode.CSV, velocity_target=v_rack / R)
            ch2.set_command(FirmwareMode.CSV)
            ch1.write_inputs()
            ch2.write_inputs()
            fmu.do_step(CYCLE_NS)
            ch1.read_outputs()
            ch2.read_outputs()
            if c >= 1000:  # after the first second: preload settled
                th1, th2, xc, f1, f2 = fmu.get_port(out)
                rec["d1"].append(np.array([R * th1 - xc]))
                rec["d2"].append(np.array([R * th2 - xc]))
                rec["F1"].append(np.array([f1]))
                rec["F2"].append(np.array([f2]))
    return {k: np.concatenate(v) for k, v in rec.items()}


def test_backlash_without_preload_shows_lost_motion(fmu_path: Path) -> None:
    w = 40e-6  # m, dead zone per pinion
    k = (30e6, 28.5e6)
    free = _reversing_run(fmu_path, w, 0.0)
    for d, f, k_i in ((free["d1"], free["F1"], k[0]), (free["d2"], free["F2"], k[1])):
        gap = f == 0.0
        # in the gap the pinion transmits nothing, and each reversal carries it across the
        # whole gap: the motors move w relative to the carriage before it follows
        assert np.mean(gap) > 0.05
        assert np.ptp(d[gap]) > 0.95 * w
        # beyond the gap only the elastic deflection F/k of either flank adds (~4 µm here)
        assert np.ptp(d) - np.ptp(f) / k_i == pytest.approx(w, rel=0.02)
    # with 10 % preload (7 N m) both pinions stay on opposite flanks: the deflection only
    # breathes elastically with the force, no lost motion
    held = _reversing_run(fmu_path, w, 7.0)
    assert np.all(held["F1"] > 2000.0) and np.all(held["F2"] < -2000.0)
    for d, f, k_i in ((held["d1"], held["F1"], k[0]), (held["d2"], held["F2"], k[1])):
        assert np.ptp(d) == pytest.approx(np.ptp(f) / k_i, rel=0.05)
        assert np.ptp(d) < 0.2 * w


def test_backlash_zero_has_no_dead_zone(fmu_path: Path) -> None:
    """Without backlash a small deflection already transmits k·d (the linear branch)."""
    u = np.zeros((8, 3))
    u[:, 0] = 1e-3  # N m: tiny torque, deflection ~1.7e-11 m
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        got = _run_open_loop(fmu, u, ["F_mesh1", "theta_m1", "x_carriage"])
    assert got[-1, 0] > 0.0
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({"backlash1": 1e-6})
        got_bl = _run_open_loop(fmu, u, ["F_mesh1"])
    assert np.all(got_bl[:, 0] == 0.0)  # inside the gap: nothing


# ====================================================================== errors


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("m_carriage", -1.0, r"m_carriage = -1 must be > 0"),
        ("J_m2", 0.0, r"J_m2 = 0 must be > 0"),
        ("mode2_m", -5.0, r"mode2_m = -5 must be > 0"),
        ("mode1_k", 0.0, r"mode1_k = 0 must be > 0"),
        ("mode2_zeta", -0.01, r"mode2_zeta = -0.01 must be >= 0"),
        ("n_modes", 9, r"n_modes = 9 must be in 0..8"),
        ("backlash1", -1e-6, r"backlash1 = -1e-06 must be >= 0"),
        ("fw2_Kp", -1.0, r"fw2_Kp = -1 must be >= 0"),
        ("pl_Ti", 0.0, r"pl_Ti = 0 must be > 0"),
        ("pl_K_TS", -0.5, r"pl_K_TS = -0.5 must be >= 0"),
        ("k_mesh1", 1e12, r"too fast for an RK4 sub-step"),
    ],
)
def test_bad_parameter_named_at_exit_initialization(
    fmu_path: Path, name: str, value: float, message: str
) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.set(name, value)
        fmu.enter_initialization()
        with pytest.raises(FmuCallError, match=rf"fmi2ExitInitializationMode.*{message}"):
            fmu.exit_initialization()


def test_unused_modal_rows_are_not_checked(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({"mode5_m": -1.0})  # n_modes = 2: row 5 is not in use
        fmu.do_step(CYCLE_NS)


@pytest.mark.parametrize("name", ["F_tool", "T_m2", "F_exc_3", "pl_M_T", "fw1_velocity_target"])
def test_nan_input_is_refused(fmu_path: Path, name: str) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        with pytest.raises(FmuCallError, match=rf"{name} = nan is not finite"):
            fmu.set(name, float("nan"))
        assert fmu.failed


def test_tunable_gain_checked_when_set(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        fmu.set("pl_Kp", 0.2)
        assert fmu.get("pl_Kp") == 0.2
        with pytest.raises(FmuCallError, match="pl_Kp = -0.1 must be >= 0"):
            fmu.set("pl_Kp", -0.1)


def test_fixed_parameter_after_initialization_is_refused(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()
        with pytest.raises(FmuCallError, match="mode1_k is a fixed parameter"):
            fmu.set("mode1_k", 1e7)


def test_unknown_slave_mode_named(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({"fw1_enable": True, "fw2_enable": True})
        fmu.set("fw2_mode", 4)
        with pytest.raises(FmuCallError, match="fw2_mode = 4 is not a firmware mode"):
            fmu.do_step(CYCLE_NS)


def test_follow_needs_a_csv_master(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({"fw1_enable": True, "fw2_enable": True})
        fmu.set("fw1_mode", int(FirmwareMode.CSP))
        fmu.set("fw2_mode", int(FirmwareMode.CSV))
        with pytest.raises(FmuCallError, match=r"fw1_mode = 8 \(CSP\) with pl_follow"):
            fmu.do_step(CYCLE_NS)
    with FmuSlave(fmu_path) as fmu:  # without following it is allowed
        fmu.initialize({"fw1_enable": True, "fw2_enable": True, "pl_follow": False})
        fmu.set("fw1_mode", int(FirmwareMode.CSP))
        fmu.set("fw2_mode", int(FirmwareMode.CSV))
        fmu.do_step(CYCLE_NS)
