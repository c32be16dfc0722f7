"""The torque-equalisation (preload) controller: its eight transfer functions against the
corrected expressions of docs/physics.md §2, the C fast path against the Python path, and the
static preload torques in a closed-loop FMU run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cosim.firmware_channels import FmuFirmwareChannel
from cosim.fmu import FmuSlave
from drivers.errors import DriversError, FirmwareError
from drivers.firmware import TWO_PI, PlantSignalNames
from drivers.firmware_api import ExcitationPoint, FirmwareGains, FirmwareMode
from drivers.preload import (
    MasterSlaveFirmware,
    PreloadController,
    PreloadGains,
    equalisation_responses,
    pi_tustin_response,
    tension_torque_Nm,
)
from fmus.build import ensure_fmu

TICK_S = 125e-6
TICK_NS = 125_000
CYCLE_NS = 1_000_000
N_TICKS = 8
R = 0.002  # m/rad


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return ensure_fmu("rackpinion")


def _gains(Kp: float, Ti_s: float, **kw: float) -> FirmwareGains:
    """Firmware gains in the paper's units: feedback_scale 1 (rad/s), Ka = Kt = 1, Kp in
    N m s/rad, Ki = Kp/Ti."""
    base = {"Kp": Kp, "Ki": Kp / Ti_s, "Ka": 1.0, "Kt": 1.0, "torque_limit_Nm": 210.0,
            "feedback_scale": 1.0, "encoder_counts": 1 << 22}  # fmt: skip
    base.update(kw)
    return FirmwareGains(**base)  # type: ignore[arg-type]


# ============================================================ the eight transfer functions

# Asymmetric on purpose: with identical PIs and weights, swapped master/slave labels (the
# paper's erratum) would not show.
MASTER = (5.0, 0.010)  # Kp N m s/rad, Ti s
SLAVE = (3.0, 0.020)
PRELOAD = PreloadGains(Kp=0.1, Ti_s=0.05, K_TM=0.6, K_TS=0.4)
PERIOD = 2000  # ticks (0.25 s): lines every 4 Hz
LINES_HZ = np.array([4.0, 12.0, 36.0, 100.0, 400.0, 1200.0])
COUNTS = 2**31 - 1  # encoder increments: the quantised feedback is periodic but fine


def _corrected(M: np.ndarray, S: np.ndarray, Q: np.ndarray, ktm: float,
               kts: float) -> dict[str, np.ndarray]:  # fmt: skip
    """The eight expressions of docs/physics.md §2, written out here independently."""
    D = 1 + ktm * M * Q + kts * Q * S
    return {
        "tau1/phi_set": M * (2 * kts * Q * S + 1) / D,
        "tau1/M_T": M * Q / D,
        "tau1/phi1": -M * (kts * Q * S + 1) / D,
        "tau1/phi2": -kts * M * Q * S / D,
        "tau2/phi_set": S * (2 * ktm * M * Q + 1) / D,
        "tau2/M_T": -Q * S / D,
        "tau2/phi1": -ktm * M * Q * S / D,
        "tau2/phi2": -S * (ktm * M * Q + 1) / D,
    }


def _tustin(Kp: float, Ti: float, f: np.ndarray) -> np.ndarray:
    z = np.exp(1j * 2 * np.pi * f * TICK_S)
    return Kp + Kp / Ti * TICK_S / 2 * (z + 1) / (z - 1)


def _measure(which: str) -> tuple[np.ndarray, np.ndarray]:
    """Run the Python controller on a periodic multisine at one input; the FRF of both
    torques per unit of that input at LINES_HZ (one period after the transient: the
    equalisation loop's poles decay at ~16 1/s, so 1.25 s leaves ~1e-9)."""
    pair = MasterSlaveFirmware(_gains(*MASTER, encoder_counts=COUNTS),
                               _gains(*SLAVE, encoder_counts=COUNTS), PRELOAD)  # fmt: skip
    n_per = 6
    k = np.arange(PERIOD)
    ph = np.random.default_rng(7).uniform(0, 2 * np.pi, LINES_HZ.size)
    unit = np.sin(2 * np.pi * LINES_HZ[:, None] * k * TICK_S + ph[:, None]).sum(0)
    theta = np.zeros((2, PERIOD))
    if which in ("phi1", "phi2"):
        # a periodic angle whose backward difference is the velocity multisine
        w = 2 * np.pi * LINES_HZ[:, None]
        ang = (-np.cos(w * k * TICK_S + ph[:, None]) / w).sum(0) * 3.0
        theta[0 if which == "phi1" else 1] = ang
    u = np.empty(PERIOD)  # the input as the controller sees it
    tau = np.empty((2, PERIOD))
    prev = [None, None]
    for c in range(n_per * PERIOD // N_TICKS):
        v_set = 0.0
        pair.master.set_command(FirmwareMode.CSV)
        pair.slave.set_command(FirmwareMode.CSV, velocity_target=123.0)  # ignored: follow
        for kk in range(N_TICKS):
            i = (c * N_TICKS + kk) % PERIOD
            if which == "phi_set":
                v_set = 2.0 * unit[i]
                pair.master.velocity_target = v_set
            if which == "M_T":
                pair.set_tension_torque(7.0 + 2.0 * unit[i])
            t1, t2 = pair.tick(kk, N_TICKS, theta[0, i], theta[1, i], 0.0, 0.0)
            last = c * N_TICKS + kk >= (n_per - 1) * PERIOD
            if last:
                tau[:, i] = (t1, t2)
                if which == "phi_set":
                    u[i] = v_set
                elif which == "M_T":
                    u[i] = pair.tension_torque_Nm
                else:  # the firmware's feedback: quantised angle, backward difference
                    j = 0 if which == "phi1" else 1
                    q = math.floor(theta[j, i] * COUNTS / TWO_PI) * TWO_PI / COUNTS
                    qp = prev[j] if prev[j] is not None else q
                    u[i] = (q - qp) / TICK_S
            if which in ("phi1", "phi2"):
                j = 0 if which == "phi1" else 1
                prev[j] = math.floor(theta[j, i] * COUNTS / TWO_PI) * TWO_PI / COUNTS
    bins = np.round(LINES_HZ * PERIOD * TICK_S).astype(int)
    U = np.fft.rfft(u)[bins]
    T = np.fft.rfft(tau, axis=1)[:, bins]
    return T[0] / U, T[1] / U


@pytest.fixture(scope="module")
def measured() -> dict[str, np.ndarray]:
    out = {}
    for which in ("phi_set", "M_T", "phi1", "phi2"):
        h1, h2 = _measure(which)
        out[f"tau1/{which}"] = h1
        out[f"tau2/{which}"] = h2
    return out


def test_eight_transfer_functions_match_the_corrected_expressions(
    measured: dict[str, np.ndarray],
) -> None:
    """The implemented (discrete) controller equals the corrected expressions with M, S, Q
    Tustin-discretised at the 125 µs tick, at 4 Hz .. 1.2 kHz: relative error 1e-6 (allowing
    for the quantised angle feedback and the transient left; measured 3e-9)."""
    M, S, Q = (_tustin(*MASTER, LINES_HZ), _tustin(*SLAVE, LINES_HZ),
               _tustin(PRELOAD.Kp, PRELOAD.Ti_s, LINES_HZ))  # fmt: skip
    want = _corrected(M, S, Q, PRELOAD.K_TM, PRELOAD.K_TS)
    assert set(measured) == set(want)
    for key, h in want.items():
        assert_allclose(measured[key], h, rtol=1e-6, err_msg=key)
    # the library's version of the formulas is the same (it feeds the linear model)
    lib = equalisation_responses(M, S, Q, PRELOAD.K_TM, PRELOAD.K_TS)
    order = ("phi_set", "M_T", "phi1", "phi2")
    for row, tau in enumerate(("tau1", "tau2")):
        for col, inp in enumerate(order):
            assert_allclose(lib[:, row, col], want[f"{tau}/{inp}"], rtol=1e-13)


def test_transfer_functions_approach_the_continuous_ones(measured: dict[str, np.ndarray]) -> None:
    """Up to 100 Hz Tustin at 8 kHz differs from the continuous PIs by < 1e-3."""
    low = LINES_HZ <= 100.0
    f = LINES_HZ[low]
    M, S, Q = (pi_tustin_response(*MASTER, f, None), pi_tustin_response(*SLAVE, f, None),
               pi_tustin_response(PRELOAD.Kp, PRELOAD.Ti_s, f, None))  # fmt: skip
    want = _corrected(M, S, Q, PRELOAD.K_TM, PRELOAD.K_TS)
    for key, h in want.items():
        assert_allclose(measured[key][low], h, rtol=1e-3, err_msg=key)


def test_static_preload_gains_are_plus_and_minus_one(measured: dict[str, np.ndarray]) -> None:
    """With identical PIs and K_TM = K_TS = 0.5 (the paper's machine) the corrected τ1/M_T
    → +1 and τ2/M_T → −1 towards DC: opposite static torques. The printed eq. (12) gives
    +1, which would make M_T a net axis force; and the printed set does not describe the
    implemented controller (measured above with asymmetric gains)."""
    f0 = np.array([1e-4])
    M = S = _tustin(*MASTER, f0)
    Q = _tustin(PRELOAD.Kp, PRELOAD.Ti_s, f0)
    dc = _corrected(M, S, Q, 0.5, 0.5)
    assert dc["tau1/M_T"][0] == pytest.approx(1.0, abs=1e-4)
    assert dc["tau2/M_T"][0] == pytest.approx(-1.0, abs=1e-4)
    D = 1 + 0.5 * M * Q + 0.5 * Q * S
    assert (M * Q / D)[0] == pytest.approx(1.0, abs=1e-4)  # printed (12): same sign as τ1
    M, S, Q = (_tustin(*MASTER, LINES_HZ), _tustin(*SLAVE, LINES_HZ),
               _tustin(PRELOAD.Kp, PRELOAD.Ti_s, LINES_HZ))  # fmt: skip
    D = 1 + PRELOAD.K_TM * M * Q + PRELOAD.K_TS * Q * S
    printed_12 = M * Q / D
    assert np.all(np.abs(printed_12 - measured["tau2/M_T"]) > 0.5 * np.abs(printed_12))


# ============================================================ C fast path vs Python path


def _fast_channels(fmu: FmuSlave, g1: FirmwareGains,
                   g2: FirmwareGains) -> tuple[FmuFirmwareChannel, FmuFirmwareChannel]:  # fmt: skip
    chans = []
    for i, g in ((1, g1), (2, g2)):
        sig = PlantSignalNames(theta_m=f"theta_m{i}", omega_m=f"omega_m{i}", x_load="x_carriage",
                               v_load="v_carriage", a_load="a_carriage", x_scale="x_scale")  # fmt: skip
        ch = FmuFirmwareChannel(fmu, f"fw{i}_", signals=sig, torque_output=f"torque{i}")
        ch.set_gains(g)
        chans.append(ch)
    return chans[0], chans[1]


def _script(c: int) -> dict[str, float]:
    """Per-cycle command sequence: speed setpoint (rad/s at the motor), tension torque,
    tool force, excitation on some cycles."""
    return {
        "v": 20.0 * math.sin(c / 30.0) + (15.0 if c > 200 else 0.0),
        "M_T": 7.0 if c < 300 else 3.5,
        "F": 300.0 * math.sin(c / 7.0),
        "v2": 5.0 * math.cos(c / 11.0),  # slave's own target, used when not following
    }


_CASES: dict[str, dict] = {
    "follow": {"follow": True, "preload": True, "limit": 210.0, "exc": ExcitationPoint.TORQUE},
    "follow_velocity_exc": {"follow": True, "preload": True, "limit": 210.0,
                            "exc": ExcitationPoint.VELOCITY},
    "limited": {"follow": True, "preload": True, "limit": 9.0, "exc": ExcitationPoint.TORQUE},
    "independent": {"follow": False, "preload": True, "limit": 210.0,
                    "exc": ExcitationPoint.NONE},
    "no_preload": {"follow": True, "preload": False, "limit": 210.0,
                   "exc": ExcitationPoint.TORQUE},
}  # fmt: skip
CYCLES = 500
#: Asymmetric weights and non-default gains, so a swapped or dropped term in C shows.
_PL = PreloadGains(Kp=0.15, Ti_s=0.04, K_TM=0.6, K_TS=0.4)
_EXC_AMP = {ExcitationPoint.TORQUE: 2.0, ExcitationPoint.VELOCITY: 3.0, ExcitationPoint.NONE: 0.0}


def _fast(fmu_path: Path, case: dict) -> dict[str, np.ndarray]:
    g1 = _gains(2.5, 0.01, torque_limit_Nm=case["limit"])
    g2 = _gains(2.0, 0.012, torque_limit_Nm=case["limit"])
    rng = np.random.default_rng(5)
    rec: dict[str, list] = {"tau": [], "omega": [], "x": [], "u": [], "lim": []}
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({"fw1_enable": True, "fw2_enable": True, "pl_follow": case["follow"],
                        "pl_enable": case["preload"], "pl_Kp": _PL.Kp, "pl_Ti": _PL.Ti_s,
                        "pl_K_TM": _PL.K_TM, "pl_K_TS": _PL.K_TS})  # fmt: skip
        ch1, ch2 = _fast_channels(fmu, g1, g2)
        inp = fmu.real_port(["pl_M_T", "F_tool"] + [f"F_exc_{k + 1}" for k in range(8)])
        out = fmu.real_port(["x_tool", "pl_speed_offset"])
        for c in range(CYCLES):
            s = _script(c)
            ch1.set_command(FirmwareMode.CSV, velocity_target=s["v"], velocity_offset=0.5)
            ch2.set_command(FirmwareMode.CSV, velocity_target=s["v2"], torque_offset_Nm=0.2)
            exc = _EXC_AMP[case["exc"]] * rng.standard_normal(N_TICKS)
            if c % 3 == 0 and case["exc"] != ExcitationPoint.NONE:
                ch1.set_excitation(case["exc"], exc)
            inp.values[:2] = (s["M_T"], s["F"])
            inp.values[2:] = 50.0 * rng.standard_normal(N_TICKS)
            fmu.set_port(inp)
            ch1.write_inputs()
            ch2.write_inputs()
            fmu.do_step(CYCLE_NS)
            ch1.read_outputs()
            ch2.read_outputs()
            rec["tau"].append(np.vstack([ch1.trace[0], ch2.trace[0]]).copy())
            rec["omega"].append([ch1.actual.omega_m_rad_s, ch2.actual.omega_m_rad_s])
            rec["x"].append(fmu.get_port(out)[0])
            rec["u"].append(out.values[1])
            rec["lim"].append([ch1.actual.torque_limited, ch2.actual.torque_limited])
    return {k: np.array(v) for k, v in rec.items()}


def _python(fmu_path: Path, case: dict) -> dict[str, np.ndarray]:
    g1 = _gains(2.5, 0.01, torque_limit_Nm=case["limit"])
    g2 = _gains(2.0, 0.012, torque_limit_Nm=case["limit"])
    pair = MasterSlaveFirmware(g1, g2, _PL, follow=case["follow"],
                               preload_enabled=case["preload"])  # fmt: skip
    rng = np.random.default_rng(5)
    rec: dict[str, list] = {"tau": [], "omega": [], "x": [], "u": [], "lim": []}
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize()  # firmware off: T_m1 and T_m2 drive the motors
        inp = fmu.real_port(["T_m1", "T_m2", "F_tool"])
        sens = fmu.real_port(["theta_m1", "theta_m2", "a_carriage", "omega_m1", "omega_m2",
                              "x_tool"])  # fmt: skip
        fmu.get_port(sens)
        for c in range(CYCLES):
            s = _script(c)
            pair.master.set_command(FirmwareMode.CSV, velocity_target=s["v"], velocity_offset=0.5)
            pair.slave.set_command(FirmwareMode.CSV, velocity_target=s["v2"],
                                   torque_offset_Nm=0.2)  # fmt: skip
            exc = _EXC_AMP[case["exc"]] * rng.standard_normal(N_TICKS)
            if c % 3 == 0 and case["exc"] != ExcitationPoint.NONE:
                pair.master.exc_point, pair.master.exc = int(case["exc"]), exc
            else:
                pair.master.exc_point, pair.master.exc = 0, np.zeros(0)
            pair.set_tension_torque(s["M_T"])
            f_exc = 50.0 * rng.standard_normal(N_TICKS)
            tau = np.empty((2, N_TICKS))
            lim = [False, False]
            for k in range(N_TICKS):
                th1, th2, acc = sens.values[0], sens.values[1], sens.values[2]
                fs1, fs2 = pair.master.gains.feedback_scale, pair.slave.gains.feedback_scale
                t1, t2 = pair.tick(k, N_TICKS, th1, th2, fs1 * acc / R, fs2 * acc / R)
                lim = [lim[0] or pair.master.limited, lim[1] or pair.slave.limited]
                tau[:, k] = (t1, t2)
                inp.values[:] = (t1, t2, s["F"] + f_exc[k])
                fmu.set_port(inp)
                fmu.do_step(TICK_NS)
                fmu.get_port(sens)
            rec["tau"].append(tau)
            rec["omega"].append([sens.values[3], sens.values[4]])
            rec["x"].append(sens.values[5])
            rec["u"].append(pair.preload.u)
            rec["lim"].append(lim)
    return {k: np.array(v) for k, v in rec.items()}


@pytest.mark.parametrize("name", list(_CASES))
def test_fast_path_matches_python_path(fmu_path: Path, name: str) -> None:
    """The C preload and coupling inside the FMU against drivers.preload with the FMU as a
    torque-in plant: equal to 1e-9 (the ballscrew firmware's criterion; measured: bit for
    bit)."""
    case = _CASES[name]
    fast = _fast(fmu_path, case)
    slow = _python(fmu_path, case)
    assert np.std(fast["tau"]) > 1.0 and np.max(np.abs(fast["omega"])) > 10.0
    for key in ("tau", "omega", "x", "u"):
        scale = np.max(np.abs(fast[key]))
        assert_allclose(slow[key], fast[key], rtol=1e-9, atol=1e-12 * scale, err_msg=key)
    assert np.array_equal(slow["lim"], fast["lim"])
    if name == "limited":
        assert fast["lim"].any() and not fast["lim"].all()
    if name == "no_preload":
        assert np.all(fast["u"] == 0.0)
    else:
        assert np.max(np.abs(fast["u"])) > 0.01


# ============================================================ static preload in closed loop


def _standstill(fmu_path: Path, M_T_Nm: float, seconds: float = 4.0) -> np.ndarray:
    """Closed loop at standstill: both drives CSV, the slave following the master, the CNC's
    P position loop (Kv 1 (m/min)/mm) on the linear scale at 1 kHz with a one-cycle delay.
    Per-tick torques of the last second, shape (2, n)."""
    kv = 1000.0 / 60.0
    g = _gains(1.0, 0.010)
    taus = []
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({"fw1_enable": True, "fw2_enable": True})
        ch1, ch2 = _fast_channels(fmu, g, g)
        fmu.set("pl_M_T", M_T_Nm)
        x_latched = x_now = 0.0
        cycles = int(seconds * 1000)
        for c in range(cycles):
            ch1.set_command(FirmwareMode.CSV, velocity_target=kv * (0.0 - x_latched) / R)
            ch2.set_command(FirmwareMode.CSV)
            ch1.write_inputs()
            ch2.write_inputs()
            fmu.do_step(CYCLE_NS)
            ch1.read_outputs()
            ch2.read_outputs()
            x_latched, x_now = x_now, ch1.actual.x_scale_m
            if c >= cycles - 1000:
                taus.append(np.vstack([ch1.trace[0], ch2.trace[0]]).copy())
    return np.concatenate(taus, axis=1)


def test_ten_percent_preload_gives_plus_and_minus_seven_Nm(fmu_path: Path) -> None:
    M_T = tension_torque_Nm(10.0)
    assert M_T == 7.0
    tau = _standstill(fmu_path, M_T)
    # mean of the last second within 2 %; measured 6.99989 / -6.99989 N m
    assert np.mean(tau[0]) == pytest.approx(7.0, rel=0.02)
    assert np.mean(tau[1]) == pytest.approx(-7.0, rel=0.02)
    # and it stays there (no slow drift or limit cycle): every tick within 2 %
    assert np.all(np.abs(tau[0] - 7.0) < 0.14) and np.all(np.abs(tau[1] + 7.0) < 0.14)
    # without tension torque no preload builds up
    zero = _standstill(fmu_path, 0.0, seconds=1.0)
    assert np.max(np.abs(zero)) < 1e-6


def test_preload_rests_when_a_drive_is_in_torque_mode(fmu_path: Path) -> None:
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({"fw1_enable": True, "fw2_enable": True})
        ch1, ch2 = _fast_channels(fmu, _gains(1.0, 0.01), _gains(1.0, 0.01))
        fmu.set("pl_M_T", 7.0)
        for _ in range(20):
            ch1.set_command(FirmwareMode.CSV)
            ch2.set_command(FirmwareMode.CSV)
            ch1.write_inputs()
            ch2.write_inputs()
            fmu.do_step(CYCLE_NS)
        assert fmu.get("pl_speed_offset") != 0.0
        ch2.set_command(FirmwareMode.CST, torque_target_Nm=-1.5)
        ch2.write_inputs()
        fmu.do_step(CYCLE_NS)
        ch2.read_outputs()
        assert fmu.get("pl_speed_offset") == 0.0 and fmu.get("pl_torque_error") == 0.0
        assert np.all(ch2.trace[0] == -1.5)


# ============================================================ gains and units


def test_tension_torque_is_percent_of_rated() -> None:
    assert tension_torque_Nm(10.0) == 7.0
    assert tension_torque_Nm(2.5) == pytest.approx(1.75)
    assert tension_torque_Nm(20.0, rated_torque_Nm=50.0) == 10.0
    with pytest.raises(FirmwareError, match=r"percent = 150.0 must be in 0..100") as info:
        tension_torque_Nm(150.0)
    assert isinstance(info.value, DriversError) and isinstance(info.value, ValueError)
    with pytest.raises(FirmwareError, match="rated_torque_Nm = -70.0"):
        tension_torque_Nm(10.0, rated_torque_Nm=-70.0)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [("Kp", -0.1, "Kp = -0.1"), ("Ti_s", 0.0, "Ti_s = 0.0"), ("K_TM", float("nan"), "K_TM = nan"),
     ("K_TS", -1.0, "K_TS = -1.0")],
)  # fmt: skip
def test_bad_preload_gains_are_named(field: str, value: float, message: str) -> None:
    gains = PreloadGains(**{field: value})
    with pytest.raises(FirmwareError, match=message):
        PreloadController(gains)
    with pytest.raises(FirmwareError, match=message):
        MasterSlaveFirmware(_gains(1.0, 0.01), _gains(1.0, 0.01), gains)


def test_tension_torque_must_be_finite() -> None:
    pair = MasterSlaveFirmware(_gains(1.0, 0.01), _gains(1.0, 0.01))
    with pytest.raises(FirmwareError, match="M_T = nan"):
        pair.set_tension_torque(float("nan"))


def test_solve_closes_the_algebraic_loop() -> None:
    """u from solve() is the PI output of the error it produces (u = Kp·e + I_new)."""
    pl = PreloadController(PreloadGains(Kp=0.3, Ti_s=0.02, K_TM=0.7, K_TS=0.3))
    pl.integrator, pl.e_prev = 0.8, -1.5
    a1, b1, a2, b2, M_T = 4.0, 2.5, -3.0, 1.5, 7.0
    u = pl.solve(M_T, a1, b1, a2, b2, TICK_S)
    tau1, tau2 = a1 + b1 * u, a2 - b2 * u
    e = M_T - (0.7 * tau1 - 0.3 * tau2)
    assert pl.e == pytest.approx(e, rel=1e-12)
    ki = 0.3 / 0.02
    assert u == pytest.approx(0.3 * e + 0.8 + ki * TICK_S / 2 * (e - 1.5), rel=1e-12)
    pl.commit(frozen=True, dt_s=TICK_S)
    assert pl.integrator == 0.8 and pl.e_prev == pl.e  # frozen: integral kept
    pl.commit(frozen=False, dt_s=TICK_S)
    assert pl.integrator == pytest.approx(0.8 + ki * TICK_S / 2 * 2 * e, rel=1e-12)
