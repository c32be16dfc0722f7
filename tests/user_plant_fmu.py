"""A user's own plant FMU, built by a different exporter than the project's (test fixture).

The project has to commission FMUs it did not build itself.  This module is such a foreign
exporter: a two-inertia torsional feed drive (motor -- elastic ballscrew -- table, torque in)
with hand-written FMI 2.0 Co-Simulation glue in the style of the Modelica Reference FMUs
(``tests/user_plant/two_inertia.c``), a modelDescription.xml written here with Modelica-style
names, UnitDefinitions and TypeDefinitions, and a plain ``gcc`` build against the FMI 2.0
headers that ship with fmpy.  Nothing from ``fmus/`` is used.

``build_user_fmu(out_dir)`` makes the single-axis FMU ``TwoInertiaFeedDrive.fmu``:

* inputs ``motor.tau`` [N.m], ``table.F`` [N] (an external force opposing positive travel);
* outputs ``motor.phi`` [rad], ``motor.w`` [rad/s], ``table.s`` [m], ``table.v`` [m/s],
  ``table.a`` [m/s2];
* fixed parameters ``J_motor``, ``J_load``, ``k_shaft``, ``d_shaft``, ``b_motor``, ``b_load``,
  ``lead`` (defaults: :data:`SINGLE_AXIS_PARAMETERS`);
* ``time`` (independent) and the local Integer ``solver.nSubSteps`` (RK4 sub-steps of the last
  ``fmi2DoStep``: ``ceil(h / 10 us)``).

``build_user_fmu(out_dir, two_axis=True)`` makes ``TwoInertiaXYTable.fmu``: two independent
axes with the same variables prefixed ``x.`` and ``y.`` (defaults: :data:`XY_PARAMETERS`).

``make_bad_fmus(out_dir)`` makes FMUs a loader must refuse (FMI 1.0, FMI 3.0, Model Exchange
only, not a zip, no modelDescription.xml).

:func:`state_space` gives the exact linear model of one axis, for expected responses and modes.
"""

from __future__ import annotations

import hashlib
import math
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

SOURCE_DIR = Path(__file__).resolve().parent / "user_plant"
C_SOURCE = SOURCE_DIR / "two_inertia.c"

SINGLE_AXIS_MODEL_IDENTIFIER = "TwoInertiaFeedDrive"
XY_MODEL_IDENTIFIER = "TwoInertiaXYTable"

H_MAX = 1.0e-5
"""Largest internal RK4 step of the FMU [s] (each doStep uses ceil(h / H_MAX) equal steps)."""

CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-Wall")

# value-reference layout of two_inertia.c (Real): time 0, axis i at 1 + 20 i + offset
VR_TIME = 0
VR_AXIS_BASE = 1
VR_AXIS_STRIDE = 20
VR_N_SUB_STEPS = 100  # Integer

SINGLE_AXIS_PARAMETERS: dict[str, float] = {
    "J_motor": 5.0853e-4,  # kg.m2
    "J_load": 2.6274e-4,  # kg.m2
    "k_shaft": 418.15,  # N.m/rad
    "d_shaft": 0.0121,  # N.m.s/rad
    "b_motor": 0.0,  # N.m.s/rad
    "b_load": 0.0,  # N.m.s/rad
    "lead": 0.020,  # m per screw revolution
}
"""Defaults of the single-axis FMU (the textbook ballscrew), keyed by FMU variable name."""

X_AXIS_PARAMETERS: dict[str, float] = dict(SINGLE_AXIS_PARAMETERS)
Y_AXIS_PARAMETERS: dict[str, float] = dict(SINGLE_AXIS_PARAMETERS, J_load=1.8e-4)
XY_PARAMETERS: dict[str, float] = {
    **{f"x.{name}": value for name, value in X_AXIS_PARAMETERS.items()},
    **{f"y.{name}": value for name, value in Y_AXIS_PARAMETERS.items()},
}
"""Defaults of the X-Y FMU keyed by FMU variable name (``x.J_motor``, ``y.J_load``, ...)."""


