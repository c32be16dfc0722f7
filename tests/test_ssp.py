"""``cosim export-ssp``: the SSP 1.0 archive of a machine's plant system.

* the SSD and the SSV validate against the SSP 1.0 schemas (``tests/data/ssp/``, the
  Modelica Association's BSD-licensed files as fmpy ships them);
* the component has a connector for every input, output and parameter of the FMU (type,
  unit, unit definition), the system exposes every input and output, connected;
* the SSV carries the machine file's ``[plant]`` values as the run applies them (with
  ``--set``), the drive tick and the firmware switched off;
* libcosim (libcosimpy) loads the archive, applies its parameter set and steps the plant
  bit for bit like fmpy's FMU on the same inputs and step, for every shipped plant;
  it refuses the connections to the system's own connectors, hence
  ``--no-system-connectors``; fmpy's own SSP reader and master load the standard archive;
* the command line writes the file and refuses bad input with exit code 2, naming it.
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave
from lxml import etree

from cosim.cli import EXIT_OK, EXIT_USAGE, main
from cosim.errors import ScenarioError, SspExportError
from cosim.machines import load_machine
from cosim.ssp_export import SSD_NAME, SspPlan, check_ssp_out, export_ssp, plan_ssp
from fmus.build import ensure_fmu

SCHEMAS = Path(__file__).parent / "data" / "ssp"
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "fdc": "urn:feeddrive-cosim:ssp-scope",
}
#: The shipped machines and the continuous Real inputs a test drives (torques, valve
#: commands, forces; the firmware's discrete inputs are inert with the firmware off).
MACHINES = {
    "ballscrew": ("T_m", "F_load"),
    "rackpinion": ("T_m1", "T_m2", "F_tool"),
    "xy_table": ("T_m_x", "T_m_y", "F_load_x", "F_load_y"),
    "pressbrake": ("u1", "u2", "F_ext1", "F_ext2"),
}
#: Steps of the libcosim and fmpy runs (the machines' 1 ms bus cycle: 0.3 s simulated).
STEPS = 300


def _schema(name: str) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(SCHEMAS / name)))


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def _ssd(path: Path) -> etree._Element:
    return etree.fromstring(_members(path)[SSD_NAME])


def _ssv_values(path: Path, member: str) -> dict[str, tuple[str, str, str | None]]:
    """name -> (type, value text, unit) of the archive's parameter set."""
    root = etree.fromstring(_members(path)[member])
    out = {}
    for p in root.findall("ssv:Parameters/ssv:Parameter", NS):
        (el,) = list(p)
        out[p.get("name")] = (etree.QName(el).localname, el.get("value"), el.get("unit"))
    return out


def _typed(kind: str, text: str) -> float | int | bool:
    if kind == "Boolean":
        assert text in ("true", "false")
        return text == "true"
    return int(text) if kind == "Integer" else float(text)


@pytest.fixture(scope="module")
def out_dir() -> Iterator[Path]:
    folder = Path(tempfile.mkdtemp(prefix="cosim-ssp-test-"))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def exported(out_dir: Path) -> Callable[..., tuple[Path, SspPlan]]:
    """``exported(machine, *overrides, system_connectors=True)``: the archive and its plan
    (written once per argument set in this module)."""
    cache: dict[tuple, tuple[Path, SspPlan]] = {}

    def get(machine: str, *overrides: str,
            system_connectors: bool = True) -> tuple[Path, SspPlan]:
        key = (machine, overrides, system_connectors)
        if key not in cache:
            out = out_dir / f"{machine}-{len(cache)}.ssp"
            plan = export_ssp(load_machine(machine, list(overrides)), out,
                              system_connectors=system_connectors)
            cache[key] = (out, plan)
        return cache[key]

    return get


# --------------------------------------------------------------------------- the archive


