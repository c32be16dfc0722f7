"""A user's own machine: a torque-in FMU that this project's build did not make, commissioned
through ``cosim run my_machine.toml`` from a machine file, as the README's "Commission your
own machine" describes it.

The plants are the hand-written FMI 2.0 FMUs of ``tests/user_plant_fmu.py`` (their own C
glue, Modelica-style variable names, no firmware inside: the Python firmware path drives
them). Their parameters are known, so every measured figure is compared against the
python-control model of a two-inertia axis with those parameters and the same 8 kHz
controller, with the ballscrew's tolerances: motor mode ω_n within 1 %, ζ within 10 %,
anti-resonance within 1 %, the closed velocity loop within 0.5 % (ω_n) and 3 % (ζ) of the
discrete model, the actively damped loop's ζ within 5 %.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from user_plant_fmu import (
    SINGLE_AXIS_PARAMETERS,
    X_AXIS_PARAMETERS,
    Y_AXIS_PARAMETERS,
    CompilerNotFoundError,
    build_user_fmu,
    make_bad_fmus,
)

from cosim.analysis.ballscrew_model import BallscrewParameters, analytic_summary
from cosim.cli import main
from cosim.rerun_read import list_entities
from cosim.scenario import GainsSection

pytestmark = pytest.mark.slow

TICK_S = 125e-6
OMEGA0 = 1553.6  # the default [experiments.active_damping] omega0_rad_s

AXIS_TOML = """
[[axes]]
name = "{name}"
node_id = {node}
feed_parameter = "{p}lead"
{tpdo}
[axes.ports]
torque_in = "{p}motor.tau"
theta_m = "{p}motor.phi"
omega_m = "{p}motor.w"
x_load = "{p}table.s"
v_load = "{p}table.v"
a_load = "{p}table.a"
"""


def machine_file(folder: Path, fmu: str, axes: list[tuple[str, int, str]], *,
                 extra: str = "", name: str = "my_machine", tpdo: str = "") -> Path:
    """A machine file for a user FMU in ``folder`` (the FMU named relative to it), each
    axis with the ``tpdo = ...`` line ``tpdo`` (default: none, the EDS's TPDOs)."""
    text = f"""# my own machine
[machine]
name = "{name}"
type = "torque_axes"
fmu = "{fmu}"
firmware_path = "python"

[experiments.move]
position_feedback = "motor"   # the plant has no linear scale
"""
    text += "".join(AXIS_TOML.format(name=n, node=k, p=p, tpdo=tpdo) for n, k, p in axes) + extra
    path = folder / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def plants(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("user_machine")
    try:
        build_user_fmu(folder)
        build_user_fmu(folder, two_axis=True)
    except CompilerNotFoundError as err:
        pytest.skip(str(err))
    return folder


def expected(params: dict[str, float]) -> dict:
    """The model of a two-inertia axis with the FMU's known parameters and the default
    drive gains (the same model the ballscrew report stands beside its figures)."""
    g = GainsSection()
    p = BallscrewParameters(J_m=params["J_motor"], J_L=params["J_load"], k=params["k_shaft"],
                            c=params["d_shaft"], h_p=params["lead"], Ka=g.Ka, Kt=g.Kt,
                            Kp=g.Kp, Ki=g.Ki, omega0=OMEGA0)
    return analytic_summary(p, TICK_S)


def _rel(measured: float, target: float) -> float:
    return abs(measured - target) / abs(target)


def check_axis(measured: dict, params: dict[str, float]) -> None:
    model = expected(params)
    cont, disc = model["continuous"], model["discrete"]
    m = measured["open_loop"]["motor_mode"]
    ref = cont["open_loop"]["motor_mode"]
    assert math.isclose(ref["wn_rad_s"], math.sqrt(params["k_shaft"] * (
        1 / params["J_motor"] + 1 / params["J_load"])), rel_tol=1e-3)
    assert _rel(m["wn_rad_s"], ref["wn_rad_s"]) < 0.01, (m, ref)
    assert _rel(m["zeta"], ref["zeta"]) < 0.10, (m, ref)
    a = measured["open_loop"]["table_antiresonance"]
    ref = cont["open_loop"]["table_antiresonance"]
    assert _rel(a["wn_rad_s"], ref["wn_rad_s"]) < 0.01, (a, ref)
    assert _rel(a["wn_rad_s"], math.sqrt(params["k_shaft"] / params["J_load"])) < 0.01
    v = measured["velocity_loop"]
    ref = disc["velocity_loop"]
    assert _rel(v["wn_rad_s"], ref["wn_rad_s"]) < 0.005, (v, ref)
    assert _rel(v["zeta"], ref["zeta"]) < 0.03, (v, ref)
    ad = measured["velocity_loop_active_damping"]
    ref = disc["velocity_loop_active_damping"]
    assert _rel(ad["zeta"], ref["zeta"]) < 0.05, (ad, ref)
    assert ad["peak_attenuation_dB"] > 6.0
    mv = measured["move"]
    assert 0 < mv["max_following_error_m"] < 50e-6
    assert math.isfinite(mv["settling_time_s"])


def test_single_axis_user_fmu_is_commissioned(plants: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = machine_file(plants, "TwoInertiaFeedDrive.fmu", [("x", 1, "")])
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["machine_type"] == "torque_axes"
    assert summary["plant_fmu"] == "TwoInertiaFeedDrive.fmu"
    assert summary["firmware_path"] == "python"
    assert summary["analytic"]["model"] is None
    check_axis(summary["axes"]["x"], SINGLE_AXIS_PARAMETERS)
    check_axis(summary, SINGLE_AXIS_PARAMETERS)  # a single axis also at the top level
    assert summary["axes"]["x"]["feed_constant_m"] == pytest.approx(0.020)
    report = (out / "report.md").read_text()
    assert "No analytic model" in report
    assert "1553" in report  # the measured motor mode is in the table
    for png in ("frf_mechanics.png", "frf_velocity_loop.png", "move_following_error.png"):
        assert f"]({png})" in report and (out / png).stat().st_size > 1000
    assert (out / "bus.log").stat().st_size > 0
    entities = list_entities(out / "recording.rrd")
    assert "/my_machine/x/position" in entities
    assert "/my_machine/x/trace/motor_velocity" in entities


def test_two_axis_user_machine_is_commissioned(plants: Path, tmp_path: Path) -> None:
    # The plant has no linear scale: each drive sends its velocity alone in TPDO2 (not
    # beside the scale 0x60E4, as the EDS maps it), so two drives fit 1 Mbit/s at 1 ms.
    path = machine_file(plants, "TwoInertiaXYTable.fmu", [("x", 1, "x."), ("y", 2, "y.")],
                        name="xy_table", tpdo='tpdo = [["0x6041.0:16", "0x6064.0:32", '
                        '"0x6077.0:16"], ["0x606C.0:32"]]')
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    bus = [v for v in summary["verdicts"] if v["criterion"].startswith("bus fit")]
    assert [v["passed"] for v in bus] == [True, True]
    assert bus[0]["value"] == pytest.approx(74.76, abs=0.01)  # % (82.76 with the EDS's TPDO2)
    assert bus[1]["value"] == pytest.approx(940e-6)  # s, worst-case cycle of the 1 ms
    assert set(summary["axes"]) == {"x", "y"}
    check_axis(summary["axes"]["x"], X_AXIS_PARAMETERS)
    check_axis(summary["axes"]["y"], Y_AXIS_PARAMETERS)
    # The lighter Y table has its own, higher mode: the axes were measured one by one.
    assert summary["axes"]["y"]["open_loop"]["motor_mode"]["wn_rad_s"] > 1.1 * \
        summary["axes"]["x"]["open_loop"]["motor_mode"]["wn_rad_s"]
    report = (out / "report.md").read_text()
    assert "Axis x: modes" in report and "Axis y: modes" in report
    for png in ("frf_mechanics_x.png", "frf_mechanics_y.png", "move_following_error_y.png"):
        assert (out / png).stat().st_size > 1000
    entities = list_entities(out / "recording.rrd")
    assert {"/xy_table/x/position", "/xy_table/y/position"} <= set(entities)


def test_user_machine_is_tuned(plants: Path, tmp_path: Path) -> None:
    """``cosim tune`` on the user's own FMU, the drive firmware on the Python path: the
    proposal's confirmed margins meet the default bounds, and the gains files are written."""
    path = machine_file(plants, "TwoInertiaFeedDrive.fmu", [("x", 1, "")], name="tune_me")
    out = tmp_path / "tune"
    assert main(["tune", str(path), "--out", str(out), "--no-progress",
                 "--set", "output.rerun=false", "--set", "output.bus_log=false"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] is True
    a = summary["axes"]["x"]
    c, pl = a["velocity_loop_confirmed"], a["position_loop"]["confirmed"]
    assert c["pm_deg"] >= 45.0 and c["gm_dB"] >= 6.0 and c["ms"] <= 2.0
    assert pl["pm_deg"] >= 45.0 and pl["gm_dB"] >= 6.0 and pl["ms"] <= 2.0
    assert c["pm_deg"] == pytest.approx(a["proposal"]["predicted"]["pm_deg"], abs=3.0)
    for name in ("gains.toml", "x.dcf", "x.cdcf"):
        assert (out / name).stat().st_size > 0


# ----------------------------------------------------------------------------- bad input


def _refused(args: list[str], capsys: pytest.CaptureFixture[str], out: Path) -> str:
    assert main([*args, "--out", str(out), "--no-progress"]) == 2
    assert not out.exists(), "nothing may be written for a refused machine file"
    return capsys.readouterr().err


@pytest.mark.parametrize("kind, words", [
    ("not_a_zip", ["not an FMU"]),
    ("no_model_description", ["modelDescription.xml"]),
    ("fmi1", ["FMI 1.0"]),
    ("fmi3", ["FMI 3.0"]),
    ("me_only", ["co-simulation"]),
])
def test_unusable_fmu_is_refused(plants: Path, tmp_path: Path, kind: str, words: list[str],
                                 capsys: pytest.CaptureFixture[str]) -> None:
    bad = make_bad_fmus(tmp_path / "bad")[kind]
    shutil.copy(bad, plants / bad.name)
    path = machine_file(plants, bad.name, [("x", 1, "")], name=f"bad_{kind}")
    err = _refused(["run", str(path)], capsys, tmp_path / "out")
    assert bad.name in err
    for w in words:
        assert w in err, err


def test_missing_fmu_is_refused(plants: Path, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    path = machine_file(plants, "no_such_plant.fmu", [("x", 1, "")], name="missing")
    err = _refused(["run", str(path)], capsys, tmp_path / "out")
    assert "machine.fmu" in err and "no_such_plant.fmu" in err


def test_wrongly_shaped_plant_lists_every_problem(plants: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    path = machine_file(plants, "TwoInertiaFeedDrive.fmu", [("x", 1, "")], name="shape",
                        extra="\n[plant]\nJ_motr = 1e-3   # a typo of J_motor\n")
    text = path.read_text()
    text = text.replace('theta_m = "motor.phi"', 'theta_m = "motor.angle"')  # missing
    text = text.replace('v_load = "table.v"', 'v_load = "table.velocity"')  # missing
    text = text.replace('x_load = "table.s"', 'x_load = "J_load"')  # a parameter
    text = text.replace('torque_in = "motor.tau"', 'torque_in = "table.s"')  # an output
    path.write_text(text)
    err = _refused(["run", str(path)], capsys, tmp_path / "out")
    for needle in ("motor.angle", "table.velocity", "J_load", "table.s", "J_motr",
                   "ports.theta_m", "ports.v_load", "ports.x_load", "ports.torque_in"):
        assert needle in err, (needle, err)


def test_firmware_path_a_machine_cannot_run_is_refused(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    err = _refused(["run", "rackpinion", "--set", 'machine.firmware_path="python"'], capsys,
                   tmp_path / "out")
    assert "machine.firmware_path" in err and "torque equalisation" in err
    err = _refused(["run", "pressbrake", "--set", 'machine.firmware_path="python"'], capsys,
                   tmp_path / "out2")
    assert "machine.firmware_path" in err


def test_unknown_machine_type_is_refused(plants: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    path = machine_file(plants, "TwoInertiaFeedDrive.fmu", [("x", 1, "")], name="typo")
    err = _refused(["run", str(path), "--set", 'machine.type="torque_axis"'], capsys,
                   tmp_path / "out")
    assert "torque_axis" in err and "torque_axes" in err
