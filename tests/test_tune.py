"""``cosim tune``: the proposal's margins, recomputed here from the confirmation run's raw
traces with scipy and python-control alone, against the bounds; the refusals; a harder
plant; the gains files read back as a user and a CANopen master read them.

The runs use the shipped ballscrew (the textbook's gains Kp 700, Ki 500 and acceleration
feedback 1/ω0 are its machine file's) and the X–Y table, on the in-process bus with the
firmware in the FMU.
"""

from __future__ import annotations

import json
import math
import struct
import tomllib
import warnings
from pathlib import Path

import control as ct
import numpy as np
import pytest
from scipy import signal

from cosim.analysis.loop_tuning import (
    MarginBounds,
    TuningError,
    current_loop_tf,
    loop_margins,
    pi_tf,
)
from cosim.cli import main
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.tuning import TRACES_FILE, TuneOptions, run_tune
from cosim.commissioning.tuning_files import concise_dcf
from cosim.machines import load_machine
from drivers.od import DataType

QUIET = ["output.rerun=false", "output.bus_log=false"]
BOUNDS = MarginBounds()  # 45°, 6 dB, Ms 2


@pytest.fixture(scope="module")
def ballscrew(tmp_path_factory: pytest.TempPathFactory) -> tuple[CommissioningResult, Path]:
    out = tmp_path_factory.mktemp("tune") / "ballscrew"
    sc = load_machine("ballscrew", QUIET)
    return run_tune(sc, out, TuneOptions(), progress=False), out


def _traces(out: Path, axis: str = "x") -> dict[str, np.ndarray]:
    with np.load(out / "confirmation" / TRACES_FILE) as d:
        return {k.split("/", 1)[1]: d[k] for k in d.files if k.startswith(f"{axis}/")}


def _h1(u: np.ndarray, y: np.ndarray, fs: float, band: tuple[float, float], sweeps: int = 1
        ) -> tuple[np.ndarray, np.ndarray]:
    """H1 with 1 s Welch segments; a record of several sweeps (the axis traversing forth and
    back) is taken apart at its sweep boundaries and the spectra summed."""
    n = round(fs)  # 1 s segments: 1 Hz lines
    m = u.size // sweeps
    puu = puy = 0.0
    for k in range(0, u.size, m):
        f, a = signal.welch(u[k:k + m], fs, nperseg=n, detrend="linear")
        _, b = signal.csd(u[k:k + m], y[k:k + m], fs, nperseg=n, detrend="linear")
        puu, puy = puu + a, puy + b
    keep = (f >= band[0]) & (f <= band[1])
    return f[keep], (puy / puu)[keep]


def _ct_margins(f: np.ndarray, L: np.ndarray) -> tuple[float, float, float]:
    """(phase margin °, gain margin dB, Ms) by python-control from an FRD."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, sm, *_ = ct.stability_margins(ct.frd(L, 2 * np.pi * f))
    return float(pm), 20 * math.log10(gm), 1.0 / float(sm)


def _velocity_loop_from_traces(out: Path, axis: str = "x") -> tuple[np.ndarray, np.ndarray]:
    """The open velocity loop from the chirp on the set-point and the torque it drove:
    T/r = K/(1 + L) with K the drive's PI (Tustin, as the firmware), Ka and Kt."""
    tr = _traces(out, axis)
    tick = float(tr["tick_s"])
    sc = load_machine("ballscrew", QUIET)
    g = sc.drive.gains
    f, H = _h1(tr["velocity_excitation"], tr["velocity_torque_Nm"], 1 / tick, (15.0, 2850.0),
               int(tr["velocity_sweeps"]))
    Kp, Ki = float(tr["Kp"]), float(tr["Ki"])
    C = ct.c2d(ct.tf([Kp, Ki], [1.0, 0.0]), tick, method="tustin") * g.Ka * g.Kt
    K = np.array([complex(C(np.exp(2j * np.pi * fk * tick))) for fk in f])
    return f, K / H - 1.0