def test_archive_holds_the_ssd_the_parameter_set_and_the_machines_fmu(exported) -> None:
    path, _ = exported("ballscrew")
    members = _members(path)
    assert sorted(members) == [SSD_NAME, "resources/ballscrew.fmu", "resources/ballscrew.ssv"]
    # byte for byte the FMU the machine runs
    assert members["resources/ballscrew.fmu"] == ensure_fmu("ballscrew").read_bytes()
    ssd = etree.fromstring(members[SSD_NAME])
    (comp,) = ssd.findall("ssd:System/ssd:Elements/ssd:Component", NS)
    assert comp.get("source") == "resources/ballscrew.fmu"
    (binding,) = comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)
    assert binding.get("source") == "resources/ballscrew.ssv"


@pytest.mark.parametrize("machine", sorted(MACHINES))
@pytest.mark.parametrize("system_connectors", [True, False])
def test_ssd_and_ssv_validate_against_the_ssp_schemas(exported, machine: str,
                                                      system_connectors: bool) -> None:
    path, plan = exported(machine, system_connectors=system_connectors)
    members = _members(path)
    ssd_schema = _schema("SystemStructureDescription.xsd")
    ssv_schema = _schema("SystemStructureParameterValues.xsd")
    ssd = etree.fromstring(members[SSD_NAME])
    ssd_schema.assertValid(ssd)
    ssv_schema.assertValid(etree.fromstring(members[plan.ssv_resource]))
    # the validator is not blind: a connector without its required kind is refused
    ssd.find(".//ssd:Connector", NS).attrib.pop("kind")
    assert not ssd_schema.validate(ssd)


def test_connectors_are_every_input_output_and_parameter_of_the_fmu(exported) -> None:
    path, _ = exported("ballscrew")
    md = fmpy.read_model_description(str(ensure_fmu("ballscrew")))
    want = {v.name: (v.causality, v.type, v.unit) for v in md.modelVariables
            if v.causality in ("input", "output", "parameter")}
    ssd = _ssd(path)
    comp = ssd.find("ssd:System/ssd:Elements/ssd:Component", NS)
    got = {}
    for c in comp.findall("ssd:Connectors/ssd:Connector", NS):
        (typ,) = list(c)
        got[c.get("name")] = (c.get("kind"), etree.QName(typ).localname, typ.get("unit"))
    assert got == want
    assert got["T_m"] == ("input", "Real", "N.m") and got["x_table"] == ("output", "Real", "m")
    # each unit is defined, with the FMU's SI exponents
    units = {u.get("name"): {k: int(v) for k, v in u.find("ssc:BaseUnit", NS).attrib.items()}
             for u in ssd.findall("ssd:Units/ssc:Unit", NS)}
    fmu_units = {u.name: {e: getattr(u.baseUnit, e) for e in
                          ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                          if getattr(u.baseUnit, e)} for u in md.unitDefinitions}
    used = {unit for _, _, unit in got.values() if unit}
    assert used and used <= set(units)
    assert {u: units[u] for u in used} == {u: fmu_units[u] for u in used}
    assert units["N.m"] == {"kg": 1, "m": 2, "s": -2}


def test_the_system_exposes_every_plant_input_and_output(exported) -> None:
    path, plan = exported("xy_table")
    md = fmpy.read_model_description(str(ensure_fmu("xy_table")))
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    system = _ssd(path).find("ssd:System", NS)
    kinds = {c.get("name"): c.get("kind") for c in system.findall("ssd:Connectors/ssd:Connector",
                                                                  NS)}
    assert kinds == {**{n: "input" for n in inputs}, **{n: "output" for n in outputs}}
    conns = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
              c.get("endConnector")) for c in system.findall("ssd:Connections/ssd:Connection", NS)}
    comp = plan.component
    assert conns == ({(None, n, comp, n) for n in inputs} | {(comp, n, None, n) for n in outputs})
    # the libcosim variant: the component keeps its connectors, the system has none
    path2, _ = exported("xy_table", system_connectors=False)
    system2 = _ssd(path2).find("ssd:System", NS)
    assert system2.find("ssd:Connectors", NS) is None
    assert system2.find("ssd:Connections", NS) is None
    assert len(system2.findall("ssd:Elements/ssd:Component/ssd:Connectors/ssd:Connector",
                               NS)) == len(plan.connectors)


