"""A machine's plant system as an SSP 1.0 archive (System Structure and Parameterization).

``cosim export-ssp MACHINE --out machine.ssp`` writes a zip archive that other
co-simulation masters load (libcosim of the Open Simulation Platform, fmpy's ``fmpy.ssp``):

* ``SystemStructure.ssd``: one system named after the machine, holding one component, the
  plant FMU, with a connector for every input, output and parameter of the FMU (its type,
  its unit and its description from the model description). Every input and output is
  also a connector of the system, connected to the component's, so the plant is driven and
  read at the system boundary; ``--no-system-connectors`` leaves those out, for libcosim,
  which refuses a connection without ``startElement`` or ``endElement`` (SSP's way of
  naming a connector of the enclosing system). ``ssd:Units`` repeats the FMU's unit
  definitions (SI base exponents); the default experiment starts at 0 s and carries the
  machine's bus cycle as its fixed step (the ``com.opensimulationplatform`` annotation
  libcosim reads).
* ``resources/<plant>.fmu``: the FMI 2.0 co-simulation FMU the machine runs, byte for byte.
* ``resources/<machine>.ssv``: the parameter set the component's ``ssd:ParameterBindings``
  names: the machine file's ``[plant]`` values as the run applies them (after the machine
  type's own settings and ``--set``), the drive tick (``tick`` from
  ``timing.drive_tick_us``, s) and ``<prefix>enable = false`` for each drive's firmware
  in the FMU.

What SSP cannot express stays in this tool, and the archive says so in the SSD's
``description`` and in a ``feeddrive-cosim.scope`` annotation: the CAN bus (CANopen
frames, PDO mapping, SYNC), the CiA 402 drives (state machine, SDO objects, unit scaling,
the gains they write at bring-up) and the CNC. The drive firmware compiled into the FMU is
switched off, so the plant's own inputs (motor torques, valve commands, disturbance
forces) act on it directly.
"""

from __future__ import annotations

import errno
import math
import os
import re
import tempfile
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from fmpy.model_description import ModelDescription

from cosim.errors import FmuCallError, OutputWriteError, ScenarioError, SspExportError
from cosim.fmu import FmuSlave
from cosim.plant_check import check_plant, read_plant_fmu, variable_unit
from cosim.plant_fmu import plant_fmu_path
from cosim.scenario import PlantValue, Scenario

#: Namespaces of SSP 1.0 (SystemStructureDescription, Common, ParameterValues).
SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
#: Namespace of the Open Simulation Platform's SSP annotations (libcosim's fixed step).
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: Namespace of this tool's scope annotation.
SCOPE_NS = "urn:feeddrive-cosim:ssp-scope"
#: ``type`` of this tool's annotation on the SSD (what the archive holds and what not).
SCOPE_ANNOTATION = "feeddrive-cosim.scope"
#: ``type`` of the annotation libcosim reads its algorithm from.
OSP_ANNOTATION = "com.opensimulationplatform"

#: The prefixes written (libcosim matches the prefixed tag names literally: ``ssd:System``).
NAMESPACES = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_NS, "fdc": SCOPE_NS}

#: Name of the SSD in the archive: the default one of SSP 1.0.
SSD_NAME = "SystemStructure.ssd"
#: FMI causality -> SSP connector kind of the component's connectors.
CONNECTOR_KINDS = {
    "input": "input",
    "output": "output",
    "parameter": "parameter",
    "calculatedParameter": "calculatedParameter",
}
#: FMI variable types that have an SSP connector type without an enumeration table.
CONNECTOR_TYPES = ("Real", "Integer", "Boolean", "String")
#: The SI base-unit exponents of a unit definition, in FMI's and SSP's order.
BASE_UNIT_EXPONENTS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed timestamps: the same machine gives the same archive
_SAFE = re.compile(r"[^A-Za-z0-9_.-]")

for _prefix, _uri in NAMESPACES.items():
    ET.register_namespace(_prefix, _uri)