def test_confirmed_velocity_loop_margins_meet_the_bounds(
        ballscrew: tuple[CommissioningResult, Path]) -> None:
    result, out = ballscrew
    assert result.ok, [v.criterion for v in result.verdicts if not v.passed]
    pm, gm, ms = _ct_margins(*_velocity_loop_from_traces(out))
    assert pm >= BOUNDS.pm_deg and gm >= BOUNDS.gm_dB and ms <= BOUNDS.ms, (pm, gm, ms)
    # ... and they are the margins the tuner predicted from the torque-chirp FRF: within
    # 1° and 0.5 dB and 2 % of Ms (python-control interpolates the FRD its own way).
    pred = result.summary["axes"]["x"]["proposal"]["predicted"]
    assert pm == pytest.approx(pred["pm_deg"], abs=1.0)
    assert gm == pytest.approx(pred["gm_dB"], abs=0.5)
    assert ms == pytest.approx(pred["ms"], rel=0.02)


def test_confirmed_position_loop_margins_meet_the_bounds(
        ballscrew: tuple[CommissioningResult, Path]) -> None:
    result, out = ballscrew
    tr = _traces(out)
    cycle = float(tr["cycle_s"])
    f, T = _h1(tr["position_demand_m"], tr["position_actual_m"], 1 / cycle, (4.0, 150.0))
    pm, gm, ms = _ct_margins(f, T / (1.0 - T))
    assert pm >= BOUNDS.pm_deg and gm >= BOUNDS.gm_dB and ms <= BOUNDS.ms, (pm, gm, ms)
    pl = result.summary["axes"]["x"]["position_loop"]
    assert pl["Kv_1_s"] > pl["file_Kv_1_s"]  # 50 1/s in the machine file
    assert pm == pytest.approx(pl["predicted"]["pm_deg"], abs=3.0)
    # The closed position loop does not resonate: at most 0.4 dB.
    assert float(np.max(np.abs(T))) <= 10 ** (0.4 / 20)


def test_prediction_at_the_machine_files_gains_matches_its_measurement(
        ballscrew: tuple[CommissioningResult, Path]) -> None:
    """The loop model (the 8 kHz PI, the sampled velocity, one tick of delay) against the
    closed loop measured at the textbook's gains: 0.5°, 1 dB, 2 % of Ms."""
    fl = ballscrew[0].summary["axes"]["x"]["file_velocity_loop"]
    p, m = fl["predicted"], fl["measured"]
    assert p["pm_deg"] == pytest.approx(m["pm_deg"], abs=0.5)
    assert p["gm_dB"] == pytest.approx(m["gm_dB"], abs=1.0)
    assert p["ms"] == pytest.approx(m["ms"], rel=0.02)
    assert p["crossover_Hz"] == pytest.approx(m["crossover_Hz"], rel=0.02)


def test_the_move_at_the_proposal_meets_its_window(
        ballscrew: tuple[CommissioningResult, Path]) -> None:
    a = ballscrew[0].summary["axes"]["x"]
    sc = load_machine("ballscrew", QUIET)
    assert a["move"]["max_following_error_m"] < sc.drive.following_error_window_m
    assert a["move"]["overshoot_m"] <= sc.experiments.move.settle_tolerance_m
    assert a["step"]["overshoot_percent"] < 10.0


def test_gains_files_read_back(ballscrew: tuple[CommissioningResult, Path]) -> None:
    import canopen

    result, out = ballscrew
    p = result.summary["axes"]["x"]["proposal"]
    frag = tomllib.loads((out / "gains.toml").read_text(encoding="utf-8"))
    assert frag["drive"]["gains"]["Kp"] == p["Kp"]
    assert frag["drive"]["gains"]["Ki"] == p["Ki"]
    assert frag["experiments"]["active_damping"]["omega0_rad_s"] == pytest.approx(
        1 / p["acc_gain_s"])
    # The fragment is a machine file's: loading the machine with it gives the gains.
    sets = [f"drive.gains.Kp={frag['drive']['gains']['Kp']}",
            f"drive.gains.Ki={frag['drive']['gains']['Ki']}",
            f"experiments.move.Kv_1_s={frag['experiments']['move']['Kv_1_s']}"]
    sc = load_machine("ballscrew", QUIET + sets)
    assert sc.drive.gains.Kp == p["Kp"]
    # The DCF, as canopen reads a device configuration file.
    od = canopen.import_od(str(out / "x.dcf"))
    assert od.node_id == 1
    assert od[0x2000][1].value == pytest.approx(p["Kp"], rel=1e-6)
    assert od[0x2000][2].value == pytest.approx(p["Ki"], rel=1e-6)
    assert od[0x2000][5].value == pytest.approx(p["acc_gain_s"], rel=1e-6)
    # The concise DCF: three REAL32 writes to 0x2000.
    raw = (out / "x.cdcf").read_bytes()
    assert struct.unpack_from("<I", raw)[0] == 3
    index, sub, size = struct.unpack_from("<HBI", raw, 4)
    assert (index, sub, size) == (0x2000, 1, 4)
    assert struct.unpack_from("<f", raw, 11)[0] == pytest.approx(p["Kp"], rel=1e-6)
    assert len(raw) == 4 + 3 * (7 + 4)