def test_the_ssd_says_what_stays_in_this_tool(exported) -> None:
    path, _ = exported("rackpinion")
    ssd = _ssd(path)
    for text in (ssd.get("description"), ssd.find("ssd:System", NS).get("description")):
        for what in ("CAN bus", "CiA 402 drives", "CNC", "fw1_enable = false",
                     "fw2_enable = false"):
            assert what in text
    (scope,) = ssd.findall("ssd:Annotations/ssc:Annotation[@type='feeddrive-cosim.scope']/"
                           "fdc:Scope", NS)
    assert scope.get("machine") == "rackpinion" and float(scope.get("busCycle")) == 1e-3
    assert {n.get("what") for n in scope.findall("fdc:NotIncluded", NS)} == {
        "CAN bus", "CiA 402 drives", "CNC"}
    axes = [(a.get("name"), a.get("node_id"), a.get("torque_in"))
            for a in scope.findall("fdc:Axis", NS)]
    assert axes == [("x", "1", "T_m1"), ("x", "2", "T_m2")]


# --------------------------------------------------------------------------- the parameters


@pytest.mark.parametrize("machine", sorted(MACHINES))
def test_the_parameter_set_is_the_machine_files_plant_as_the_run_applies_it(
        exported, machine: str) -> None:
    path, plan = exported(machine)
    scenario = load_machine(machine)
    md = fmpy.read_model_description(str(ensure_fmu(machine)))
    var = {v.name: v for v in md.modelVariables}
    got = _ssv_values(path, plan.ssv_resource)
    want: dict[str, float | int | bool] = dict(scenario.plant)
    want["tick"] = scenario.timing.drive_tick_us * 1000 / 1e9  # as PlantStepper sets it
    for ax in scenario.axes:  # the firmware switched off: the plant without its drive
        want[ax.firmware_prefix + "enable"] = False
    assert list(got) == list(want)
    for name, (kind, text, unit) in got.items():
        assert kind == var[name].type, name
        assert var[name].causality == "parameter", name
        assert _typed(kind, text) == want[name], name
        assert unit == var[name].unit, name


def test_set_overrides_reach_the_parameter_set(exported) -> None:
    path, plan = exported("ballscrew", "plant.J_m=6.5e-4", "plant.stiffness_model=1",
                          "timing.drive_tick_us=100")
    got = _ssv_values(path, plan.ssv_resource)
    md = fmpy.read_model_description(str(ensure_fmu("ballscrew")))
    start = {v.name: v.start for v in md.modelVariables}
    assert got["J_m"] == ("Real", "0.00065", "kg.m2") and float(start["J_m"]) != 6.5e-4
    assert got["stiffness_model"] == ("Integer", "1", None) and start["stiffness_model"] == "0"
    assert got["tick"] == ("Real", "0.0001", "s") and float(start["tick"]) == 125e-6


# --------------------------------------------------------------------------- other masters


def _reference(fmu: Path, parameters: dict[str, tuple[str, str, str | None]],
               inputs: list[str], outputs: list[str], u: np.ndarray, step_s: float,
               time_s: np.ndarray | None = None) -> np.ndarray:
    """fmpy's run of ``fmu``: ``parameters`` before initialization, then per step the
    inputs ``u[k]``, ``doStep(t_k, step_s)`` and the outputs."""
    md = fmpy.read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = tempfile.mkdtemp(prefix="cosim-ssp-ref-")
    try:
        fmpy.extract(str(fmu), unzip)
        f = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ref")
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        for name, (kind, text, _) in parameters.items():
            value = _typed(kind, text)
            {"Real": f.setReal, "Integer": f.setInteger, "Boolean": f.setBoolean}[kind](
                [vr[name]], [value])
        f.enterInitializationMode()
        f.exitInitializationMode()
        y = np.zeros((len(u), len(outputs)))
        for k in range(len(u)):
            f.setReal([vr[n] for n in inputs], list(u[k]))
            t = k * step_s if time_s is None else float(time_s[k])
            f.doStep(currentCommunicationPoint=t, communicationStepSize=step_s)
            y[k] = f.getReal([vr[n] for n in outputs])
        f.terminate()
        f.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return y