@dataclass(frozen=True)
class SspConnector:
    """One connector of the plant component (an FMU variable).

    Attributes
    ----------
    name : str
        The FMU variable's name.
    kind : str
        ``input``, ``output``, ``parameter`` or ``calculatedParameter``.
    type : str
        ``Real``, ``Integer``, ``Boolean`` or ``String``.
    unit : str or None
        The FMU's unit of a Real (``N.m``, ``m/s``), defined in the SSD's ``ssd:Units``.
    description : str
        The FMU variable's description.
    """

    name: str
    kind: str
    type: str
    unit: str | None = None
    description: str = ""


@dataclass(frozen=True)
class SspParameter:
    """One value of the parameter set (``resources/<machine>.ssv``).

    Attributes
    ----------
    name : str
        The FMU parameter.
    type : str
        ``Real``, ``Integer`` or ``Boolean`` (the FMU variable's type).
    value : float, int or bool
        The value the run applies (in the FMU's unit).
    unit : str or None
        The FMU's unit of a Real.
    origin : str
        Where the value comes from (``[plant]``, ``timing.drive_tick_us``...).
    """

    name: str
    type: str
    value: PlantValue
    unit: str | None
    origin: str

    def text(self) -> str:
        """The value as an SSV ``value`` attribute (xs:double, xs:int or xs:boolean)."""
        if self.type == "Boolean":
            return "true" if self.value else "false"
        if self.type == "Integer":
            return str(int(self.value))
        return repr(float(self.value))


@dataclass(frozen=True)
class SspPlan:
    """What :func:`write_ssp` puts in the archive of one machine.

    Attributes
    ----------
    machine : str
        ``machine.name``: the SSD's, the system's and the parameter set's name.
    machine_type : str
        ``machine.type``.
    component : str
        The plant component's name (the FMU file's stem, made safe for a file name).
    fmu_path : pathlib.Path
        The plant FMU, copied into ``resources/``.
    fmu_guid : str
        The FMU's GUID.
    connectors : tuple of SspConnector
        Every input, output and parameter of the FMU, in model-description order.
    parameters : tuple of SspParameter
        The parameter set.
    units : dict of str to dict
        The unit definitions the connectors and parameters use: name -> SI exponents and
        ``factor``/``offset`` (those differing from 0 and 1).
    step_s : float
        The fixed communication step of the default experiment: the bus cycle, s.
    tick_s : float
        The drive tick (``tick``), s.
    axes : tuple of dict
        Per drive: ``name``, ``node_id``, ``firmware_prefix`` and the FMU variable of each
        port role the machine file names (``torque_in``, ``x_load``...).
    skipped : tuple of str
        FMU inputs, outputs or parameters without an SSP connector here (Enumeration or
        Binary variables), named in the scope annotation.
    system_connectors : bool
        The plant's inputs and outputs are also the system's connectors, connected to the
        component's (SSP 1.0's system boundary). False: the component alone, for libcosim
        (libcosimpy 0.0.6), which refuses a connection without ``startElement`` or
        ``endElement``, SSP's way of naming a connector of the enclosing system.
    """

    machine: str
    machine_type: str
    component: str
    fmu_path: Path
    fmu_guid: str
    connectors: tuple[SspConnector, ...]
    parameters: tuple[SspParameter, ...]
    units: dict[str, dict[str, float]]
    step_s: float
    tick_s: float
    axes: tuple[dict[str, Any], ...] = field(default_factory=tuple)
    skipped: tuple[str, ...] = ()
    system_connectors: bool = True

    @property
    def fmu_resource(self) -> str:
        """The FMU's member name in the archive (``resources/ballscrew.fmu``)."""
        return f"resources/{self.component}.fmu"

    @property
    def ssv_resource(self) -> str:
        """The parameter set's member name in the archive (``resources/ballscrew.ssv``)."""
        return f"resources/{safe_name(self.machine)}.ssv"

    @property
    def inputs(self) -> list[SspConnector]:
        """The connectors of the FMU's inputs (also the system's inputs)."""
        return [c for c in self.connectors if c.kind == "input"]

    @property
    def outputs(self) -> list[SspConnector]:
        """The connectors of the FMU's outputs (also the system's outputs)."""
        return [c for c in self.connectors if c.kind == "output"]

    def scope_text(self) -> str:
        """What the archive holds and what stays in this tool, in one paragraph (the SSD's
        ``description``; the CLI prints it)."""
        enables = [p.name for p in self.parameters if p.origin.startswith("machine.firmware")]
        firmware = (f"the drive firmware compiled into the FMU is switched off "
                    f"({', '.join(f'{n} = false' for n in enables)}), so the plant's own "
                    "inputs act on it directly" if enables else
                    "the FMU carries no drive firmware that this tool switches")
        boundary = (f"its {len(self.inputs)} inputs and {len(self.outputs)} outputs are the "
                    "system's connectors" if self.system_connectors else
                    f"its {len(self.inputs)} inputs and {len(self.outputs)} outputs are the "
                    "component's connectors only (no system connectors: the variant "
                    "libcosim loads)")
        return (
            f"Plant system of machine {self.machine!r} (type {self.machine_type}): the FMI "
            f"2.0 co-simulation FMU {self.fmu_resource} with the machine file's plant "
            f"parameters ({self.ssv_resource}); {boundary}. Not in this SSP, "
            "because SSP has no element for them: the CAN bus (CANopen frames, PDO "
            "mapping, SYNC), the CiA 402 drives (state machine, SDO objects, unit scaling, "
            "the gains they write at bring-up) and the CNC; they run in feeddrive-cosim. "
            f"{firmware[0].upper()}{firmware[1:]}."
        )