class CompilerNotFoundError(RuntimeError):
    """No gcc on PATH: the user FMUs cannot be built (tests skip on this, and only this)."""


# --------------------------------------------------------------------------------------------
# the exact linear model (for tests)
# --------------------------------------------------------------------------------------------


def state_space(parameters: dict[str, float] = SINGLE_AXIS_PARAMETERS):
    """(A, B, C, D) of one axis: x = [phi_m, w_m, phi_L, w_L], u = [motor.tau, table.F],
    y = [motor.phi, motor.w, table.s, table.v, table.a].  Keys without an axis prefix."""
    import numpy as np

    p = parameters
    jm, jl, k, d = p["J_motor"], p["J_load"], p["k_shaft"], p["d_shaft"]
    bm, bl, r = p["b_motor"], p["b_load"], p["lead"] / (2.0 * math.pi)
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-k / jm, -(d + bm) / jm, k / jm, d / jm],
            [0.0, 0.0, 0.0, 1.0],
            [k / jl, d / jl, -k / jl, -(d + bl) / jl],
        ]
    )
    b = np.array([[0.0, 0.0], [1.0 / jm, 0.0], [0.0, 0.0], [0.0, -r / jl]])
    c = np.zeros((5, 4))
    c[0, 0] = c[1, 1] = 1.0
    c[2, 2] = c[3, 3] = r
    c[4] = r * a[3]
    dd = np.zeros((5, 2))
    dd[4] = r * b[3]
    return a, b, c, dd


def free_free_frequency(parameters: dict[str, float] = SINGLE_AXIS_PARAMETERS) -> float:
    """Undamped free-free torsional mode sqrt(k (1/J_m + 1/J_L)) [rad/s] (1553.6 by default)."""
    p = parameters
    return math.sqrt(p["k_shaft"] * (1.0 / p["J_motor"] + 1.0 / p["J_load"]))


# --------------------------------------------------------------------------------------------
# modelDescription.xml
# --------------------------------------------------------------------------------------------

# unit name: (base-unit exponents, display units {name: factor})
_UNITS: dict[str, tuple[dict[str, int], dict[str, float]]] = {
    "s": ({"s": 1}, {"ms": 1e3}),
    "rad": ({"rad": 1}, {"deg": 180.0 / math.pi}),
    "rad/s": ({"rad": 1, "s": -1}, {"rpm": 30.0 / math.pi}),
    "m": ({"m": 1}, {"mm": 1e3}),
    "m/s": ({"m": 1, "s": -1}, {"mm/s": 1e3, "m/min": 60.0}),
    "m/s2": ({"m": 1, "s": -2}, {}),
    "N": ({"kg": 1, "m": 1, "s": -2}, {}),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, {}),
    "kg.m2": ({"kg": 1, "m": 2}, {}),
    "N.m/rad": ({"kg": 1, "m": 2, "s": -2, "rad": -1}, {}),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, {}),
}

# Modelica.Units.SI type: (quantity, unit)
_TYPES: dict[str, tuple[str, str]] = {
    "Modelica.Units.SI.Time": ("Time", "s"),
    "Modelica.Units.SI.Torque": ("Torque", "N.m"),
    "Modelica.Units.SI.Force": ("Force", "N"),
    "Modelica.Units.SI.Angle": ("Angle", "rad"),
    "Modelica.Units.SI.AngularVelocity": ("AngularVelocity", "rad/s"),
    "Modelica.Units.SI.Position": ("Length", "m"),
    "Modelica.Units.SI.Velocity": ("Velocity", "m/s"),
    "Modelica.Units.SI.Acceleration": ("Acceleration", "m/s2"),
    "Modelica.Units.SI.MomentOfInertia": ("MomentOfInertia", "kg.m2"),
    "Modelica.Units.SI.RotationalSpringConstant": ("RotationalSpringConstant", "N.m/rad"),
    "Modelica.Units.SI.RotationalDampingConstant": ("RotationalDampingConstant", "N.m.s/rad"),
    "Modelica.Units.SI.Length": ("Length", "m"),
}