def _libcosim_run(path: Path, plan: SspPlan, inputs: list[str], outputs: list[str],
                  u: np.ndarray) -> np.ndarray:
    """libcosim's run of the archive: the override manipulator sets ``u[k]``, one step of
    the SSD's fixed step, the last-value observer reads the outputs."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)  # not its debug lines on every load
    md = fmpy.read_model_description(str(plan.fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    ex = CosimExecution.from_ssp_file(str(path))  # the .ssp archive itself
    assert ex.num_slaves() == 1
    index = ex.slave_index_from_instance_name(plan.component)
    manipulator = CosimManipulator.create_override()
    observer = CosimObserver.create_last_value()
    assert ex.add_manipulator(manipulator) and ex.add_observer(observer)
    y = np.zeros((len(u), len(outputs)))
    for k in range(len(u)):
        assert manipulator.slave_real_values(index, [vr[n] for n in inputs], list(u[k]))
        assert ex.step()
        y[k] = observer.last_real_values(index, [vr[n] for n in outputs])
    assert ex.status().current_time == round(len(u) * plan.step_s * 1e9)  # ns
    return y


@pytest.mark.parametrize("machine", sorted(MACHINES))
def test_libcosim_steps_the_archive_like_fmpy(exported, machine: str) -> None:
    """libcosim loads the .ssp (the variant without system connectors), applies its
    parameter set and steps the plant bit for bit like fmpy's run of the same FMU with the
    same parameters, inputs and step (tolerance 0: the same binary, the same doubles)."""
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the test extra")
    overrides = ("plant.J_m=9e-4", "plant.c=0.05") if machine == "ballscrew" else ()
    path, plan = exported(machine, *overrides, system_connectors=False)
    inputs = list(MACHINES[machine])
    outputs = [c.name for c in plan.outputs if c.type == "Real"]
    # torques 0.5 N m, forces 20 N, the press brake's valve commands 0.5 (of their +-1)
    scale = np.array([20.0 if n.startswith("F") else 0.5 for n in inputs])
    u = np.random.default_rng(7).normal(0.0, 1.0, (STEPS, len(inputs))) * scale
    got = _libcosim_run(path, plan, inputs, outputs, u)
    params = _ssv_values(path, plan.ssv_resource)
    want = _reference(plan.fmu_path, params, inputs, outputs, u, plan.step_s)
    assert np.isfinite(want).all()
    x_load = outputs.index(load_machine(machine).axes[0].ports.x_load)
    assert np.ptp(want[:, x_load]) > 0.0  # the plant moved: the comparison means something
    assert float(np.max(np.abs(got - want))) == 0.0
    assert np.array_equal(got, want)
    if overrides:  # the parameter set was applied: FMU start values move differently
        defaults = _reference(plan.fmu_path, {}, inputs, outputs, u, plan.step_s)
        assert not np.allclose(defaults[:, x_load], want[:, x_load], rtol=1e-3, atol=0.0)


def test_libcosim_refuses_connections_to_the_systems_own_connectors(exported) -> None:
    """Why ``--no-system-connectors`` exists: libcosimpy 0.0.6 takes every connection to be
    between two components. When this fails, libcosim reads SSP 1.0 system connectors and
    the option can go."""
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the test extra")
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimExecution import CosimExecution

    path, _ = exported("ballscrew")
    with pytest.raises(AssertionError):
        CosimExecution.from_ssp_file(str(path))
    assert "startElement" in get_last_error_message()


def test_fmpys_ssp_master_loads_and_steps_the_standard_archive(exported) -> None:
    """fmpy's SSP reader validates and reads the archive with its system connectors
    (connections, parameter binding), and its master drives the plant through them. That
    master hands a system input to the FMU one step late (it copies the connections after
    the step) and applies no parameter binding of its own: the shipped ballscrew's
    parameter set is the FMU's start values, so the reference is fmpy's run with the
    input one step late."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd

    path, plan = exported("ballscrew")
    ssd = read_ssd(str(path))  # validates the SSD and the bound SSV
    assert {c.name for c in ssd.system.connectors} == {c.name for c in plan.inputs
                                                      + plan.outputs}
    assert len(ssd.system.connections) == len(plan.inputs) + len(plan.outputs)
    (comp,) = ssd.system.elements
    (ps,) = comp.parameterBindings[0].parameterValues
    assert {p.name: p.value for p in ps.parameters} == {
        n: t for n, (_, t, _) in _ssv_values(path, plan.ssv_resource).items()}

    def torque(t: float) -> float:
        return 0.4 * np.sin(2 * np.pi * 30.0 * t)

    n = 200
    result = simulate_ssp(str(path), stop_time=n * plan.step_s, step_size=plan.step_s,
                          input={"T_m": torque})
    time_s = result["time"][:n]
    u = np.array([[0.0]] + [[torque(t)] for t in time_s[:-1]])  # one step late
    want = _reference(plan.fmu_path, {}, ["T_m"], ["x_table"], u, plan.step_s, time_s)
    assert np.ptp(want[:, 0]) > 0.0
    assert np.array_equal(result["x_table"][:n], want[:, 0])