def safe_name(name: str) -> str:
    """``name`` as a file name and URI segment: characters other than letters, digits,
    ``_``, ``.`` and ``-`` become ``_`` (an empty name becomes ``plant``)."""
    return _SAFE.sub("_", name) or "plant"


# --------------------------------------------------------------------------- the plan


def _units(md: ModelDescription, names: set[str]) -> dict[str, dict[str, float]]:
    """The FMU's definitions of the units ``names`` (undefined ones are left out)."""
    out: dict[str, dict[str, float]] = {}
    for unit in md.unitDefinitions:
        if unit.name not in names:
            continue
        base = unit.baseUnit
        exps: dict[str, float] = {}
        if base is not None:
            exps = {e: int(getattr(base, e)) for e in BASE_UNIT_EXPONENTS
                    if int(getattr(base, e) or 0) != 0}
            if float(base.factor) != 1.0:
                exps["factor"] = float(base.factor)
            if float(base.offset) != 0.0:
                exps["offset"] = float(base.offset)
        out[unit.name] = exps
    return out


def plant_parameters(scenario: Scenario, md: ModelDescription) -> list[SspParameter]:
    """The parameter values the run applies to the plant FMU, as an SSP parameter set.

    The machine file's ``[plant]`` (in its order, as the machine type made it effective),
    then ``tick`` (the drive tick, when the FMU has it) and ``<prefix>enable = false`` for
    each drive's firmware in the FMU (the exported system is the plant without the drive).

    Parameters
    ----------
    scenario : Scenario
        The machine, as :func:`cosim.machines.load_machine` gives it.
    md : fmpy.model_description.ModelDescription
        The plant FMU's model description.

    Returns
    -------
    list of SspParameter

    Raises
    ------
    SspExportError
        For a ``[plant]`` key the FMU does not have, a type SSP cannot carry, or a Real
        that is not finite (xs:double has no value SSP tools agree on for them).
    """
    variables = {v.name: v for v in md.modelVariables}
    values: list[tuple[str, PlantValue, str]] = [
        (name, value, f"[plant] {name}") for name, value in scenario.plant.items()]
    if "tick" in variables:
        # as the run sets it: the tick in whole ns / 1e9 (100 µs is 1e-4, not 9.99...e-05)
        values.append(("tick", scenario.timing.drive_tick_us * 1000 / 1e9,
                       "timing.drive_tick_us"))
    for axis in scenario.axes:
        enable = axis.firmware_prefix + "enable" if axis.firmware_prefix else ""
        if enable in variables and all(enable != n for n, _, _ in values):
            values.append((enable, False, "machine.firmware_path: the plant without the drive"))
    out: list[SspParameter] = []
    for name, value, origin in values:
        var = variables.get(name)
        if var is None:
            raise SspExportError(f"plant.{name}: the plant FMU has no such variable")
        if var.type not in ("Real", "Integer", "Boolean"):
            raise SspExportError(f"plant.{name} = {value!r}: the FMU's {var.type} has no SSP "
                                 "parameter value here")
        if var.type == "Real" and not math.isfinite(float(value)):
            raise SspExportError(f"plant.{name} = {value!r}: not a finite number")
        out.append(SspParameter(name, var.type, value,
                                variable_unit(var) if var.type == "Real" else None, origin))
    return out