# per-axis variables in value-reference offset order (enum AxisVariable in two_inertia.c):
# (name, causality, type, displayUnit, description)
_AXIS_VARIABLES: tuple[tuple[str, str, str, str | None, str], ...] = (
    ("motor.tau", "input", "Torque", None, "Motor air-gap torque on the motor inertia"),
    (
        "table.F",
        "input",
        "Force",
        None,
        "External force on the table (cutting/process force), positive opposing positive travel",
    ),
    ("motor.phi", "output", "Angle", "deg", "Motor angle (screw drive end)"),
    ("motor.w", "output", "AngularVelocity", "rpm", "Motor angular velocity"),
    ("table.s", "output", "Position", "mm", "Table position (lead/(2 pi) times the load angle)"),
    ("table.v", "output", "Velocity", "mm/s", "Table velocity"),
    ("table.a", "output", "Acceleration", None, "Table acceleration"),
    (
        "J_motor",
        "parameter",
        "MomentOfInertia",
        None,
        "Rotor inertia of the motor, with coupling and screw drive end",
    ),
    (
        "J_load",
        "parameter",
        "MomentOfInertia",
        None,
        "Load inertia: screw and table reflected to the screw",
    ),
    (
        "k_shaft",
        "parameter",
        "RotationalSpringConstant",
        None,
        "Torsional stiffness between motor and load (screw, nut, bearings)",
    ),
    (
        "d_shaft",
        "parameter",
        "RotationalDampingConstant",
        None,
        "Torsional damping between motor and load",
    ),
    (
        "b_motor",
        "parameter",
        "RotationalDampingConstant",
        None,
        "Viscous friction of the motor side to ground",
    ),
    (
        "b_load",
        "parameter",
        "RotationalDampingConstant",
        None,
        "Viscous friction of the load side (guideways) to ground",
    ),
    ("lead", "parameter", "Length", None, "Ballscrew lead: table travel per screw revolution"),
)


def _axis_prefixes(two_axis: bool) -> tuple[str, ...]:
    return ("x.", "y.") if two_axis else ("",)


def variable_names(two_axis: bool = False) -> list[str]:
    """All variable names of the FMU, in modelDescription order."""
    names = ["time"]
    for prefix in _axis_prefixes(two_axis):
        names += [prefix + v[0] for v in _AXIS_VARIABLES]
    return names + ["solver.nSubSteps"]


def value_references(two_axis: bool = False) -> dict[str, int]:
    """Variable name -> value reference (Reals; ``solver.nSubSteps`` is an Integer)."""
    refs = {"time": VR_TIME}
    for axis, prefix in enumerate(_axis_prefixes(two_axis)):
        for offset, v in enumerate(_AXIS_VARIABLES):
            refs[prefix + v[0]] = VR_AXIS_BASE + VR_AXIS_STRIDE * axis + offset
    refs["solver.nSubSteps"] = VR_N_SUB_STEPS
    return refs


def _fmt(value: float) -> str:
    return repr(float(value))


def _unit_definitions() -> str:
    lines = ["  <UnitDefinitions>"]
    for name, (base, displays) in _UNITS.items():
        exps = " ".join(f'{k}="{v}"' for k, v in base.items())
        if displays:
            lines.append(f"    <Unit name={quoteattr(name)}>")
            lines.append(f"      <BaseUnit {exps}/>")
            for dname, factor in displays.items():
                lines.append(
                    f"      <DisplayUnit name={quoteattr(dname)} factor={quoteattr(_fmt(factor))}/>"
                )
            lines.append("    </Unit>")
        else:
            lines.append(f"    <Unit name={quoteattr(name)}>")
            lines.append(f"      <BaseUnit {exps}/>")
            lines.append("    </Unit>")
    lines.append("  </UnitDefinitions>")
    return "\n".join(lines)