def test_concise_dcf_golden_bytes() -> None:
    raw = concise_dcf([(0x2000, 1, DataType.REAL32, 1.0), (0x6060, 0, DataType.INTEGER8, 9)])
    assert raw.hex() == ("02000000" "002001" "04000000" "0000803f"
                         "606000" "01000000" "09")


def test_a_lower_anti_resonance_gets_a_lower_position_gain(
        ballscrew: tuple[CommissioningResult, Path], tmp_path: Path) -> None:
    """Screw stiffness k_t × 0.4: the anti-resonance ω_a = √(k_t/J_L) drops from 1261.5 to
    797.9 rad/s. The table follows the motor over a narrower band: the load-velocity
    bandwidth and the position gain Kv fall, and the move's following error grows. The
    velocity gain Kp does not fall: the loop on the motor's velocity crosses over above the
    resonance, where the motor moves its own inertia, less of the table's the softer the
    screw."""
    sc = load_machine("ballscrew", [*QUIET, "plant.k_t=167.26"])
    assert math.sqrt(167.26 / 2.6274e-4) == pytest.approx(797.9, abs=0.5)
    harder = run_tune(sc, tmp_path / "harder", TuneOptions(), progress=False)
    assert harder.ok, [v.criterion for v in harder.verdicts if not v.passed]
    a, b = ballscrew[0].summary["axes"]["x"], harder.summary["axes"]["x"]
    assert b["position_loop"]["Kv_1_s"] < 0.9 * a["position_loop"]["Kv_1_s"]
    assert b["load_bandwidth_confirmed_Hz"] < 0.8 * a["load_bandwidth_confirmed_Hz"]
    assert b["move"]["max_following_error_m"] > a["move"]["max_following_error_m"]