def _check_accepted(path: Path, parameters: list[SspParameter]) -> None:
    """Initialize the FMU with ``parameters`` once, as a master loading the archive will: a
    value the FMU refuses (it checks them at initialization) is refused here, named."""
    try:
        with FmuSlave(path) as slave:
            slave.initialize({p.name: p.value for p in parameters})
    except FmuCallError as err:
        raise ScenarioError(f"the plant FMU refused the [plant] parameters: {err}") from err


def plan_ssp(scenario: Scenario, fmu_path: Path | None = None, *,
             system_connectors: bool = True) -> SspPlan:
    """What the SSP archive of ``scenario`` holds (nothing is written).

    Parameters
    ----------
    scenario : Scenario
        The machine, as :func:`cosim.machines.load_machine` gives it.
    fmu_path : pathlib.Path, optional
        The plant FMU (default: the machine file's, a shipped plant built on demand).
    system_connectors : bool
        Expose the plant's inputs and outputs as the system's connectors (see
        :attr:`SspPlan.system_connectors`).

    Returns
    -------
    SspPlan

    Raises
    ------
    cosim.plant_check.PlantFmuError
        If the FMU is missing or no FMI 2.0 co-simulation FMU for this platform.
    cosim.plant_check.PlantShapeError
        If its variables do not fit the machine file.
    cosim.errors.ScenarioError
        If the FMU refuses the parameter set at initialization (the message names the
        value).
    SspExportError
        For a plant parameter SSP cannot carry (:func:`plant_parameters`).
    """
    path = Path(fmu_path) if fmu_path is not None else plant_fmu_path(scenario)
    md = read_plant_fmu(path)
    check_plant(md, scenario, drive_kind=scenario.machine.drive_type)
    connectors: list[SspConnector] = []
    skipped: list[str] = []
    for var in md.modelVariables:
        kind = CONNECTOR_KINDS.get(var.causality)
        if kind is None:
            continue
        if var.type not in CONNECTOR_TYPES:
            skipped.append(f"{var.name} ({var.type} {var.causality})")
            continue
        unit = variable_unit(var) if var.type == "Real" else None
        connectors.append(SspConnector(var.name, kind, var.type, unit, var.description or ""))
    parameters = plant_parameters(scenario, md)
    _check_accepted(path, parameters)
    units = _units(md, {c.unit for c in connectors if c.unit}
                   | {p.unit for p in parameters if p.unit})
    connectors = [c if c.unit is None or c.unit in units else
                  SspConnector(c.name, c.kind, c.type, None, c.description) for c in connectors]
    axes = tuple(
        {"name": ax.name, "node_id": ax.node_id, "firmware_prefix": ax.firmware_prefix,
         **{role: getattr(ax.ports, role) for role in
            ("torque_in", "torque_output", "theta_m", "omega_m", "x_load", "v_load",
             "a_load", "x_scale") if getattr(ax.ports, role)}}
        for ax in scenario.axes)
    return SspPlan(
        machine=scenario.machine.name, machine_type=scenario.machine.type,
        component=safe_name(path.stem), fmu_path=path, fmu_guid=md.guid,
        connectors=tuple(connectors), parameters=tuple(
            p if p.unit is None or p.unit in units else
            SspParameter(p.name, p.type, p.value, None, p.origin) for p in parameters),
        units=units, step_s=scenario.timing.bus_cycle_us * 1000 / 1e9,
        tick_s=scenario.timing.drive_tick_us * 1000 / 1e9, axes=axes, skipped=tuple(skipped),
        system_connectors=system_connectors,
    )