def _type_definitions() -> str:
    lines = ["  <TypeDefinitions>"]
    for name, (quantity, unit) in _TYPES.items():
        lines.append(f"    <SimpleType name={quoteattr(name)}>")
        lines.append(f"      <Real quantity={quoteattr(quantity)} unit={quoteattr(unit)}/>")
        lines.append("    </SimpleType>")
    lines.append("  </TypeDefinitions>")
    return "\n".join(lines)


def _model_description(
    model_identifier: str, guid: str, *, two_axis: bool, interface: str = "CoSimulation"
) -> str:
    """modelDescription.xml (FMI 2.0) of the single-axis or X-Y FMU; interface
    "CoSimulation" (the real one) or "ModelExchange" (for the refused me_only FMU)."""
    parameters = XY_PARAMETERS if two_axis else SINGLE_AXIS_PARAMETERS
    refs = value_references(two_axis)
    what = (
        "an X-Y table of two independent two-inertia axes"
        if two_axis
        else "a two-inertia torsional feed drive (ballscrew)"
    )
    if interface == "CoSimulation":
        interface_xml = (
            f'  <CoSimulation modelIdentifier="{model_identifier}"\n'
            '                needsExecutionTool="false"\n'
            '                canHandleVariableCommunicationStepSize="true"\n'
            '                canInterpolateInputs="false"\n'
            '                maxOutputDerivativeOrder="0"\n'
            '                canRunAsynchronuously="false"\n'
            '                canBeInstantiatedOnlyOncePerProcess="false"\n'
            '                canNotUseMemoryManagementFunctions="false"\n'
            '                canGetAndSetFMUstate="true"\n'
            '                canSerializeFMUstate="true"\n'
            '                providesDirectionalDerivative="false">\n'
            "    <SourceFiles>\n"
            '      <File name="two_inertia.c"/>\n'
            "    </SourceFiles>\n"
            "  </CoSimulation>"
        )
    elif interface == "ModelExchange":
        interface_xml = (
            f'  <ModelExchange modelIdentifier="{model_identifier}"\n'
            '                 canGetAndSetFMUstate="true"\n'
            '                 canSerializeFMUstate="true"/>'
        )
    else:
        raise ValueError(f"unknown interface {interface!r}")

    variables = []
    index = {}  # name -> 1-based index in ModelVariables

    def add(xml: str, name: str) -> None:
        variables.append(xml)
        index[name] = len(variables)

    add(
        '    <ScalarVariable name="time" valueReference="0" causality="independent" '
        'variability="continuous" description="Simulation time">\n'
        '      <Real declaredType="Modelica.Units.SI.Time" unit="s"/>\n'
        "    </ScalarVariable>",
        "time",
    )
    outputs = []
    for prefix in _axis_prefixes(two_axis):
        for name, causality, type_, display, description in _AXIS_VARIABLES:
            full = prefix + name
            declared = f"Modelica.Units.SI.{type_}"
            unit = _TYPES[declared][1]
            attrs = f'name={quoteattr(full)} valueReference="{refs[full]}"'
            axis_text = f"{prefix[0].upper()} axis: " if prefix else ""
            attrs += f" description={quoteattr(axis_text + description)}"
            real = f"declaredType={quoteattr(declared)} unit={quoteattr(unit)}"
            if display:
                real += f" displayUnit={quoteattr(display)}"
            if causality == "input":
                attrs += ' causality="input" variability="continuous"'
                real += ' start="0.0"'
            elif causality == "output":
                attrs += ' causality="output" variability="continuous" initial="calculated"'
                outputs.append(full)
            else:
                attrs += ' causality="parameter" variability="fixed" initial="exact"'
                real += f" start={quoteattr(_fmt(parameters[full]))}"
            add(f"    <ScalarVariable {attrs}>\n      <Real {real}/>\n    </ScalarVariable>", full)
    add(
        f'    <ScalarVariable name="solver.nSubSteps" valueReference="{VR_N_SUB_STEPS}" '
        'causality="local" variability="discrete" initial="calculated" '
        'description="Number of equal RK4 sub-steps (ceil(h / 10 us)) of the last fmi2DoStep">\n'
        "      <Integer/>\n"
        "    </ScalarVariable>",
        "solver.nSubSteps",
    )

    # direct feedthrough: only table.a depends on an input (table.F) within the same step
    output_lines = []
    for name in outputs:
        if name.endswith("table.a"):
            force = name[: -len("table.a")] + "table.F"
            output_lines.append(
                f'      <Unknown index="{index[name]}" dependencies="{index[force]}"'
                ' dependenciesKind="fixed"/>'
            )
        else:
            output_lines.append(
                f'      <Unknown index="{index[name]}" dependencies="" dependenciesKind=""/>'
            )
    initial_lines = [f'      <Unknown index="{index[name]}"/>' for name in outputs]

    return "\n".join(
        [
            '<?xml version="1.0" encoding="UTF-8"?>',
            '<fmiModelDescription fmiVersion="2.0"',
            f'  modelName="{model_identifier}"',
            f'  guid="{guid}"',
            f"  description={quoteattr('Two-inertia feed drive, torque in: ' + what)}",
            '  author="tests/user_plant (a user model, not built by fmus/build.py)"',
            '  version="1.0"',
            '  generationTool="tests/user_plant_fmu.py: hand-written FMI 2.0 glue, gcc"',
            '  variableNamingConvention="structured"',
            '  numberOfEventIndicators="0">',
            interface_xml,
            _unit_definitions(),
            _type_definitions(),
            "  <LogCategories>",
            '    <Category name="logStatusError" description="Errors (always logged)"/>',
            '    <Category name="logAll" description="Everything else (with debug logging on)"/>',
            "  </LogCategories>",
            '  <DefaultExperiment startTime="0.0" stopTime="0.1" stepSize="0.000125"/>',
            "  <ModelVariables>",
            *variables,
            "  </ModelVariables>",
            "  <ModelStructure>",
            "    <Outputs>",
            *output_lines,
            "    </Outputs>",
            "    <InitialUnknowns>",
            *initial_lines,
            "    </InitialUnknowns>",
            "  </ModelStructure>",
            "</fmiModelDescription>",
            "",
        ]
    )