def test_a_slower_current_loop_gets_a_lower_velocity_gain(
        ballscrew: tuple[CommissioningResult, Path], tmp_path: Path) -> None:
    """A current loop of 50 µs (a Tustin lag in the firmware) adds phase lag at the
    crossover: a lower Kp and crossover meet the same bounds."""
    sc = load_machine("ballscrew", [*QUIET, "drive.gains.current_tau_s=5e-5"])
    slower = run_tune(sc, tmp_path / "slower", TuneOptions(loop="velocity"), progress=False)
    assert slower.ok, [v.criterion for v in slower.verdicts if not v.passed]
    a, b = ballscrew[0].summary["axes"]["x"], slower.summary["axes"]["x"]
    assert b["proposal"]["Kp"] < 0.8 * a["proposal"]["Kp"]
    assert (b["velocity_loop_confirmed"]["crossover_Hz"]
            < 0.8 * a["velocity_loop_confirmed"]["crossover_Hz"])


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--ms", "1.05", ("no velocity-loop crossover in 22..1900 Hz meets phase margin >= 45°, "
                     "gain margin >= 6 dB, Ms <= 1.05")),
    ("--pm", "88", "no position gain Kv in 0.1..10000 1/s meets phase margin >= 88°"),
])
def test_bounds_it_cannot_meet_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           option: str, value: str, message: str) -> None:
    out = tmp_path / "strict"
    code = main(["tune", "ballscrew", option, value, "--no-progress", "--out", str(out),
                 *(x for s in QUIET for x in ("--set", s))])
    text = capsys.readouterr().out
    assert code == 1
    assert message in text and "relax the bounds" in text
    assert not (out / "gains.toml").exists() and not (out / "x.dcf").exists()
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["ok"] is False and summary["status"] == "complete"
    assert message in summary["axes"]["x"]["error"]
    assert "No gains files were written" in (out / "report.md").read_text(encoding="utf-8")


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--ms", "0.9", "ms = 0.9 must be finite and > 1"),
    ("--pm", "95", "pm_deg = 95.0 must be finite and in (0, 90)"),
    ("--gm", "-1", "gm_dB = -1.0 must be finite and > 0"),
    ("--peak", "-1", "max_load_peak"),
])
def test_invalid_bounds_are_refused_before_anything_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, value: str,
        message: str) -> None:
    out = tmp_path / "bad"
    assert main(["tune", "ballscrew", option, value, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_a_machine_type_without_a_tuner_is_refused(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tune", "pressbrake", "--out", str(tmp_path / "pb")]) == 2
    err = capsys.readouterr().err
    assert "machine.type = 'pressbrake' has no tuner" in err and "ballscrew" in err


def test_two_axes_get_one_proposal_each(tmp_path: Path) -> None:
    sc = load_machine("xy_table", QUIET)
    result = run_tune(sc, tmp_path / "xy", TuneOptions(loop="both"), progress=False)
    assert result.ok, [v.criterion for v in result.verdicts if not v.passed]
    axes = result.summary["axes"]
    assert set(axes) == {"x", "y"}
    # Y is 1.5× heavier on a softer screw (ω_a 872.5 against 1261.5 rad/s): as on the softer
    # ballscrew, its table follows over a narrower band and it gets the lower Kv.
    x, y = axes["x"], axes["y"]
    assert y["load_bandwidth_confirmed_Hz"] < 0.8 * x["load_bandwidth_confirmed_Hz"]
    assert y["position_loop"]["Kv_1_s"] < x["position_loop"]["Kv_1_s"]
    # Friction (X 40 N, Y 60 N) does not bend the plant: measured while traversing, the
    # prediction at the machine file's gains meets its closed-loop measurement within 1°.
    for a in (x, y):
        fl = a["file_velocity_loop"]
        assert fl["predicted"]["pm_deg"] == pytest.approx(fl["measured"]["pm_deg"], abs=1.0)
    for name in ("x", "y"):
        assert (tmp_path / "xy" / f"{name}.dcf").is_file()
        assert (tmp_path / "xy" / f"{name}.cdcf").stat().st_size == 4 + 3 * 11


# ----------------------------------------------------------------- the loop algebra


def test_pi_is_the_tustin_discretisation() -> None:
    tick = 125e-6
    a = pi_tf(700.0, 500.0, tick)
    b = ct.c2d(ct.tf([700.0, 500.0], [1.0, 0.0]), tick, method="tustin")
    z = np.exp(2j * np.pi * np.array([1.0, 100.0, 3000.0]) * tick)
    assert np.allclose(a(z), b(z), rtol=1e-12)
    lag = current_loop_tf(0.887, 2e-4, tick)
    c = ct.c2d(ct.tf([0.887], [2e-4, 1.0]), tick, method="tustin")
    assert np.allclose(lag(z), c(z), rtol=1e-12)


def test_loop_margins_match_python_control_on_a_model() -> None:
    """A PI on an inertia with one tick of delay, discretised: the margins read from its
    frequency response agree with python-control's on the transfer function."""
    tick = 125e-6
    plant = ct.c2d(ct.tf([1.0], [7.7e-4, 0.0]), tick) * ct.tf([1.0], [1.0, 0.0], tick)
    L = pi_tf(2.0, 300.0, tick) * plant
    f = np.arange(5.0, 3500.0, 1.0)
    m = loop_margins(f, L(np.exp(2j * np.pi * f * tick)))
    gm, pm, sm, *_ = ct.stability_margins(L)
    assert m.pm_deg == pytest.approx(pm, abs=0.05)
    assert m.gm_dB == pytest.approx(20 * math.log10(gm), abs=0.05)
    assert m.ms == pytest.approx(1 / sm, rel=1e-3)


def test_a_loop_still_above_0_dB_at_the_top_of_the_band_has_no_certified_gain_margin() -> None:
    f = np.linspace(10.0, 100.0, 91)
    L = 100.0 / (1j * f / 10.0)  # |L| = 10 at the top: its margin lies above the band
    m = loop_margins(f, L)
    assert m.gm_dB <= 0.0 and m.violations(BOUNDS)


def test_margin_bounds_are_checked() -> None:
    with pytest.raises(TuningError, match="Ms < 1 is impossible"):
        MarginBounds(ms=0.5)
    with pytest.raises(TuningError, match="pm_deg = nan"):
        MarginBounds(pm_deg=math.nan)
