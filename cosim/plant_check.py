"""Check a plant FMU against a machine file before anything runs: one clear error.

Two steps, both before an FMU instance exists:

1. :func:`~cosim.plant_fmu.read_plant_fmu` refuses a file that is no usable plant (missing,
   not an FMU, FMI 1.0 or 3.0, model exchange only, no binary for this platform) with a
   :class:`~cosim.plant_fmu.PlantFmuError` naming the file (both re-exported here).
2. :func:`plant_problems` lists *every* mismatch between the FMU's variables and the
   machine file (``[plant]`` parameters, ``machine.disturbances``, each axis's
   ``[axes.ports]``, the firmware variables of the fast path, the feed), one line each,
   naming the machine-file key and the FMU variable; :func:`check_plant` raises them
   together as one :class:`PlantShapeError`.

What the fast path needs is what its firmware channels read: for a torque drive
(:class:`~cosim.firmware_channels.FmuFirmwareChannel`) the ``<prefix>enable`` switch, the gains
``<prefix>Kp`` ... (tunable: the drive writes them at bring-up), the cyclic command inputs
``<prefix>mode``, ``<prefix>position_target`` ..., the excitation slots
``<prefix>exc_1..n``, the flag ``<prefix>torque_limited``, the sensor ports (``a_load``
included) and the per-tick traces ``tr_<port>_1..n`` (``n`` drive ticks per bus cycle); for
a hydraulic axis (:class:`~cosim.hydraulic_plant.HydraulicChannel`) the controller's
``<prefix>mode``, ``<prefix>position_target``, ``<prefix>force_limit``,
``<prefix>limit_active``, ``<prefix>tr_valve_1..n`` and its side's sensor outputs.

:func:`port_candidates` and :func:`feed_candidates` guess which variables fit a port or
the feed (by unit and name); the messages and ``cosim inspect`` use them.
"""

from __future__ import annotations

import difflib
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from fmpy.model_description import ModelDescription

from cosim.errors import ScenarioError
from cosim.firmware_channels import FMU_TRACE_SLOTS, GAIN_VARIABLES
from cosim.hydraulic_plant import SIDE_OUTPUTS
from cosim.plant_fmu import PlantFmuError, binary_platforms, plant_fmu_path, read_plant_fmu
from cosim.scenario import PORT_ROLES, AxisSection, Scenario