def _guid(model_identifier: str, two_axis: bool) -> str:
    """Deterministic guid: changes with the C source and the default parameters."""
    digest = hashlib.sha256()
    digest.update(C_SOURCE.read_bytes())
    digest.update(
        repr(sorted((XY_PARAMETERS if two_axis else SINGLE_AXIS_PARAMETERS).items())).encode()
    )
    return (
        "{"
        + str(uuid.uuid5(uuid.NAMESPACE_URL, f"user-plant:{model_identifier}:{digest.hexdigest()}"))
        + "}"
    )


def _config_h(model_identifier: str, guid: str, two_axis: bool) -> str:
    return (
        f"/* config.h of {model_identifier} (written by tests/user_plant_fmu.py) */\n"
        "#ifndef TWO_INERTIA_CONFIG_H\n"
        "#define TWO_INERTIA_CONFIG_H\n"
        f'#define MODEL_IDENTIFIER_STRING "{model_identifier}"\n'
        f'#define MODEL_GUID "{guid}"\n'
        f"#define N_AXES {2 if two_axis else 1}\n"
        "#endif\n"
    )


# --------------------------------------------------------------------------------------------
# building
# --------------------------------------------------------------------------------------------


def fmi2_header_dir() -> Path:
    """The FMI 2.0 headers shipped with fmpy (fmi2Functions.h, ...)."""
    import fmpy

    path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise RuntimeError(f"fmpy ships no FMI 2.0 headers in {path}")
    return path


def _platform() -> tuple[str, str]:
    import fmpy

    if not fmpy.platform.startswith("linux"):
        raise RuntimeError(f"the user FMU is built with gcc for Linux only, not {fmpy.platform}")
    return fmpy.platform, fmpy.sharedLibraryExtension


