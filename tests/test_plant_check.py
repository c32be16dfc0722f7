"""The plant FMU checks (:mod:`cosim.plant_check`) and ``cosim inspect`` (:mod:`cosim.plant_inspect`).

Against the shipped plant FMUs and synthetic FMUs made here: a zip with a hand-written
modelDescription.xml (and a placeholder binary where the check wants one) is enough, since
nothing is instantiated.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import pytest
from fmpy.model_description import ModelDescription

from cosim.cli import main
from cosim.errors import ScenarioError
from cosim.plant_check import (
    PlantFmuError,
    PlantShapeError,
    check_plant,
    feed_constant_m,
    plant_problems,
    port_candidates,
    read_plant_fmu,
)
from cosim.plant_inspect import inspect_text, starter_machine_file
from cosim.scenario import Scenario, load_scenario, scenario_from_dict
from fmus.build import ensure_fmu

# --------------------------------------------------------------------------- helpers

#: (name, type, causality, variability, start, unit)
Var = tuple[str, str, str, str, str | None, str | None]


def _md_xml(variables: list[Var], *, model: str = "userplant", fmi: str = "2.0",
            cs: bool = True, me: bool = False) -> str:
    """A modelDescription.xml of FMI 2.0 that fmpy validates."""
    rows = []
    outputs = []
    for k, (name, typ, causality, variability, start, unit) in enumerate(variables, 1):
        attrs = f' start="{start}"' if start is not None else ""
        attrs += f' unit="{unit}"' if unit else ""
        initial = ' initial="calculated"' if causality == "output" else ""
        rows.append(f'    <ScalarVariable name={quoteattr(name)} valueReference="{k}" '
                    f'causality="{causality}" variability="{variability}"{initial} '
                    f'description="the {name}"><{typ}{attrs}/></ScalarVariable>')
        if causality == "output":
            outputs.append(f'      <Unknown index="{k}"/>')
    units = sorted({v[5] for v in variables if v[5]})
    unit_xml = ("  <UnitDefinitions>\n" + "\n".join(f'    <Unit name="{u}"/>' for u in units)
                + "\n  </UnitDefinitions>\n") if units else ""
    kinds = (f'  <CoSimulation modelIdentifier="{model}"/>\n' if cs else "") + (
        f'  <ModelExchange modelIdentifier="{model}"/>\n' if me else "")
    structure = ("  <ModelStructure>\n    <Outputs>\n" + "\n".join(outputs)
                 + "\n    </Outputs>\n  </ModelStructure>\n") if outputs else (
        "  <ModelStructure/>\n")
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="{fmi}" '
            f'modelName="{model}" guid="{{{uuid.uuid4()}}}" generationTool="hand-written" '
            f'variableNamingConvention="structured">\n{kinds}{unit_xml}  <ModelVariables>\n'
            + "\n".join(rows) + f"\n  </ModelVariables>\n{structure}</fmiModelDescription>\n")


def _zip(path: Path, members: dict[str, str | bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def make_fmu(tmp_path: Path, variables: list[Var], *, name: str = "userplant.fmu",
             model: str = "userplant", platforms: tuple[str, ...] = ("linux64",),
             cs: bool = True, me: bool = False, sources: bool = False) -> Path:
    """A synthetic FMU: the model description and placeholder binaries."""
    ext = {"linux64": ".so", "win64": ".dll", "darwin64": ".dylib"}
    members: dict[str, str | bytes] = {"modelDescription.xml": _md_xml(
        variables, model=model, cs=cs, me=me)}
    for p in platforms:
        members[f"binaries/{p}/{model}{ext.get(p, '.so')}"] = b"\x7fELF placeholder"
    if sources:
        members[f"sources/{model}.c"] = "/* model */\n"
    return _zip(tmp_path / name, members)


def _axis_vars(p: str, *, lead: str = "0.01") -> list[Var]:
    """One torque-in axis with dotted names ``<p>.motor.tau`` ... (Python path)."""
    return [
        (f"{p}.motor.tau", "Real", "input", "continuous", "0.0", "N.m"),
        (f"{p}.motor.phi", "Real", "output", "continuous", None, "rad"),
        (f"{p}.motor.w", "Real", "output", "continuous", None, "rad/s"),
        (f"{p}.table.s", "Real", "output", "continuous", None, "m"),
        (f"{p}.table.v", "Real", "output", "continuous", None, "m/s"),
        (f"{p}.table.a", "Real", "output", "continuous", None, "m/s2"),
        (f"{p}.scale.pos", "Real", "output", "discrete", None, "m"),
        (f"{p}.lead", "Real", "parameter", "fixed", lead, "m"),
        (f"{p}.J_motor", "Real", "parameter", "fixed", "0.00050853", "kg.m2"),
    ]


def user_fmu(tmp_path: Path, axes: tuple[str, ...] = ("x", "y")) -> Path:
    """A torque-in user plant with one axis per name and a disturbance input."""
    variables: list[Var] = [v for p in axes for v in _axis_vars(p)]
    variables += [("F_dist", "Real", "input", "continuous", "0.0", "N"),
                  ("n_modes", "Integer", "parameter", "fixed", "2", None),
                  ("friction_on", "Boolean", "parameter", "fixed", "true", None)]
    return make_fmu(tmp_path, variables)


def _machine(fmu: str, axes: list[dict], *, path: str = "python", plant: dict | None = None,
             disturbances: list[str] | None = None, drive_type: str = "servo") -> Scenario:
    return scenario_from_dict({
        "machine": {"fmu": fmu, "firmware_path": path, "drive_type": drive_type,
                    "disturbances": disturbances or []},
        "axes": axes, "plant": plant or {},
    })


BALLSCREW_PORTS = {"torque_in": "T_m", "torque_output": "torque", "theta_m": "theta_m",
                   "omega_m": "omega_m", "x_load": "x_table", "v_load": "v_table",
                   "a_load": "a_table", "x_scale": "x_scale"}


@pytest.fixture(scope="module")
def ballscrew_path() -> Path:
    return ensure_fmu("ballscrew")


@pytest.fixture(scope="module")
def ballscrew(ballscrew_path: Path) -> ModelDescription:
    return read_plant_fmu(ballscrew_path)


def _ballscrew_machine(path: str = "fast", **axis: object) -> Scenario:
    ax = {"name": "x", "firmware_prefix": "fw_", "feed_parameter": "h_p",
          "ports": dict(BALLSCREW_PORTS), **axis}
    return _machine("ballscrew", [ax], path=path)


# --------------------------------------------------------------------------- read_plant_fmu


def test_errors_are_scenario_errors() -> None:
    assert issubclass(PlantFmuError, ScenarioError) and issubclass(PlantFmuError, ValueError)
    assert issubclass(PlantShapeError, ScenarioError) and issubclass(PlantShapeError, ValueError)


def test_reads_the_ballscrew(ballscrew: ModelDescription) -> None:
    assert ballscrew.fmiVersion == "2.0" and ballscrew.coSimulation is not None
    assert ballscrew.modelName == "ballscrew"


def test_missing_path(tmp_path: Path) -> None:
    path = tmp_path / "nowhere" / "plant.fmu"
    with pytest.raises(PlantFmuError, match="no such file") as err:
        read_plant_fmu(path)
    assert str(path) in str(err.value)


def test_a_folder_is_refused(tmp_path: Path) -> None:
    with pytest.raises(PlantFmuError, match="is a folder") as err:
        read_plant_fmu(tmp_path)
    assert str(tmp_path) in str(err.value)


def test_not_a_zip(tmp_path: Path) -> None:
    path = tmp_path / "plant.fmu"
    path.write_text("this is no FMU\n")
    with pytest.raises(PlantFmuError, match="not a zip archive") as err:
        read_plant_fmu(path)
    assert str(path) in str(err.value)


def test_zip_without_model_description(tmp_path: Path) -> None:
    path = _zip(tmp_path / "plant.fmu", {"readme.txt": "hello", "sub/modelDescription.xml": ""})
    with pytest.raises(PlantFmuError, match="no modelDescription.xml") as err:
        read_plant_fmu(path)
    assert str(path) in str(err.value)


def test_model_description_not_xml(tmp_path: Path) -> None:
    path = _zip(tmp_path / "plant.fmu", {"modelDescription.xml": "<fmiModel"})
    with pytest.raises(PlantFmuError, match="not well-formed XML") as err:
        read_plant_fmu(path)
    assert str(path) in str(err.value)


def test_fmi_1(tmp_path: Path) -> None:
    xml = ('<?xml version="1.0"?><fmiModelDescription fmiVersion="1.0" modelName="m" '
           'modelIdentifier="m" guid="{1}" numberOfContinuousStates="0" '
           'numberOfEventIndicators="0"><ModelVariables/></fmiModelDescription>')
    path = _zip(tmp_path / "old.fmu", {"modelDescription.xml": xml, "binaries/linux64/m.so": b""})
    with pytest.raises(PlantFmuError, match=r"is FMI 1\.0; this tool needs FMI 2\.0 "
                                            "co-simulation") as err:
        read_plant_fmu(path)
    assert str(path) in str(err.value)


#: An FMI 3.0 model description fmpy parses, and one it refuses to validate.
FMI3_VALID = ('<?xml version="1.0"?><fmiModelDescription fmiVersion="3.0" modelName="m" '
              'instantiationToken="{1}"><CoSimulation modelIdentifier="m"/><ModelVariables>'
              '<Float64 name="x" valueReference="1" causality="output"/></ModelVariables>'
              '<ModelStructure><Output valueReference="1"/></ModelStructure>'
              '</fmiModelDescription>')
FMI3_BROKEN = ('<?xml version="1.0"?><fmiModelDescription fmiVersion="3.0" modelName="m">'
               '<CoSimulation modelIdentifier="m"/><ModelVariables><Weird/></ModelVariables>'
               '</fmiModelDescription>')


@pytest.mark.parametrize("xml", [FMI3_VALID, FMI3_BROKEN], ids=["parsed", "unparsable"])
def test_fmi_3(tmp_path: Path, xml: str) -> None:
    path = _zip(tmp_path / "new.fmu", {"modelDescription.xml": xml,
                                       "binaries/x86_64-linux/m.so": b""})
    with pytest.raises(PlantFmuError, match=r"FMI 3\.0.*this tool needs FMI 2\.0 "
                                            "co-simulation") as err:
        read_plant_fmu(path)
    assert str(path) in str(err.value)


def test_invalid_fmi2_description(tmp_path: Path) -> None:
    xml = ('<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="m">'
           '<CoSimulation modelIdentifier="m"/></fmiModelDescription>')
    path = _zip(tmp_path / "bad.fmu", {"modelDescription.xml": xml})
    with pytest.raises(PlantFmuError, match="not valid FMI 2.0") as err:
        read_plant_fmu(path)
    assert str(path) in str(err.value)


def test_model_exchange_only(tmp_path: Path) -> None:
    path = make_fmu(tmp_path, _axis_vars("x"), cs=False, me=True)
    with pytest.raises(PlantFmuError, match="model-exchange FMU only") as err:
        read_plant_fmu(path)
    assert str(path) in str(err.value) and "needs FMI 2.0 co-simulation" in str(err.value)


def test_no_binary_for_this_platform(tmp_path: Path) -> None:
    path = make_fmu(tmp_path, _axis_vars("x"), platforms=("win64", "darwin64"), sources=True)
    with pytest.raises(PlantFmuError) as err:
        read_plant_fmu(path)
    text = str(err.value)
    assert str(path) in text
    assert "no binary for this platform (linux64" in text
    assert "binaries/linux64/userplant.so" in text
    assert "it has: darwin64, win64, c-code" in text
    assert "compile" in text


def test_no_binary_at_all(tmp_path: Path) -> None:
    path = make_fmu(tmp_path, _axis_vars("x"), platforms=())
    with pytest.raises(PlantFmuError, match="it has: no binaries at all"):
        read_plant_fmu(path)


# --------------------------------------------------------------------------- plant_problems


def test_ballscrew_fits_both_paths(ballscrew: ModelDescription) -> None:
    assert plant_problems(ballscrew, _ballscrew_machine("fast")) == []
    assert plant_problems(ballscrew, _ballscrew_machine("python")) == []
    check_plant(ballscrew, _ballscrew_machine("fast"))  # no raise


@pytest.mark.parametrize("name", ["ballscrew", "rackpinion", "pressbrake", "xy_table"])
def test_shipped_scenarios_fit_their_plants(name: str) -> None:
    scenario = load_scenario(name)
    md = read_plant_fmu(ensure_fmu(scenario.machine.fmu))
    assert plant_problems(md, scenario) == []


def test_many_problems_in_one_message(ballscrew: ModelDescription) -> None:
    ports = {"torque_in": "T_m", "theta_m": "theta", "omega_m": "omega",
             "x_load": "x_tabel", "v_load": "F_load", "a_load": "fw_torque_limited"}
    sc = _machine("ballscrew", [{"name": "x", "feed_parameter": "h_p", "ports": ports}],
                  plant={"J_motor": 5e-4})
    with pytest.raises(PlantShapeError) as err:
        check_plant(ballscrew, sc)
    text = str(err.value)
    lines = text.splitlines()
    assert lines[0] == "plant FMU ballscrew does not fit the machine file: 6 problem(s)"
    assert len(err.value.problems) == 6 and len(lines) == 7
    expected = [
        'axes[0] (x).ports.theta_m = "theta": the FMU has no variable theta (similar: theta_m',
        'axes[0] (x).ports.omega_m = "omega": the FMU has no variable omega (similar: omega_m',
        'axes[0] (x).ports.x_load = "x_tabel": the FMU has no variable x_tabel (similar: x_table',
        ('axes[0] (x).ports.v_load = "F_load": F_load is a Real input; the port must be a Real '
        "output"),
        ('axes[0] (x).ports.a_load = "fw_torque_limited": fw_torque_limited is a Boolean output; '
        "the port must be Real"),
        "plant.J_motor = 0.0005: the FMU has no parameter J_motor",
    ]
    for fragment in expected:
        assert fragment in text, fragment


def test_plant_parameter_problems(ballscrew: ModelDescription) -> None:
    plant = {"J": 1.0, "x_table": 0.1, "stiffness_model": 0.5, "bearing_right_preloaded": 1,
             "h_p": True, "tick": 1e-4, "fw_Kp": 300.0, "J_m": 6e-4}
    problems = plant_problems(ballscrew, dataclasses.replace(_ballscrew_machine(), plant=plant))
    text = "\n".join(problems)
    assert len(problems) == 8, text  # the 7 below and the feed from h_p = true
    assert "plant.J = 1.0: the FMU has no parameter J (similar: J_m, J_L" in text
    assert "plant.x_table = 0.1: x_table is a Real output, not a parameter" in text
    assert "plant.stiffness_model = 0.5: stiffness_model is an Integer parameter; give a whole" \
        in text
    assert "plant.bearing_right_preloaded = 1: bearing_right_preloaded is a Boolean parameter; " \
        "give true or false" in text
    assert "plant.h_p = True: h_p is a Real parameter; give a number" in text
    assert "plant.tick = 0.0001: tick is set by cosim (from timing.drive_tick_us)" in text
    assert "plant.fw_Kp = 300.0: fw_Kp is set by cosim" in text and "drive.gains" in text
    assert 'axes[0] (x).feed_parameter = "h_p": plant.h_p = True is a boolean' in text


def test_similar_names_are_at_most_six(tmp_path: Path) -> None:
    variables: list[Var] = [(f"k_{i}", "Real", "parameter", "fixed", "1.0", None)
                            for i in range(10)]
    md = read_plant_fmu(make_fmu(tmp_path, variables + _axis_vars("x")))
    sc = _machine("u.fmu", [{"name": "x", "feed_constant_m": 0.01,
                             "ports": {"torque_in": "x.motor.tau", "theta_m": "x.motor.phi",
                                       "omega_m": "x.motor.w", "x_load": "x.table.s",
                                       "v_load": "x.table.v"}}], plant={"k_": 1.0})
    (line,) = plant_problems(md, sc)
    similar = line.split("(similar: ")[1].rstrip(")").split(", ")
    assert similar == [f"k_{i}" for i in range(6)]


def test_disturbance_problems(ballscrew: ModelDescription) -> None:
    sc = dataclasses.replace(_ballscrew_machine(), machine=dataclasses.replace(
        _ballscrew_machine().machine, disturbances=["F_load", "F_lod", "x_table", "fw_mode"]))
    problems = plant_problems(ballscrew, sc)
    assert problems == [
        'machine.disturbances[1] = "F_lod": the FMU has no variable F_lod (similar: F_load)',
        ('machine.disturbances[2] = "x_table": x_table is a Real output; a disturbance must be a '
        "Real input"),
        ('machine.disturbances[3] = "fw_mode": fw_mode is an Integer input; a disturbance must '
        "be a Real input"),
    ]


def test_port_unit_mismatch(ballscrew: ModelDescription) -> None:
    sc = _ballscrew_machine("python", ports={**BALLSCREW_PORTS, "omega_m": "k_eff"})
    assert plant_problems(ballscrew, sc) == [
        ('axes[0] (x).ports.omega_m = "k_eff": k_eff is in N.m/rad; the port carries the motor '
        "speed, rad/s"),
    ]


def test_python_path_required_ports(tmp_path: Path) -> None:
    md = read_plant_fmu(user_fmu(tmp_path, ("x",)))
    sc = _machine("u.fmu", [{"name": "x", "feed_parameter": "x.lead", "ports": {}}])
    problems = plant_problems(md, sc)
    assert [p.split(" is not set")[0] for p in problems] == [
        f"axes[0] (x).ports.{r}" for r in ("torque_in", "theta_m", "omega_m", "x_load", "v_load")
    ]
    assert 'the Python firmware path needs the motor angle, rad (a Real output); candidates: ' \
        '"x.motor.phi"' in problems[1]


def test_duplicate_torque_input(tmp_path: Path) -> None:
    md = read_plant_fmu(user_fmu(tmp_path, ("x", "y")))
    ports = {"torque_in": "x.motor.tau", "theta_m": "x.motor.phi", "omega_m": "x.motor.w",
             "x_load": "x.table.s", "v_load": "x.table.v"}
    sc = _machine("u.fmu", [
        {"name": "x", "node_id": 1, "feed_parameter": "x.lead", "ports": ports},
        {"name": "y", "node_id": 2, "feed_parameter": "y.lead", "ports": ports},
    ])
    assert plant_problems(md, sc) == [
        ('axes[1] (y).ports.torque_in = "x.motor.tau" is also the torque input of axes[0] (x): '
        "each drive needs its own torque input"),
    ]


def test_fast_path_needs_a_prefix(ballscrew: ModelDescription) -> None:
    sc = _ballscrew_machine("fast")
    no_prefix = dataclasses.replace(sc, axes=[dataclasses.replace(sc.axes[0], firmware_prefix="")])
    assert plant_problems(ballscrew, no_prefix) == [
        ('axes[0] (x).firmware_prefix is empty: the fast path needs the prefix of the firmware\'s '
        'variables in the FMU (the FMU has "fw_")'),
    ]
    wrong = _ballscrew_machine("fast", firmware_prefix="fx_")
    assert plant_problems(ballscrew, wrong) == [
        ('axes[0] (x).firmware_prefix = "fx_": the FMU has no fx_enable (a Boolean parameter or '
        'input: switches the drive firmware in the FMU on) (the FMU has "fw_")'),
    ]


def test_fast_path_on_a_bare_torque_plant(tmp_path: Path) -> None:
    md = read_plant_fmu(user_fmu(tmp_path, ("x",)))
    ports = {"torque_in": "x.motor.tau", "theta_m": "x.motor.phi", "omega_m": "x.motor.w",
             "x_load": "x.table.s", "v_load": "x.table.v", "a_load": "x.table.a"}
    sc = _machine("u.fmu", [{"name": "x", "firmware_prefix": "fw_", "feed_parameter": "x.lead",
                             "ports": ports}], path="fast")
    problems = plant_problems(md, sc)
    assert problems[0].startswith('axes[0] (x).firmware_prefix = "fw_": the FMU has no '
                                  "fw_enable")
    assert "use machine.firmware_path = 'python'" in problems[0]
    assert problems[1].startswith("axes[0] (x).ports.torque_output is not set: the fast path")
    assert len(problems) == 2


def test_fast_path_firmware_variables(tmp_path: Path) -> None:
    """A firmware whose gains are fixed, with only 4 excitation slots and no traces."""
    variables = _axis_vars("x") + [
        ("fw_enable", "Boolean", "parameter", "fixed", "false", None),
        *[(f"fw_{g}", "Real", "parameter", "fixed", "1.0", None)
          for g in ("Kp", "Ki", "Ka", "Kt", "torque_limit", "acc_gain", "current_tau",
                    "Kv_pos", "feedback_scale")],
        ("fw_encoder_counts", "Integer", "parameter", "tunable", "1024", None),
        *[(f"fw_{c}", "Real", "input", "discrete", "0.0", None)
          for c in ("position_target", "velocity_target", "torque_target", "velocity_offset",
                    "torque_offset")],
        ("fw_mode", "Integer", "input", "discrete", "0", None),
        ("fw_exc_point", "Integer", "input", "discrete", "0", None),
        *[(f"fw_exc_{k}", "Real", "input", "discrete", "0.0", None) for k in range(1, 5)],
        ("fw_torque_limited", "Boolean", "output", "discrete", None, None),
        ("x.motor.torque", "Real", "output", "discrete", None, "N.m"),
    ]
    md = read_plant_fmu(make_fmu(tmp_path, variables))
    ports = {"torque_in": "x.motor.tau", "torque_output": "x.motor.torque",
             "theta_m": "x.motor.phi", "omega_m": "x.motor.w", "x_load": "x.table.s",
             "v_load": "x.table.v", "a_load": "x.table.a"}
    sc = _machine("u.fmu", [{"name": "x", "firmware_prefix": "fw_", "feed_parameter": "x.lead",
                             "ports": ports}], path="fast")
    problems = plant_problems(md, sc)
    text = "\n".join(problems)
    assert ('axes[0] (x).firmware_prefix = "fw_": fw_Kp, fw_Ki, fw_Ka, ... fw_feedback_scale '
            "(9 in all) are each a Real fixed parameter; must be a Real tunable parameter or "
            "input") in text
    assert ('the FMU has no fw_exc_5, fw_exc_6, fw_exc_7, fw_exc_8 (each a Real input: the '
            "excitation sample of each of the 8 drive ticks of a bus cycle)") in text
    for signal in ("x.motor.torque", "x.motor.w", "x.table.v", "x.table.a"):
        assert (f'ports.{next(r for r, v in ports.items() if v == signal)} = "{signal}": the '
                f"FMU has no tr_{signal}_1, tr_{signal}_2") in text
    assert len(problems) == 6, text


def test_hydraulic_drives(tmp_path: Path) -> None:
    md = read_plant_fmu(ensure_fmu("pressbrake"))
    sc = load_scenario("pressbrake")
    python = dataclasses.replace(sc, machine=dataclasses.replace(sc.machine,
                                                                 firmware_path="python"))
    assert plant_problems(md, python) == [
        ("machine.firmware_path = 'python': the hydraulic axis controllers run in the FMU only "
        "(use 'fast')")
    ]
    other = dataclasses.replace(sc, axes=[dataclasses.replace(sc.axes[0], firmware_prefix="hy3_"),
                                          sc.axes[1]])
    assert plant_problems(md, other) == [
        ('axes[0] (y1).firmware_prefix = "hy3_": the hydraulic axis channel knows the '
        'controllers "hy1_", "hy2_" only')
    ]
    # a torque plant is no hydraulic machine
    bs = read_plant_fmu(ensure_fmu("ballscrew"))
    problems = plant_problems(bs, _ballscrew_machine("fast"), drive_kind="hydraulic")
    assert problems == [('axes[0] (x).firmware_prefix = "fw_": the hydraulic axis channel knows '
                        'the controllers "hy1_", "hy2_" only')]
    with pytest.raises(ValueError, match="drive_kind = 'pneumatic'"):
        plant_problems(bs, _ballscrew_machine(), drive_kind="pneumatic")




# --------------------------------------------------------------------------- feed


def test_feed_constant(ballscrew: ModelDescription) -> None:
    sc = _ballscrew_machine()
    assert feed_constant_m(ballscrew, sc, 0) == pytest.approx(0.02)  # the FMU's start value
    over = dataclasses.replace(sc, plant={"h_p": 0.01})
    assert feed_constant_m(ballscrew, over, 0) == pytest.approx(0.01)
    geared = _ballscrew_machine(gear_ratio=4.0, feed_parameter_factor=0.5)
    assert feed_constant_m(ballscrew, geared, 0) == pytest.approx(0.02 * 0.5 / 4.0)
    given = _ballscrew_machine(feed_constant_m=0.005, feed_parameter="")
    assert feed_constant_m(ballscrew, given, 0) == 0.005


def test_feed_of_a_pinion() -> None:
    sc = load_scenario("rackpinion")
    md = read_plant_fmu(ensure_fmu("rackpinion"))
    assert feed_constant_m(md, sc, 1) == pytest.approx(2.0 * math.pi * 0.002)


@pytest.mark.parametrize(("axis", "plant", "fragment"), [
    ({"feed_parameter": ""}, {}, ('axes[0] (x).feed_constant_m = 0 and axes[0] (x).feed_parameter'
     ' is empty: the feed (load travel per motor revolution, m) is unknown; set '
     'feed_constant_m, or feed_parameter to the plant parameter that gives it (candidates: '
     '"h_p")')),
    ({"feed_parameter": "h_pp"}, {}, ('axes[0] (x).feed_parameter = "h_pp": the FMU has no '
     "parameter h_pp (similar: h_p)")),
    ({"feed_parameter": "x_table"}, {}, ('axes[0] (x).feed_parameter = "x_table": x_table is a '
     "Real output; the feed must come from a Real parameter")),
    ({"feed_parameter": "h_p"}, {"h_p": -0.02}, ('axes[0] (x).feed_parameter = "h_p": plant.h_p = '
     "-0.02 × feed_parameter_factor 1.0 / gear_ratio 1.0 gives a feed of -0.02 m")),
    ({"feed_parameter": "B_m"}, {}, ("the FMU's start value '0.0' × feed_parameter_factor 1.0 / "
     "gear_ratio 1.0 gives a feed of 0.0 m per motor revolution; it must be finite and > 0")),
])
def test_feed_problems(ballscrew: ModelDescription, axis: dict, plant: dict, fragment: str) -> None:
    sc = dataclasses.replace(_ballscrew_machine(**axis), plant=plant)
    with pytest.raises(ScenarioError) as err:
        feed_constant_m(ballscrew, sc, 0)
    assert fragment in str(err.value)
    assert str(err.value) in plant_problems(ballscrew, sc)


def test_feed_of_a_missing_axis(ballscrew: ModelDescription) -> None:
    with pytest.raises(ScenarioError, match=r"axes\[3\]: the machine file has 1 \[\[axes\]\]"):
        feed_constant_m(ballscrew, _ballscrew_machine(), 3)


# --------------------------------------------------------------------------- inspect


def test_inspect_text_of_the_ballscrew(ballscrew: ModelDescription) -> None:
    text = inspect_text(ballscrew)
    assert text.startswith("FMU ballscrew: ")
    assert "FMI 2.0 (co-simulation)" in text and "generated by feeddrive-cosim" in text
    assert "prefixes fw_" in text
    for title in ("inputs (25)", "outputs (73)", "parameters (33)"):
        assert title in text
    row = next(line for line in text.splitlines() if line.split()[:1] == ["J_m"])
    assert row.split()[:6] == ["J_m", "Real", "kg.m2", "parameter", "fixed", "0.00050853"]
    assert "motor-side inertia" in row
    assert any(line.split()[:1] == ["tr_torque_1..16"] for line in text.splitlines())


def test_cli_inspect_prints_the_ballscrew(ballscrew_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(ballscrew_path)]) == 0
    out = capsys.readouterr().out
    assert "FMU ballscrew" in out and "T_m" in out and "h_p" in out and "--out" in out


def test_cli_inspect_bad_fmu_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "broken.fmu"
    path.write_bytes(b"PK but no zip")
    assert main(["inspect", str(path)]) == 2
    captured = capsys.readouterr()
    assert f"cosim: error: plant FMU {path} is not an FMU" in captured.err
    assert "Traceback" not in captured.err and captured.out == ""


def test_cli_inspect_writes_a_starter_file(ballscrew_path: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "machines" / "mine.toml"
    assert main(["inspect", str(ballscrew_path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"starter machine file written to {out}" in printed
    assert "its ports and feed fit the FMU" in printed
    sc = load_scenario(str(out))
    assert Path(sc.machine.fmu).name == "ballscrew.fmu"
    assert (out.parent / sc.machine.fmu).resolve() == ballscrew_path.resolve()
    assert sc.machine.firmware_path == "fast" and sc.axes[0].firmware_prefix == "fw_"
    assert sc.axes[0].ports.named() == BALLSCREW_PORTS
    check_plant(read_plant_fmu(ballscrew_path), sc)


# --------------------------------------------------------------------------- starter file


def test_starter_file_of_a_user_plant(tmp_path: Path) -> None:
    fmu = user_fmu(tmp_path, ("x", "y"))
    md = read_plant_fmu(fmu)
    text = starter_machine_file(md, "userplant.fmu")
    data = tomllib.loads(text)
    assert data["machine"] == {"name": "userplant", "type": "torque_axes",
                               "fmu": "userplant.fmu", "firmware_path": "python",
                               "disturbances": []}
    assert data["plant"] == {}  # every parameter commented out
    assert '# "x.J_motor" = 0.00050853  # kg.m2, the x.J_motor' in text
    assert "# n_modes = 2" in text and "# friction_on = true" in text
    assert "candidates: \"F_dist\"" in text
    assert "# Kp = 700.0" in text and "# torque_limit_Nm = 20.0" in text
    path = tmp_path / "mine.toml"
    path.write_text(text, encoding="utf-8")
    sc = load_scenario(str(path))
    assert [(a.name, a.node_id, a.feed_parameter) for a in sc.axes] == [
        ("x", 1, "x.lead"), ("y", 2, "y.lead")]
    for axis in sc.axes:
        p = axis.name
        assert axis.ports.named() == {
            "torque_in": f"{p}.motor.tau", "theta_m": f"{p}.motor.phi",
            "omega_m": f"{p}.motor.w", "x_load": f"{p}.table.s", "v_load": f"{p}.table.v",
            "a_load": f"{p}.table.a", "x_scale": f"{p}.scale.pos"}
    check_plant(md, sc)
    assert feed_constant_m(md, sc, 1) == pytest.approx(0.01)


def test_starter_file_lists_candidates_it_cannot_choose(tmp_path: Path) -> None:
    variables = [v for v in _axis_vars("x") if v[0] != "x.scale.pos"] + [
        ("table.scale", "Real", "output", "discrete", None, "m"),
        ("enc.x", "Real", "output", "discrete", None, "m"),
    ]
    md = read_plant_fmu(make_fmu(tmp_path, variables))
    text = starter_machine_file(md, "userplant.fmu")
    assert '# x_scale = ""  # candidates: "table.scale", "enc.x"' in text
    sc = scenario_from_dict(tomllib.loads(text))
    assert sc.axes[0].ports.x_scale == ""
    assert plant_problems(md, sc) == []  # x_scale is optional


def test_starter_file_without_a_feed(tmp_path: Path) -> None:
    variables = [v for v in _axis_vars("x") if v[0] != "x.lead"]
    md = read_plant_fmu(make_fmu(tmp_path, variables))
    text = starter_machine_file(md, "userplant.fmu")
    sc = scenario_from_dict(tomllib.loads(text))
    problems = plant_problems(md, sc)
    assert len(problems) == 1 and "feed_parameter is empty" in problems[0]


def test_port_candidates_by_unit_and_name(ballscrew: ModelDescription) -> None:
    assert port_candidates(ballscrew, "torque_in") == ["T_m"]  # not fw_torque_target
    assert port_candidates(ballscrew, "x_load") == ["x_table"]  # not the scale
    assert port_candidates(ballscrew, "x_scale") == ["x_scale"]
    assert port_candidates(ballscrew, "torque_output") == ["torque"]  # not the traces