class PlantShapeError(ScenarioError):
    """The plant FMU's variables do not fit the machine file.

    Attributes
    ----------
    problems : list of str
        One line per problem, each naming the machine-file key and the FMU variable.
    """

    def __init__(self, message: str, problems: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.problems: list[str] = list(problems)


#: The drive kinds :func:`plant_problems` knows: ``torque`` (a servo drive: the Python
#: firmware or the C firmware in the FMU) and ``hydraulic`` (the FMU's hydraulic axis
#: controllers, fast path only).
DRIVE_KINDS: tuple[str, ...] = ("torque", "hydraulic")

#: Ports the Python firmware path reads or writes (``a_load`` and ``x_scale`` optional).
PYTHON_PATH_ROLES: tuple[str, ...] = ("torque_in", "theta_m", "omega_m", "x_load", "v_load")
#: Ports the fast path's torque firmware channel reads (``x_scale`` optional).
FAST_PATH_ROLES: tuple[str, ...] = (
    "theta_m", "omega_m", "x_load", "v_load", "a_load", "torque_output",
)
#: Ports whose per-tick trace ``tr_<variable>_<k>`` the fast path reads, in trace-row order.
FAST_TRACE_ROLES: tuple[str, ...] = ("torque_output", "omega_m", "v_load", "a_load")

#: Hydraulic controller prefix -> the FMU outputs its channel reads: encoder position (m),
#: position (m), velocity (m/s) and cylinder force (N): the channel's own table.
HYDRAULIC_SIDE_OUTPUTS = SIDE_OUTPUTS

#: What each port role carries, for the messages.
ROLE_MEANING: dict[str, str] = {
    "torque_in": "the motor torque input, N.m",
    "torque_output": "the torque the firmware applied, N.m",
    "theta_m": "the motor angle, rad",
    "omega_m": "the motor speed, rad/s",
    "x_load": "the load position, m",
    "v_load": "the load velocity, m/s",
    "a_load": "the load acceleration, m/s2",
    "x_scale": "the linear-scale position, m",
}

#: Units (normalised, see :func:`normalise_unit`) a port role is recognised by.
ROLE_UNITS: dict[str, frozenset[str]] = {
    "torque_in": frozenset({"N.m"}),
    "torque_output": frozenset({"N.m"}),
    "theta_m": frozenset({"rad"}),
    "omega_m": frozenset({"rad/s"}),
    "x_load": frozenset({"m"}),
    "v_load": frozenset({"m/s"}),
    "a_load": frozenset({"m/s2"}),
    "x_scale": frozenset({"m"}),
}
#: Name tokens that make a variable a likelier match for a role (a token is a run of
#: letters and digits of the name; short hints must equal a token without trailing digits,
#: long ones may start it).
ROLE_NAME_HINTS: dict[str, tuple[str, ...]] = {
    "torque_in": ("tau", "torque", "t", "trq"),
    "torque_output": ("tau", "torque", "trq"),
    "theta_m": ("theta", "phi", "angle", "q"),
    "omega_m": ("omega", "speed", "w", "phid", "qd"),
    "x_load": ("s", "x", "pos", "position"),
    "v_load": ("v", "vel", "velocity", "speed", "sd", "xd"),
    "a_load": ("a", "acc", "acceleration", "sdd", "xdd"),
    "x_scale": ("scale", "enc", "encoder"),
}
#: Name tokens that rule a variable out for a role.
ROLE_NAME_EXCLUDES: dict[str, tuple[str, ...]] = {
    "x_load": ("scale", "enc", "encoder"),
}
#: Name fragments of plant parameters that give a feed directly (a screw lead, m) and of
#: those that give it as a pinion radius (m, factor 2π).
FEED_LEAD_HINTS: tuple[str, ...] = ("lead", "pitch", "h_p")
FEED_RADIUS_HINTS: tuple[str, ...] = ("r_pinion",)

_TRACE_NAME = re.compile(r"^tr_.*_\d+$")
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def normalise_unit(unit: str | None) -> str | None:
    """A unit string in the FMI ``N.m`` style: no spaces, ``·``/``*`` -> ``.``, ``^2``/``²`` ->
    ``2``, ``Nm`` -> ``N.m`` (None stays None)."""
    if unit is None:
        return None
    u = unit.strip().replace(" ", "").replace("·", ".").replace("*", ".")
    u = u.replace("^", "").replace("²", "2").replace("³", "3")
    return {"Nm": "N.m", "m/s/s": "m/s2", "1/s2": "1/s2"}.get(u, u)


def variable_unit(var: Any) -> str | None:
    """The unit of an fmpy ScalarVariable: its own, else its declared type's."""
    unit = getattr(var, "unit", None)
    if unit is None and getattr(var, "declaredType", None) is not None:
        unit = getattr(var.declaredType, "unit", None)
    return unit


def _variables(md: ModelDescription) -> dict[str, Any]:
    return {v.name: v for v in md.modelVariables}


def _what(var: Any) -> str:
    """``a Real output``, ``a fixed Integer parameter``..."""
    kind = var.causality
    if kind == "parameter" and var.variability in ("fixed", "tunable"):
        kind = f"{var.variability} parameter"
    text = f"{var.type} {kind}"
    return ("an " if text[0] in "AEIOU" else "a ") + text


def _similar(name: str, names: Sequence[str], limit: int = 6) -> list[str]:
    """Up to ``limit`` names like ``name``: those containing it, then close spellings."""
    low = name.lower()
    near = [n for n in names if low and low in n.lower()]
    near += [n for n in difflib.get_close_matches(name, names, n=limit, cutoff=0.6)
             if n not in near]  # fmt: skip
    return near[:limit]


def _similar_text(name: str, names: Sequence[str]) -> str:
    near = _similar(name, names)
    return f" (similar: {', '.join(near)})" if near else ""


def _summary(names: Sequence[str]) -> str:
    if len(names) <= 4:
        return ", ".join(names)
    return f"{', '.join(names[:3])}, ... {names[-1]} ({len(names)} in all)"


def _q(text: str) -> str:
    """``text`` as a TOML basic string."""
    return json.dumps(text, ensure_ascii=False)


def controller_prefixes(md: ModelDescription) -> list[str]:
    """Prefixes ``p`` of the FMU's switchable controllers: a Boolean ``<p>enable`` exists
    (``fw_``, ``fw1_``, ``pl_``, ``hy1_``...), in model-description order."""
    return [v.name[: -len("enable")] for v in md.modelVariables
            if v.name.endswith("enable") and len(v.name) > len("enable")
            and v.type == "Boolean"]  # fmt: skip


def firmware_prefixes(md: ModelDescription) -> list[str]:
    """Prefixes ``p`` of drive firmware in the FMU: ``<p>enable`` (Boolean) and ``<p>mode``
    exist (``fw_`` of the ballscrew, ``hy1_``/``hy2_`` of the press brake; not the rack and
    pinion's preload controller ``pl_``)."""
    names = {v.name for v in md.modelVariables}
    return [p for p in controller_prefixes(md) if p + "mode" in names]


def _tokens(name: str) -> list[str]:
    return [t.lower() for t in re.split(r"[^A-Za-z0-9]+", name) if t]


def _hint_match(name: str, hints: Iterable[str]) -> bool:
    tokens = _tokens(name)
    for hint in hints:
        for tok in tokens:
            if len(hint) <= 3:
                if tok.rstrip("0123456789") == hint:
                    return True
            elif tok.startswith(hint):
                return True
    return False


def port_candidates(
    md: ModelDescription, role: str, *, exclude: Iterable[str] = ()
) -> list[str]:
    """Variables of ``md`` that may be the port ``role``, likeliest first.

    A candidate is a Real variable of the role's causality (:data:`PORT_ROLES`), not a
    per-tick trace ``tr_*_k``, not a controller's ``<prefix>*`` variable, not in
    ``exclude``. Those with the role's unit (:data:`ROLE_UNITS`) and a name hint
    (:data:`ROLE_NAME_HINTS`) come first; without any, those with the unit; without a unit
    match, unit-less variables with a name hint.

    Parameters
    ----------
    md : ModelDescription
        The plant.
    role : str
        A key of :data:`PORT_ROLES`.
    exclude : iterable of str
        Names not to offer (already used).

    Returns
    -------
    list of str
        Candidate names, possibly empty.
    """
    causality = PORT_ROLES[role]
    prefixes = controller_prefixes(md)
    skip = set(exclude)
    pool = [v for v in md.modelVariables
            if v.type == "Real" and v.causality == causality and v.name not in skip
            and not _TRACE_NAME.match(v.name) and v.name != "tick"
            and not any(v.name.startswith(p) for p in prefixes)]  # fmt: skip
    hints = ROLE_NAME_HINTS[role]
    excludes = ROLE_NAME_EXCLUDES.get(role, ())
    pool = [v for v in pool if not _hint_match(v.name, excludes)]
    with_unit = [v for v in pool if normalise_unit(variable_unit(v)) in ROLE_UNITS[role]]
    named = [v for v in with_unit if _hint_match(v.name, hints)]
    if named:
        return [v.name for v in named]
    if with_unit:
        return [v.name for v in with_unit]
    return [v.name for v in pool if variable_unit(v) is None and _hint_match(v.name, hints)]


def feed_candidates(md: ModelDescription) -> list[tuple[str, float]]:
    """Plant parameters that may give the feed, with their factor (m per unit and rev).

    Real parameters whose name contains ``lead``, ``pitch`` or ``h_p`` (a screw lead, factor
    1), then those containing ``r_pinion`` (a pinion radius, factor 2π).
    """
    params = [v for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"]
    out = [(v.name, 1.0) for v in params if any(h in v.name.lower() for h in FEED_LEAD_HINTS)]
    out += [(v.name, 2.0 * math.pi) for v in params
            if any(h in v.name.lower() for h in FEED_RADIUS_HINTS)]  # fmt: skip
    return out


def _axis_key(i: int, axis: AxisSection) -> str:
    return f"axes[{i}] ({axis.name})"


def _start_value(var: Any) -> float | int | bool | None:
    """The start value of a Real, Integer, Enumeration or Boolean variable (None without)."""
    start = var.start
    if start is None:
        return None
    if var.type == "Boolean":
        return str(start).strip().lower() in ("true", "1")
    try:
        if var.type in ("Integer", "Enumeration"):
            return int(str(start))
        return float(str(start))
    except ValueError:
        return None


# --------------------------------------------------------------------------- the feed


def feed_constant_m(md: ModelDescription, scenario: Scenario, axis_index: int) -> float:
    """The feed of axis ``axis_index``: load travel per motor revolution, m.

    ``axes[i].feed_constant_m`` when it is > 0; else the value of the plant parameter
    ``axes[i].feed_parameter`` (``[plant]`` when overridden there, else the FMU's start
    value) × ``feed_parameter_factor`` / ``gear_ratio``.

    Parameters
    ----------
    md : ModelDescription
        The plant.
    scenario : Scenario
        The machine file.
    axis_index : int
        Index into ``scenario.axes``.

    Returns
    -------
    float
        The feed, m per motor revolution (finite, > 0).

    Raises
    ------
    ScenarioError
        Naming the key: no such axis; neither a feed constant nor a feed parameter; a feed
        parameter the FMU does not have, or that is not a Real or Integer parameter, or has
        no value; a feed that is not finite and > 0.
    """
    if not 0 <= axis_index < len(scenario.axes):
        raise ScenarioError(
            f"axes[{axis_index}]: the machine file has {len(scenario.axes)} [[axes]] entries"
        )
    axis = scenario.axes[axis_index]
    key = _axis_key(axis_index, axis)
    if axis.feed_constant_m > 0:
        return axis.feed_constant_m
    if not axis.feed_parameter:
        cands = ", ".join(_q(n) for n, _ in feed_candidates(md))
        raise ScenarioError(
            f"{key}.feed_constant_m = 0 and {key}.feed_parameter is empty: the feed (load "
            "travel per motor revolution, m) is unknown; set feed_constant_m, or "
            "feed_parameter to the plant parameter that gives it"
            + (f" (candidates: {cands})" if cands else "")
        )
    name = axis.feed_parameter
    variables = _variables(md)
    var = variables.get(name)
    pkey = f"{key}.feed_parameter = {_q(name)}"
    if var is None:
        params = [v.name for v in md.modelVariables if v.causality == "parameter"]
        raise ScenarioError(f"{pkey}: the FMU has no parameter {name}{_similar_text(name, params)}")
    if var.causality != "parameter" or var.type not in ("Real", "Integer"):
        raise ScenarioError(f"{pkey}: {name} is {_what(var)}; the feed must come from a Real "
                            "parameter")
    if name in scenario.plant:
        value: Any = scenario.plant[name]
        source = f"plant.{name} = {value!r}"
    else:
        value = _start_value(var)
        source = f"the FMU's start value {var.start!r}"
        if value is None:
            raise ScenarioError(f"{pkey}: {name} has no start value in the FMU; set plant.{name}")
    if isinstance(value, bool):
        raise ScenarioError(f"{pkey}: {source} is a boolean, not a length")
    feed = float(value) * axis.feed_parameter_factor / axis.gear_ratio
    if not (math.isfinite(feed) and feed > 0):
        raise ScenarioError(
            f"{pkey}: {source} × feed_parameter_factor {axis.feed_parameter_factor!r} / "
            f"gear_ratio {axis.gear_ratio!r} gives a feed of {feed!r} m per motor revolution; "
            "it must be finite and > 0"
        )
    return feed


# --------------------------------------------------------------------------- problems


def _plant_problems(
    md: ModelDescription, variables: Mapping[str, Any], scenario: Scenario,
    tool_set: Mapping[str, str],
) -> list[str]:
    out: list[str] = []
    params = [v.name for v in md.modelVariables if v.causality == "parameter"]
    for name, value in scenario.plant.items():
        key = f"plant.{name} = {value!r}"
        var = variables.get(name)
        if var is None:
            out.append(f"{key}: the FMU has no parameter {name}{_similar_text(name, params)}")
            continue
        if var.causality != "parameter":
            out.append(f"{key}: {name} is {_what(var)}, not a parameter ([plant] sets "
                       "parameters before initialization)")
            continue
        if name in tool_set:
            out.append(f"{key}: {name} is set by cosim ({tool_set[name]}); remove it from "
                       "[plant]")
            continue
        if var.type == "Real" and isinstance(value, bool):
            out.append(f"{key}: {name} is a Real parameter; give a number, not a boolean")
        elif var.type == "Integer" and (isinstance(value, bool) or not isinstance(value, int)):
            # bool is an int in Python, and a float (even 1.0) is no TOML integer
            given = "a boolean" if isinstance(value, bool) else "a float"
            out.append(f"{key}: {name} is an Integer parameter; give a whole number (an "
                       f"integer, not {given})")
        elif var.type == "Integer" and not FMI_INTEGER_MIN <= value <= FMI_INTEGER_MAX:
            out.append(f"{key}: {name} is an Integer parameter; FMI Integers hold "
                       f"{FMI_INTEGER_MIN}..{FMI_INTEGER_MAX}")
        elif var.type == "Boolean" and not isinstance(value, bool):
            out.append(f"{key}: {name} is a Boolean parameter; give true or false")
        elif var.type not in ("Real", "Integer", "Boolean"):
            out.append(f"{key}: {name} is {_what(var)}; [plant] sets Real, Integer and "
                       "Boolean parameters only")
        elif var.type in ("Real", "Integer"):
            out += _bound_problems(key, name, var, value)
    return out


#: The range of an FMI 2.0 Integer (a C int of 32 bits).
FMI_INTEGER_MIN, FMI_INTEGER_MAX = -(1 << 31), (1 << 31) - 1


def _bound_problems(key: str, name: str, var: Any, value: float) -> list[str]:
    """A ``[plant]`` value outside the variable's declared ``min``/``max`` (FMI: inclusive)."""
    out = []
    for attr, outside, word in (("min", lambda b: value < b, ">="),
                                ("max", lambda b: value > b, "<=")):
        text = getattr(var, attr, None)
        try:
            bound = float(text) if text is not None else math.nan
        except ValueError:
            continue
        if math.isfinite(bound) and outside(bound):
            out.append(f"{key}: {name} must be {word} {text} (the FMU's declared {attr})")
    return out


def _disturbance_problems(variables: Mapping[str, Any], scenario: Scenario) -> list[str]:
    out: list[str] = []
    inputs = [n for n, v in variables.items() if v.causality == "input" and v.type == "Real"]
    for i, name in enumerate(scenario.machine.disturbances):
        key = f"machine.disturbances[{i}] = {_q(name)}"
        var = variables.get(name)
        if var is None:
            out.append(f"{key}: the FMU has no variable {name}{_similar_text(name, inputs)}")
        elif var.causality != "input" or var.type != "Real":
            out.append(f"{key}: {name} is {_what(var)}; a disturbance must be a Real input")
    return out


def _port_problems(
    md: ModelDescription, variables: Mapping[str, Any], key: str, axis: AxisSection,
    check_units: bool,
) -> tuple[list[str], set[str]]:
    """Problems of the ports an axis names, and the roles whose variable is usable (a
    declared unit other than the role's is a problem when ``check_units``)."""
    out: list[str] = []
    good: set[str] = set()
    for role, name in axis.ports.named().items():
        want = PORT_ROLES[role]
        pkey = f"{key}.ports.{role} = {_q(name)}"
        var = variables.get(name)
        if var is None:
            same = [v.name for v in md.modelVariables if v.causality == want]
            out.append(f"{pkey}: the FMU has no variable {name}{_similar_text(name, same)}")
            continue
        wrong = []
        if var.causality != want:
            wrong.append(f"{name} is {_what(var)}; the port must be a Real {want} "
                         f"({ROLE_MEANING[role]})")
        elif var.type != "Real":
            wrong.append(f"{name} is {_what(var)}; the port must be Real ({ROLE_MEANING[role]})")
        elif check_units and (unit := normalise_unit(variable_unit(var))) is not None and (
                unit not in ROLE_UNITS[role]):
            wrong.append(f"{name} is in {variable_unit(var)}; the port carries "
                         f"{ROLE_MEANING[role]}")
        out += [f"{pkey}: {w}" for w in wrong]
        if not wrong:
            good.add(role)
    return out, good


def _missing_role(md: ModelDescription, key: str, role: str, path_text: str) -> str:
    cands = port_candidates(md, role)
    hint = f"; candidates: {', '.join(_q(c) for c in cands[:6])}" if cands else ""
    return (f"{key}.ports.{role} is not set: {path_text} needs {ROLE_MEANING[role]} "
            f"(a Real {PORT_ROLES[role]}){hint}")


def _kind_ok(var: Any, kinds: Sequence[str]) -> bool:
    for kind in kinds:
        if kind == "tunable" and var.causality == "parameter" and var.variability == "tunable":
            return True
        if kind == var.causality:
            return True
    return False


_KIND_TEXT = {"input": "input", "output": "output", "parameter": "parameter",
              "tunable": "tunable parameter"}  # fmt: skip


def _need(
    variables: Mapping[str, Any], key: str, names: Sequence[str], fmi_type: str,
    kinds: Sequence[str], why: str,
) -> list[str]:
    """Problems of a group of variables a firmware channel reads or writes."""
    expected = f"{fmi_type} {' or '.join(_KIND_TEXT[k] for k in kinds)}"
    missing = [n for n in names if n not in variables]
    out: list[str] = []
    if missing:
        article = "each a" if len(missing) > 1 else "a"
        out.append(f"{key}: the FMU has no {_summary(missing)} ({article} {expected}: {why})")
    wrong: dict[str, list[str]] = {}
    for n in names:
        var = variables.get(n)
        if var is not None and not (var.type == fmi_type and _kind_ok(var, kinds)):
            wrong.setdefault(_what(var), []).append(n)
    for what, group in wrong.items():
        verb = "is" if len(group) == 1 else "are each"
        out.append(f"{key}: {_summary(group)} {verb} {what}; must be a {expected} ({why})")
    return out


def _torque_firmware_problems(
    variables: Mapping[str, Any], key: str, prefix: str, axis: AxisSection, good: set[str],
    n: int, found_text: str,
) -> list[str]:
    pkey = f"{key}.firmware_prefix = {_q(prefix)}"
    out = _need(variables, pkey, [prefix + "enable"], "Boolean", ("parameter", "input"),
                "switches the drive firmware in the FMU on")
    out = [line + found_text for line in out]
    if prefix + "enable" not in variables:
        return out  # the rest would only repeat that this prefix is not in the FMU
    out += _need(variables, pkey, [prefix + s for s in GAIN_VARIABLES.values()], "Real",
                 ("tunable", "input"), "the firmware gains the drive writes at bring-up, "
                 "after initialization")
    out += _need(variables, pkey, [prefix + "encoder_counts"], "Integer", ("tunable", "input"),
                 "the encoder increments per revolution the drive writes at bring-up")
    out += _need(variables, pkey, [prefix + s for s in ("position_target", "velocity_target",
                 "torque_target", "velocity_offset", "torque_offset")], "Real", ("input",),
                 "the cyclic command written each bus cycle")  # fmt: skip
    out += _need(variables, pkey, [prefix + "mode", prefix + "exc_point"], "Integer",
                 ("input",), "the firmware mode and the excitation point")
    out += _need(variables, pkey, [f"{prefix}exc_{k}" for k in range(1, n + 1)], "Real",
                 ("input",), f"the excitation sample of each of the {n} drive ticks of a "
                 "bus cycle")
    out += _need(variables, pkey, [prefix + "torque_limited"], "Boolean", ("output",),
                 "the flag that the torque limit clipped")
    for role in FAST_TRACE_ROLES:
        name = getattr(axis.ports, role)
        if role not in good:
            continue  # reported as a port problem already
        out += _need(variables, f"{key}.ports.{role} = {_q(name)}",
                     [f"tr_{name}_{k}" for k in range(1, n + 1)], "Real", ("output",),
                     f"the fast path's per-tick trace of {name}, one per drive tick of a bus "
                     "cycle")
    return out


def _hydraulic_problems(
    variables: Mapping[str, Any], key: str, prefix: str, n: int
) -> list[str]:
    pkey = f"{key}.firmware_prefix = {_q(prefix)}"
    if prefix not in HYDRAULIC_SIDE_OUTPUTS:
        known = ", ".join(_q(p) for p in HYDRAULIC_SIDE_OUTPUTS)
        return [f"{pkey}: the hydraulic axis channel knows the controllers {known} only"]
    out = _need(variables, pkey, [prefix + "enable"], "Boolean", ("parameter", "input"),
                "switches the hydraulic axis controller in the FMU on")
    if prefix + "enable" not in variables:
        return out
    out += _need(variables, pkey, [prefix + "mode"], "Integer", ("input",),
                 "the controller mode written each bus cycle")
    out += _need(variables, pkey, [prefix + "position_target", prefix + "force_limit"], "Real",
                 ("input",), "the position target (m) and force limit (N) written each cycle")
    out += _need(variables, pkey, [prefix + "limit_active"], "Boolean", ("output",),
                 "the flag that the force limit acts")
    out += _need(variables, pkey, [f"{prefix}tr_valve_{k}" for k in range(1, n + 1)], "Real",
                 ("output",), f"the valve command of each of the {n} drive ticks of a cycle")
    out += _need(variables, pkey, list(HYDRAULIC_SIDE_OUTPUTS[prefix]), "Real", ("output",),
                 "the encoder position, position, velocity and cylinder force of this side")
    return out


def _tool_set_parameters(
    md: ModelDescription, scenario: Scenario, drive_kind: str
) -> dict[str, str]:
    """Parameters cosim sets itself (a ``[plant]`` value for them would be overwritten or
    would break the run): the drive tick, the firmware switches and, on the fast path of a
    torque drive, the gains the drive writes at bring-up (a hydraulic controller's gains
    are plant parameters)."""
    out = {"tick": "from timing.drive_tick_us"}
    fast = scenario.machine.firmware_path == "fast" and drive_kind == "torque"
    for i, axis in enumerate(scenario.axes):
        p = axis.firmware_prefix
        if not p:
            continue
        key = _axis_key(i, axis)
        out[p + "enable"] = f"from machine.firmware_path for {key}"
        if fast:
            for field_name, suffix in GAIN_VARIABLES.items():
                out[p + suffix] = f"the drive writes it at bring-up: drive.gains / {field_name}"
            out[p + "encoder_counts"] = "the drive writes it at bring-up: drive.encoder_counts"
    for p in firmware_prefixes(md):
        out.setdefault(p + "enable", "from machine.firmware_path")
    return out


def plant_problems(
    md: ModelDescription, scenario: Scenario, *, drive_kind: str | None = None
) -> list[str]:
    """Every mismatch between the plant FMU and the machine file, one line each.

    Parameters
    ----------
    md : ModelDescription
        The plant (from :func:`read_plant_fmu`).
    scenario : Scenario
        The machine file.
    drive_kind : {"torque", "hydraulic"}, optional
        The drives' kind: servo drives (the Python firmware, or the C firmware in the FMU
        on the fast path) or the FMU's hydraulic axis controllers (fast path only).
        Default: from ``machine.drive_type`` (``servo`` is ``torque``); ``servo`` is
        accepted as a synonym of ``torque``.

    Returns
    -------
    list of str
        Empty when the FMU fits. Each line names the machine-file key (``plant.J``,
        ``machine.disturbances[0]``, ``axes[0] (x).ports.v_load``...) and the FMU variable,
        and says what would be right: an unknown ``[plant]`` parameter (with similar
        names), one that is not a parameter, of the wrong type, or set by cosim itself; a
        disturbance that is not a Real input; a port variable that is missing, of the wrong
        causality or not Real; a port the firmware path needs that is not set; the fast
        path's missing ``firmware_prefix`` or ``<prefix>*`` variables and traces; a feed
        that cannot be found; two axes on one torque input or firmware prefix.

    Raises
    ------
    ValueError
        If ``drive_kind`` is not one of :data:`DRIVE_KINDS`.
    """
    drive_kind = resolve_drive_kind(scenario, drive_kind)
    variables = _variables(md)
    fast = scenario.machine.firmware_path == "fast"
    n = scenario.timing.bus_cycle_us // scenario.timing.drive_tick_us
    tool_set = _tool_set_parameters(md, scenario, drive_kind)
    problems = _plant_problems(md, variables, scenario, tool_set)
    problems += _disturbance_problems(variables, scenario)
    if drive_kind == "hydraulic" and not fast:
        problems.append("machine.firmware_path = 'python': the hydraulic axis controllers run "
                        "in the FMU only (use 'fast')")
    if not scenario.axes:
        problems.append("the machine file has no [[axes]]: name each drive and the FMU "
                        "variables of its ports (see `cosim inspect FMU --out FILE`)")
    found = firmware_prefixes(md)
    found_text = f" (the FMU has {', '.join(_q(p) for p in found)})" if found else (
        " (the FMU has no <prefix>enable variable: use machine.firmware_path = 'python')"
        if drive_kind == "torque" else "")
    if n > FMU_TRACE_SLOTS and fast:
        problems.append(f"timing: {n} drive ticks per bus cycle exceed the {FMU_TRACE_SLOTS} "
                        "trace slots of the fast path")
    for i, axis in enumerate(scenario.axes):
        key = _axis_key(i, axis)
        port_lines, good = _port_problems(md, variables, key, axis, drive_kind == "torque")
        problems += port_lines
        named = axis.ports.named()
        if fast or drive_kind == "hydraulic":
            prefix = axis.firmware_prefix
            if not prefix:
                problems.append(f"{key}.firmware_prefix is empty: the fast path needs the "
                                f"prefix of the firmware's variables in the FMU{found_text}")
            elif drive_kind == "hydraulic":
                problems += _hydraulic_problems(variables, key, prefix, n)
            else:
                problems += _torque_firmware_problems(variables, key, prefix, axis, good, n,
                                                      found_text)
        if drive_kind == "torque":
            roles = FAST_PATH_ROLES if fast else PYTHON_PATH_ROLES
            path_text = "the fast path" if fast else "the Python firmware path"
            problems += [_missing_role(md, key, r, path_text) for r in roles if r not in named]
        try:
            feed_constant_m(md, scenario, i)
        except ScenarioError as err:
            problems.append(str(err))
    problems += _duplicate_problems(scenario, fast or drive_kind == "hydraulic")
    return problems


def resolve_drive_kind(scenario: Scenario, drive_kind: str | None = None) -> str:
    """The drive kind to check: ``drive_kind`` (``servo`` read as ``torque``), else the one
    of ``machine.drive_type``.

    Raises
    ------
    ValueError
        If it is not one of :data:`DRIVE_KINDS`.
    """
    kind = drive_kind if drive_kind is not None else getattr(
        scenario.machine, "drive_type", "torque")
    kind = "torque" if kind == "servo" else kind
    if kind not in DRIVE_KINDS:
        raise ValueError(f"drive_kind = {kind!r} must be one of {', '.join(DRIVE_KINDS)} "
                         "(or 'servo', the same as 'torque')")
    return kind


def _duplicate_problems(scenario: Scenario, fast: bool) -> list[str]:
    out: list[str] = []
    torque_owner: dict[str, str] = {}
    prefix_owner: dict[str, str] = {}
    for i, axis in enumerate(scenario.axes):
        key = _axis_key(i, axis)
        t = axis.ports.torque_in
        if t:
            if t in torque_owner:
                out.append(f"{key}.ports.torque_in = {_q(t)} is also the torque input of "
                           f"{torque_owner[t]}: each drive needs its own torque input")
            else:
                torque_owner[t] = key
        p = axis.firmware_prefix
        if fast and p:
            if p in prefix_owner:
                out.append(f"{key}.firmware_prefix = {_q(p)} is also the firmware of "
                           f"{prefix_owner[p]}: each drive needs its own firmware in the FMU")
            else:
                prefix_owner[p] = key
    return out


def check_plant(
    md: ModelDescription, scenario: Scenario, *, drive_kind: str | None = None,
    fmu_name: str | None = None,
) -> None:
    """Raise every problem of :func:`plant_problems` at once, or return when the FMU fits.

    Parameters
    ----------
    md : ModelDescription
        The plant (from :func:`read_plant_fmu`).
    scenario : Scenario
        The machine file.
    drive_kind : {"torque", "hydraulic"}, optional
        See :func:`plant_problems` (default: from ``machine.drive_type``).
    fmu_name : str, optional
        The FMU as the header names it (default ``machine.fmu``, else the model name).

    Raises
    ------
    PlantShapeError
        ``plant FMU <file> does not fit the machine file: N problem(s)``, then one problem
        per line (also in :attr:`PlantShapeError.problems`); a single problem on the same
        line.
    """
    problems = plant_problems(md, scenario, drive_kind=drive_kind)
    if not problems:
        return
    name = fmu_name or scenario.machine.fmu or str(md.modelName)
    if len(problems) == 1:  # one line, as every other refusal of a machine file
        raise PlantShapeError(f"plant FMU {name} does not fit the machine file: {problems[0]}",
                              problems)
    lines = "\n".join(f"  - {p}" for p in problems)
    raise PlantShapeError(
        f"plant FMU {name} does not fit the machine file: {len(problems)} problem(s)\n{lines}",
        problems,
    )


def toml_key(name: str) -> str:
    """``name`` as a TOML key: bare when it can be, else quoted (``"x.motor.J"``)."""
    return name if _BARE_KEY.match(name) else _q(name)


__all__ = [
    "DRIVE_KINDS",
    "PlantFmuError",
    "PlantShapeError",
    "binary_platforms",
    "check_plant",
    "controller_prefixes",
    "feed_candidates",
    "feed_constant_m",
    "firmware_prefixes",
    "normalise_unit",
    "plant_fmu_path",
    "plant_problems",
    "port_candidates",
    "read_plant_fmu",
    "resolve_drive_kind",
    "toml_key",
    "variable_unit",
]