def build_user_fmu(out_dir: Path, *, two_axis: bool = False) -> Path:
    """Build the single-axis (or, with two_axis, the X-Y) user FMU into out_dir; returns the
    path of ``<out_dir>/<modelIdentifier>.fmu``.

    Raises CompilerNotFoundError (a RuntimeError) without gcc, RuntimeError if gcc fails.
    """
    gcc = shutil.which("gcc")
    if gcc is None:
        raise CompilerNotFoundError("gcc not found on PATH: cannot build the user plant FMU")
    platform, extension = _platform()
    model_identifier = XY_MODEL_IDENTIFIER if two_axis else SINGLE_AXIS_MODEL_IDENTIFIER
    guid = _guid(model_identifier, two_axis)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_path = out_dir / f"{model_identifier}.fmu"

    with tempfile.TemporaryDirectory(prefix=f"{model_identifier}-", dir=out_dir) as tmp:
        stage = Path(tmp)
        sources = stage / "sources"
        binaries = stage / "binaries" / platform
        sources.mkdir()
        binaries.mkdir(parents=True)
        shutil.copyfile(C_SOURCE, sources / C_SOURCE.name)
        (sources / "config.h").write_text(_config_h(model_identifier, guid, two_axis))
        (stage / "modelDescription.xml").write_text(
            _model_description(model_identifier, guid, two_axis=two_axis), encoding="utf-8"
        )
        library = binaries / f"{model_identifier}{extension}"
        command = [
            gcc,
            *CFLAGS,
            f"-I{sources}",
            f"-I{fmi2_header_dir()}",
            "-o",
            str(library),
            str(sources / C_SOURCE.name),
            "-lm",
        ]
        result = subprocess.run(command, check=False, capture_output=True, text=True)
        if result.returncode != 0:
            raise RuntimeError(
                f"gcc failed ({result.returncode}) building {model_identifier}:\n"
                f"{' '.join(command)}\n{result.stderr}"
            )
        if result.stderr.strip():
            (stage / "documentation").mkdir()
            (stage / "documentation" / "build-warnings.txt").write_text(result.stderr)
        tmp_fmu = stage / fmu_path.name
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(stage.rglob("*")):
                if path.is_file() and path != tmp_fmu:
                    zf.write(path, path.relative_to(stage).as_posix())
        tmp_fmu.replace(fmu_path)
    return fmu_path


# --------------------------------------------------------------------------------------------
# FMUs a loader must refuse
# --------------------------------------------------------------------------------------------

_BAD_GUID = "{00000000-0000-4000-8000-00000000bad0}"


def _fmi1_model_description() -> str:
    """An FMI 1.0 Co-Simulation (stand-alone) modelDescription of the single axis."""
    refs = value_references()
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiModelDescription fmiVersion="1.0" modelName="TwoInertiaFeedDrive"',
        '  modelIdentifier="TwoInertiaFeedDrive" guid="' + _BAD_GUID + '"',
        '  numberOfContinuousStates="4" numberOfEventIndicators="0"',
        '  variableNamingConvention="structured">',
        "  <ModelVariables>",
    ]
    for name, causality, _type, _display, description in _AXIS_VARIABLES:
        vr = refs[name]
        if causality == "parameter":
            attrs = 'variability="parameter"'
            real = f'<Real start="{_fmt(SINGLE_AXIS_PARAMETERS[name])}"/>'
        elif causality == "input":
            attrs = 'causality="input"'
            real = '<Real start="0.0"/>'
        else:
            attrs = 'causality="output"'
            real = "<Real/>"
        lines.append(
            f'    <ScalarVariable name={quoteattr(name)} valueReference="{vr}" '
            f"description={quoteattr(description)} {attrs}>{real}</ScalarVariable>"
        )
    lines += [
        "  </ModelVariables>",
        "  <Implementation>",
        "    <CoSimulation_StandAlone>",
        '      <Capabilities canHandleVariableCommunicationStepSize="true"/>',
        "    </CoSimulation_StandAlone>",
        "  </Implementation>",
        "</fmiModelDescription>",
        "",
    ]
    return "\n".join(lines)