# --------------------------------------------------------------------------- command line


def test_cli_writes_the_archive(tmp_path: Path, capsys) -> None:
    out = tmp_path / "machine.ssp"
    assert main(["export-ssp", "ballscrew", "--out", str(out), "--set",
                 "plant.J_m=6e-4"]) == EXIT_OK
    text = capsys.readouterr().out
    assert str(out) in text and "CAN bus" in text
    assert _ssv_values(out, "resources/ballscrew.ssv")["J_m"][1] == "0.0006"
    assert [p.name for p in tmp_path.iterdir()] == ["machine.ssp"]  # no temporary file left


def test_cli_exports_a_users_machine_file(tmp_path: Path) -> None:
    """A machine file by path, naming its own FMU file: the component is that FMU."""
    fmu = tmp_path / "my plant.fmu"
    shutil.copy(ensure_fmu("ballscrew"), fmu)
    text = (Path(__file__).parents[1] / "cosim" / "scenarios" / "ballscrew.toml").read_text()
    assert 'fmu = "ballscrew"' in text
    machine = tmp_path / "mill.toml"
    machine.write_text(text.replace('fmu = "ballscrew"', 'fmu = "my plant.fmu"')
                       .replace('name = "ballscrew"', 'name = "mill"'))
    out = tmp_path / "mill.ssp"
    assert main(["export-ssp", str(machine), "--out", str(out),
                 "--no-system-connectors"]) == EXIT_OK
    members = _members(out)
    assert sorted(members) == [SSD_NAME, "resources/mill.ssv", "resources/my_plant.fmu"]
    assert members["resources/my_plant.fmu"] == fmu.read_bytes()
    assert _ssd(out).find("ssd:System/ssd:Elements/ssd:Component", NS).get("name") == "my_plant"