# --------------------------------------------------------------------------- the XML


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _units_element(parent: ET.Element, ns: str, units: Mapping[str, Mapping[str, float]]) -> None:
    """``<ns:Units>`` of ``ssc:Unit`` definitions under ``parent`` (none when empty)."""
    if not units:
        return
    el = ET.SubElement(parent, _q(ns, "Units"))
    for name in sorted(units):
        unit = ET.SubElement(el, _q(SSC_NS, "Unit"), name=name)
        ET.SubElement(unit, _q(SSC_NS, "BaseUnit"),
                      {k: (str(int(v)) if k in BASE_UNIT_EXPONENTS else repr(float(v)))
                       for k, v in units[name].items()})


def _document(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _generation_tool() -> str:
    from cosim import __version__

    return f"feeddrive-cosim {__version__}"


def ssv_document(plan: SspPlan) -> bytes:
    """The parameter set ``resources/<machine>.ssv`` (SSP 1.0 SystemStructureParameterValues).

    Parameters
    ----------
    plan : SspPlan

    Returns
    -------
    bytes
        UTF-8 XML.
    """
    root = ET.Element(_q(SSV_NS, "ParameterSet"), {
        "version": "1.0", "name": plan.machine,
        "description": f"the plant parameters of machine {plan.machine!r} as its run "
                       "applies them",
        "generationTool": _generation_tool()})
    params = ET.SubElement(root, _q(SSV_NS, "Parameters"))
    for p in plan.parameters:
        el = ET.SubElement(params, _q(SSV_NS, "Parameter"), name=p.name, description=p.origin)
        attrs = {"value": p.text()}
        if p.unit:
            attrs["unit"] = p.unit
        ET.SubElement(el, _q(SSV_NS, p.type), attrs)
    _units_element(root, SSV_NS, {p.unit: plan.units[p.unit] for p in plan.parameters
                                  if p.unit})
    return _document(root)


def _connector(parent: ET.Element, c: SspConnector, kind: str) -> None:
    attrs = {"name": c.name, "kind": kind}
    if c.description:
        attrs["description"] = c.description
    el = ET.SubElement(parent, _q(SSD_NS, "Connector"), attrs)
    ET.SubElement(el, _q(SSC_NS, c.type), {"unit": c.unit} if c.unit else {})


def _scope_annotation(parent: ET.Element, plan: SspPlan) -> None:
    """This tool's annotation: the machine, its drives' ports and what is not in the SSP."""
    annotations = ET.SubElement(parent, _q(SSD_NS, "Annotations"))
    ann = ET.SubElement(annotations, _q(SSC_NS, "Annotation"), type=SCOPE_ANNOTATION)
    scope = ET.SubElement(ann, _q(SCOPE_NS, "Scope"), {
        "machine": plan.machine, "machineType": plan.machine_type,
        "plantComponent": plan.component, "fmuGuid": plan.fmu_guid,
        "busCycle": repr(plan.step_s), "driveTick": repr(plan.tick_s), "unit": "s"})
    ET.SubElement(scope, _q(SCOPE_NS, "Included")).text = (
        f"the plant FMU {plan.fmu_resource}, its parameters {plan.ssv_resource}, its inputs "
        "and outputs as " + ("the system's connectors" if plan.system_connectors else
                             "the component's connectors (no system connectors)"))
    for what, why in (
        ("CAN bus", "CANopen frames, PDO mapping and SYNC between the drives and the CNC"),
        ("CiA 402 drives", ("state machine, SDO objects, unit scaling and the gains "
                            "they write into the firmware at bring-up")),
        ("CNC", "position loop, interpolation and part programs"),
    ):
        ET.SubElement(scope, _q(SCOPE_NS, "NotIncluded"), what=what).text = (
            f"{why}: SSP has no element for it; it runs in feeddrive-cosim")
    for name in plan.skipped:
        ET.SubElement(scope, _q(SCOPE_NS, "NotIncluded"), what=name).text = (
            "a variable without an SSP connector type in this export")
    for axis in plan.axes:
        ET.SubElement(scope, _q(SCOPE_NS, "Axis"),
                      {k: str(v) for k, v in axis.items() if v not in ("", None)})


def ssd_document(plan: SspPlan) -> bytes:
    """``SystemStructure.ssd`` (SSP 1.0 SystemStructureDescription) of the plan.

    Parameters
    ----------
    plan : SspPlan

    Returns
    -------
    bytes
        UTF-8 XML.
    """
    text = plan.scope_text()
    root = ET.Element(_q(SSD_NS, "SystemStructureDescription"), {
        "version": "1.0", "name": plan.machine, "description": text,
        "generationTool": _generation_tool()})
    system = ET.SubElement(root, _q(SSD_NS, "System"), name=plan.machine, description=text)
    if plan.system_connectors:
        sys_conns = ET.SubElement(system, _q(SSD_NS, "Connectors"))
        for c in plan.inputs + plan.outputs:
            _connector(sys_conns, c, c.kind)
    elements = ET.SubElement(system, _q(SSD_NS, "Elements"))
    comp = ET.SubElement(elements, _q(SSD_NS, "Component"), {
        "name": plan.component, "type": "application/x-fmu-sharedlibrary",
        "source": plan.fmu_resource,
        "description": "the plant FMU (FMI 2.0 co-simulation)"})
    comp_conns = ET.SubElement(comp, _q(SSD_NS, "Connectors"))
    for c in plan.connectors:
        _connector(comp_conns, c, c.kind)
    bindings = ET.SubElement(comp, _q(SSD_NS, "ParameterBindings"))
    ET.SubElement(bindings, _q(SSD_NS, "ParameterBinding"), {
        "type": "application/x-ssp-parameter-set", "source": plan.ssv_resource})
    if plan.system_connectors and plan.inputs + plan.outputs:
        connections = ET.SubElement(system, _q(SSD_NS, "Connections"))
        for c in plan.inputs:  # system input -> plant input (no startElement: the system)
            ET.SubElement(connections, _q(SSD_NS, "Connection"), {
                "startConnector": c.name, "endElement": plan.component,
                "endConnector": c.name})
        for c in plan.outputs:  # plant output -> system output (no endElement: the system)
            ET.SubElement(connections, _q(SSD_NS, "Connection"), {
                "startElement": plan.component, "startConnector": c.name,
                "endConnector": c.name})
    _units_element(root, SSD_NS, {u: plan.units[u] for u in
                                  sorted({c.unit for c in plan.connectors if c.unit})})
    experiment = ET.SubElement(root, _q(SSD_NS, "DefaultExperiment"), startTime="0.0")
    osp = ET.SubElement(ET.SubElement(experiment, _q(SSD_NS, "Annotations")),
                        _q(SSC_NS, "Annotation"), type=OSP_ANNOTATION)
    algorithm = ET.SubElement(osp, _q(OSP_NS, "Algorithm"))
    ET.SubElement(algorithm, _q(OSP_NS, "FixedStepAlgorithm"), baseStepSize=repr(plan.step_s))
    _scope_annotation(root, plan)
    return _document(root)


# --------------------------------------------------------------------------- the archive


def check_ssp_out(out: Path) -> Path:
    """Refuse an ``--out`` that cannot become an SSP archive, before anything is built.

    Parameters
    ----------
    out : pathlib.Path
        The archive to write (an existing file is replaced).

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    SspExportError
        Naming ``out``: it does not end in ``.ssp``, is a folder, or its folder does not
        exist, is no folder or is not writable.
    """
    out = Path(out)
    if out.suffix.lower() != ".ssp":
        raise SspExportError(f"--out {str(out)!r}: an SSP archive's name ends in .ssp")
    if out.is_dir():
        raise SspExportError(f"--out {str(out)!r} is a folder; name the .ssp file to write")
    folder = out.parent
    if not folder.exists():
        raise SspExportError(f"--out {str(out)!r}: the folder {str(folder)!r} does not exist")
    if not folder.is_dir():
        raise SspExportError(f"--out {str(out)!r}: {str(folder)!r} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise SspExportError(f"--out {str(out)!r}: the folder {str(folder)!r} is not writable")
    if out.exists() and not os.access(out, os.W_OK):
        raise SspExportError(f"--out {str(out)!r}: the file is read-only")
    return out


def _member(zf: zipfile.ZipFile, name: str, data: bytes) -> None:
    info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    zf.writestr(info, data)


def write_ssp(plan: SspPlan, out: Path) -> Path:
    """Write the archive of ``plan`` to ``out`` (into a temporary file beside it, then moved
    into place: a reader never sees a partial archive, a failure leaves none).

    Parameters
    ----------
    plan : SspPlan
    out : pathlib.Path
        The ``.ssp`` file (replaced when it exists).

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    SspExportError
        When ``out`` cannot be written (:func:`check_ssp_out`, or the write fails).
    cosim.errors.OutputWriteError
        When the disk is full (no space, quota, file too large).
    """
    out = check_ssp_out(out)
    try:
        fmu = plan.fmu_path.read_bytes()
    except OSError as err:
        raise SspExportError(f"plant FMU {plan.fmu_path}: cannot be read "
                             f"({err.strerror or err})") from err
    tmp: str | None = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
        with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w") as zf:
            _member(zf, SSD_NAME, ssd_document(plan))
            _member(zf, plan.ssv_resource, ssv_document(plan))
            _member(zf, plan.fmu_resource, fmu)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
        tmp = None
    except OSError as err:
        if err.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            raise OutputWriteError(f"{out}: {err.strerror or err}; nothing was written",
                                   errno=err.errno, filename=str(out)) from err
        raise SspExportError(f"--out {str(out)!r}: cannot be written "
                             f"({err.strerror or err})") from err
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
    return out


def export_ssp(scenario: Scenario, out: Path, fmu_path: Path | None = None, *,
               system_connectors: bool = True) -> SspPlan:
    """Write the plant system of ``scenario`` as the SSP 1.0 archive ``out``.

    Parameters
    ----------
    scenario : Scenario
        The machine, as :func:`cosim.machines.load_machine` gives it.
    out : pathlib.Path
        The ``.ssp`` file.
    fmu_path : pathlib.Path, optional
        The plant FMU (default: the machine file's).
    system_connectors : bool
        Expose the plant's inputs and outputs as the system's connectors (False: the
        variant libcosim loads, :attr:`SspPlan.system_connectors`).

    Returns
    -------
    SspPlan
        What was written.

    Raises
    ------
    SspExportError, cosim.errors.OutputWriteError, cosim.errors.ScenarioError
        See :func:`check_ssp_out`, :func:`plan_ssp` and :func:`write_ssp`.
    """
    check_ssp_out(out)  # before a shipped plant is built
    plan = plan_ssp(scenario, fmu_path, system_connectors=system_connectors)
    write_ssp(plan, out)
    return plan


__all__ = [
    "NAMESPACES",
    "SSD_NAME",
    "SspConnector",
    "SspParameter",
    "SspPlan",
    "check_ssp_out",
    "export_ssp",
    "plan_ssp",
    "plant_parameters",
    "safe_name",
    "ssd_document",
    "ssv_document",
    "write_ssp",
]