def _fmi3_model_description() -> str:
    """An FMI 3.0 Co-Simulation modelDescription of the single axis."""
    refs = value_references()
    time = (
        '    <Float64 name="time" valueReference="0" causality="independent" '
        'variability="continuous"/>'
    )
    variables = [time]
    outputs = []
    for name, causality, _type, _display, description in _AXIS_VARIABLES:
        attrs = f'name={quoteattr(name)} valueReference="{refs[name]}" description={quoteattr(description)}'
        if causality == "parameter":
            attrs += f' causality="parameter" variability="fixed" start="{_fmt(SINGLE_AXIS_PARAMETERS[name])}"'
        elif causality == "input":
            attrs += ' causality="input" start="0.0"'
        else:
            attrs += ' causality="output"'
            outputs.append(refs[name])
        variables.append(f"    <Float64 {attrs}/>")
    return "\n".join(
        [
            '<?xml version="1.0" encoding="UTF-8"?>',
            '<fmiModelDescription fmiVersion="3.0" modelName="TwoInertiaFeedDrive"',
            '  instantiationToken="' + _BAD_GUID + '" variableNamingConvention="structured">',
            (
                '  <CoSimulation modelIdentifier="TwoInertiaFeedDrive"'
                ' canHandleVariableCommunicationStepSize="true"/>'
            ),
            '  <DefaultExperiment startTime="0.0" stopTime="0.1" stepSize="0.000125"/>',
            "  <ModelVariables>",
            *variables,
            "  </ModelVariables>",
            "  <ModelStructure>",
            *[f'    <Output valueReference="{vr}"/>' for vr in outputs],
            *[f'    <InitialUnknown valueReference="{vr}"/>' for vr in outputs],
            "  </ModelStructure>",
            "</fmiModelDescription>",
            "",
        ]
    )


def _zip(path: Path, files: dict[str, str]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, text in files.items():
            zf.writestr(name, text)
    return path


def make_bad_fmus(out_dir: Path) -> dict[str, Path]:
    """FMUs a loader must refuse, as ``{kind: path}`` (``<out_dir>/bad_<kind>.fmu``; no
    binaries, none is needed to refuse them):

    * ``fmi1``: FMI 1.0 Co-Simulation stand-alone (schema-valid for FMI 1.0);
    * ``fmi3``: FMI 3.0 Co-Simulation (schema-valid for FMI 3.0);
    * ``me_only``: FMI 2.0, valid, but only <ModelExchange>, no <CoSimulation>;
    * ``not_a_zip``: a text file with the .fmu extension;
    * ``no_model_description``: a zip without modelDescription.xml.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    readme = "A deliberately unusable FMU for loader tests (tests/user_plant_fmu.py).\n"
    bad = {
        "fmi1": _zip(
            out_dir / "bad_fmi1.fmu",
            {
                "modelDescription.xml": _fmi1_model_description(),
                "documentation/readme.txt": readme,
            },
        ),
        "fmi3": _zip(
            out_dir / "bad_fmi3.fmu",
            {
                "modelDescription.xml": _fmi3_model_description(),
                "documentation/readme.txt": readme,
            },
        ),
        "me_only": _zip(
            out_dir / "bad_me_only.fmu",
            {
                "modelDescription.xml": _model_description(
                    SINGLE_AXIS_MODEL_IDENTIFIER,
                    _BAD_GUID,
                    two_axis=False,
                    interface="ModelExchange",
                ),
                "documentation/readme.txt": readme,
            },
        ),
        "no_model_description": _zip(
            out_dir / "bad_no_model_description.fmu",
            {
                "documentation/readme.txt": readme,
                "sources/two_inertia.c": C_SOURCE.read_text(),
            },
        ),
    }
    not_a_zip = out_dir / "bad_not_a_zip.fmu"
    not_a_zip.write_text("This is not an FMU, only a text file named .fmu.\n" + readme)
    bad["not_a_zip"] = not_a_zip
    return bad