@pytest.mark.parametrize(("argv", "named"), [
    (["nosuch"], "'nosuch'"),
    (["ballscrew", "--out", "{tmp}/missing/m.ssp"], "missing' does not exist"),
    (["ballscrew", "--out", "{tmp}/m.zip"], "ends in .ssp"),
    (["ballscrew", "--out", "{tmp}/folder.ssp"], "is a folder"),
    (["ballscrew", "--out", "{tmp}/file/m.ssp"], "is not a folder"),
    (["ballscrew", "--set", "plant.J_m=-1"], "J_m = -1 must be > 0"),
])
def test_cli_refuses_bad_input_naming_it(tmp_path: Path, capsys, argv: list[str],
                                         named: str) -> None:
    (tmp_path / "folder.ssp").mkdir()
    (tmp_path / "file").write_text("")
    before = sorted(p.name for p in tmp_path.iterdir())
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "m.ssp")]
    assert main(["export-ssp", *argv]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("cosim: error: ") and named in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


@pytest.mark.parametrize(("fmu_line", "named"), [
    (None, "machine.fmu is empty"),
    ('fmu = "gone/plant.fmu"', "machine.fmu = 'gone/plant.fmu': no such file"),
    ('fmu = "notes.fmu"', "is not an FMU"),
])
def test_cli_refuses_a_machine_without_a_plant_fmu(tmp_path: Path, capsys,
                                                   fmu_line: str | None, named: str) -> None:
    (tmp_path / "notes.fmu").write_text("not a zip archive")
    text = (Path(__file__).parents[1] / "cosim" / "scenarios" / "ballscrew.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("fmu = ")]
    if fmu_line is not None:
        lines.insert(lines.index("[machine]") + 1, fmu_line)
    machine = tmp_path / "bare.toml"
    machine.write_text("\n".join(lines) + "\n")
    out = tmp_path / "bare.ssp"
    assert main(["export-ssp", str(machine), "--out", str(out)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert named in err, err
    assert not out.exists()


def test_library_errors_are_cosim_errors(tmp_path: Path) -> None:
    with pytest.raises(SspExportError, match="ends in .ssp"):
        check_ssp_out(tmp_path / "m.txt")
    with pytest.raises(ScenarioError, match="neither a shipped plant"):
        plan_ssp(load_machine("ballscrew", ['machine.fmu="nosuchplant"'], check_fmu=False))


def test_an_enumeration_variable_is_named_as_left_out(tmp_path: Path) -> None:
    """A user's FMU with an Enumeration output: SSP needs an enumeration table for it, which
    this export does not write; the variable is left out and the scope annotation names it."""
    src = ensure_fmu("ballscrew")
    fmu = tmp_path / "enum_plant.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(fmu, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                xml = data.decode()
                n = xml.count("<ScalarVariable ")
                xml = xml.replace("</UnitDefinitions>", "</UnitDefinitions>\n  <TypeDefinitions>"
                                  '<SimpleType name="Gear"><Enumeration><Item name="low" '
                                  'value="1"/><Item name="high" value="2"/></Enumeration>'
                                  "</SimpleType></TypeDefinitions>", 1)
                xml = xml.replace("</ModelVariables>", '<ScalarVariable name="gear" '
                                  'valueReference="9999" causality="output" '
                                  'variability="discrete" initial="calculated"><Enumeration '
                                  'declaredType="Gear"/></ScalarVariable>\n  </ModelVariables>', 1)
                xml = xml.replace("<Outputs>", f'<Outputs>\n      <Unknown index="{n + 1}" />', 1)
                data = xml.encode()
            zout.writestr(item, data)
    assert any(v.name == "gear" and v.type == "Enumeration"
               for v in fmpy.read_model_description(str(fmu)).modelVariables)
    scenario = load_machine("ballscrew", [f'machine.fmu="{fmu}"'])
    out = tmp_path / "enum.ssp"
    plan = export_ssp(scenario, out)
    assert plan.skipped == ("gear (Enumeration output)",)
    assert "gear" not in {c.name for c in plan.connectors}
    ssd = _ssd(out)
    _schema("SystemStructureDescription.xsd").assertValid(ssd)
    assert [n.get("what") for n in ssd.iter(f"{{{NS['fdc']}}}NotIncluded")][-1] == (
        "gear (Enumeration output)")
    assert len(plan.outputs) == 73  # the ballscrew's outputs, all kept
