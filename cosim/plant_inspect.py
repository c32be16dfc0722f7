"""``cosim inspect FMU``: what a plant FMU offers, and a starter machine file for it.

:func:`inspect_text` prints the FMU's name, FMI version, generation tool and its inputs,
outputs and parameters (name, type, unit, causality, variability, start, description) as
terminal tables; numbered families of like variables (``tr_torque_1`` ... ``tr_torque_16``)
are one row ``tr_torque_1..16``.

:func:`starter_machine_file` writes a machine file (TOML) the user edits: ``[machine]``,
every parameter of the FMU commented out under ``[plant]`` with its start value and unit, a
guess of the feed, and one ``[[axes]]`` per torque input (or per firmware prefix
``<p>enable`` of an FMU that carries its drive firmware) with the ports matched by unit and
name (:func:`cosim.plant_check.port_candidates`). A port that could not be matched is left
as a comment listing the candidate variables.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fmpy.model_description import ModelDescription

from cosim.plant_check import (
    ROLE_MEANING,
    controller_prefixes,
    feed_candidates,
    firmware_prefixes,
    plant_problems,
    port_candidates,
    read_plant_fmu,
    toml_key,
    variable_unit,
)
from cosim.scenario import PORT_ROLES, GainsSection, fmu_is_path, scenario_from_dict

#: Axis names given in order when the variable names carry none.
AXIS_NAMES: tuple[str, ...] = ("x", "y", "z", "a", "b", "c", "u", "v", "w")
#: Units of the ``[drive.gains]`` keys, for the starter file's comments.
GAIN_UNITS: dict[str, str] = {
    "Kp": "V per velocity unit (V/(m/s) with a linear feed)",
    "Ki": "V per (velocity unit s)",
    "Ka": "A/V, current amplifier",
    "Kt": "N.m/A, motor torque constant",
    "torque_limit_Nm": "N.m",
    "current_tau_s": "s; 0: the current loop is the gain Ka",
}
_FAMILY = re.compile(r"^(.*?)(\d+)$")
_COLUMNS = ("name", "type", "unit", "causality", "variability", "start", "description")


# --------------------------------------------------------------------------- inspect


def _q(text: str) -> str:
    """``text`` as a TOML basic string."""
    return json.dumps(text, ensure_ascii=False)


def _row(var: Any) -> list[str]:
    return [var.name, str(var.type), variable_unit(var) or "", str(var.causality),
            str(var.variability or ""), "" if var.start is None else str(var.start),
            " ".join((var.description or "").split())]  # fmt: skip


def _collapsed_rows(variables: Sequence[Any]) -> list[list[str]]:
    """Rows of ``variables``; runs of 3 or more like variables ``base1``, ``base2``... that
    differ only in the number (and the start value) become one row ``base1..N``."""
    rows: list[list[str]] = []
    i = 0
    while i < len(variables):
        row = _row(variables[i])
        m = _FAMILY.match(variables[i].name)
        j = i + 1
        if m:
            base, first = m[1], int(m[2])
            while j < len(variables):
                mj = _FAMILY.match(variables[j].name)
                rj = _row(variables[j])
                if not (mj and mj[1] == base and int(mj[2]) == first + (j - i)
                        and rj[1:5] == row[1:5] and rj[6] == row[6]):  # fmt: skip
                    break
                j += 1
        if j - i >= 3:
            starts = {_row(v)[5] for v in variables[i:j]}
            row[0] = f"{variables[i].name}..{first + (j - i) - 1}"
            row[5] = starts.pop() if len(starts) == 1 else "(various)"
        else:
            j = i + 1
        rows.append(row)
        i = j
    return rows


def _table(rows: list[list[str]]) -> list[str]:
    widths = [max(len(c), *(len(r[k]) for r in rows)) for k, c in enumerate(_COLUMNS)]
    head = [_COLUMNS, tuple("-" * w for w in widths)]
    return ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()
            for r in [*head, *rows]]  # fmt: skip


def inspect_text(md: ModelDescription) -> str:
    """A terminal listing of a plant FMU's interface.

    Parameters
    ----------
    md : ModelDescription
        The FMU (from :func:`cosim.plant_check.read_plant_fmu`).

    Returns
    -------
    str
        The model name and description, FMI version and kind, generation tool, the
        firmware prefixes it carries, then one table each of its inputs, outputs and
        parameters (name, type, unit, causality, variability, start, description) and the
        count of the other variables. Ends with a newline.
    """
    kinds = [k for k, x in (("co-simulation", md.coSimulation),
                            ("model exchange", md.modelExchange)) if x is not None]  # fmt: skip
    lines = [f"FMU {md.modelName}" + (f": {md.description}" if md.description else "")]
    lines.append(f"  FMI {md.fmiVersion} ({', '.join(kinds) or 'no interface'})")
    tool = md.generationTool or "(not given)"
    lines.append(f"  generated by {tool}" + (f" on {md.generationDateAndTime}"
                                             if md.generationDateAndTime else ""))  # fmt: skip
    prefixes = firmware_prefixes(md)
    if prefixes:
        lines.append(f"  drive firmware in the FMU (fast path): prefixes {', '.join(prefixes)}")
    else:
        lines.append("  no drive firmware in the FMU: the Python firmware path drives it")
    groups = {"inputs": "input", "outputs": "output", "parameters": "parameter"}
    shown = 0
    for title, causality in groups.items():
        members = [v for v in md.modelVariables if v.causality == causality]
        shown += len(members)
        lines += ["", f"{title} ({len(members)})"]
        lines += _table(_collapsed_rows(members)) if members else ["  (none)"]
    other = len(md.modelVariables) - shown
    if other:
        lines += ["", f"{other} other variable(s) not listed (local, calculated, independent)"]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- starter file


def _toml_value(var: Any) -> str | None:
    """The start value of ``var`` as a TOML literal (None when it has none or is no number)."""
    start = var.start
    if start is None:
        return None
    text = str(start).strip()
    try:
        if var.type == "Real":
            value = float(text)
            return repr(value) if math.isfinite(value) else None
        if var.type in ("Integer", "Enumeration"):
            return str(int(text))
        if var.type == "Boolean":
            return "true" if text.lower() in ("true", "1") else "false"
    except ValueError:
        return None
    return None


def _axis_tag(name: str) -> tuple[str, str] | None:
    """How a variable name tells its axis: ``("dot", "x")`` for ``x.motor.tau``, ``("num",
    "1")`` for ``T_m1`` or ``fw1_``; None when it does not."""
    if "." in name:
        return ("dot", name.split(".", 1)[0])
    m = re.search(r"(?<!\d)(\d+)_?$", name)
    return ("num", m[1]) if m else None


def _belongs(name: str, tag: tuple[str, str]) -> bool:
    kind, value = tag
    if kind == "dot":
        return name.split(".", 1)[0] == value if "." in name else False
    return re.search(rf"(?<!\d){re.escape(value)}(?!\d)", name) is not None


@dataclasses.dataclass
class _Axis:
    name: str
    tag: tuple[str, str] | None
    prefix: str = ""
    torque_in: str = ""


def _plan_axes(md: ModelDescription) -> tuple[list[_Axis], list[str]]:
    """The axes of the starter file and the firmware prefixes (empty: Python path)."""
    prefixes = firmware_prefixes(md)
    torques = port_candidates(md, "torque_in")
    axes: list[_Axis] = []
    if prefixes:
        for p in prefixes:
            tag = _axis_tag(p)
            mine = [t for t in torques if tag is not None and _belongs(t, tag)]
            if not mine and len(prefixes) == 1 and len(torques) == 1:
                mine = torques
            axes.append(_Axis("", tag, p, mine[0] if len(mine) == 1 else ""))
    else:
        axes = [_Axis("", _axis_tag(t), "", t) for t in torques]
    used: set[str] = set()
    for i, ax in enumerate(axes):
        name = ax.tag[1] if ax.tag and ax.tag[0] == "dot" else ""
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,15}", name) or name in used:
            free = [n for n in AXIS_NAMES if n not in used]
            name = free[0] if free else f"axis{i + 1}"
        ax.name = name
        used.add(name)
    if len(axes) == 1:
        axes[0].tag = None  # one axis: every candidate is its own
    return axes, prefixes


def _pick(candidates: list[str], axis: _Axis, others: list[_Axis]) -> tuple[str, list[str]]:
    """The one candidate for ``axis`` (or ""), and the candidates to list otherwise."""
    if len(others) > 1:
        tags = [o.tag for o in others if o is not axis and o.tag is not None]
        own = [c for c in candidates if axis.tag is not None and _belongs(c, axis.tag)]
        neutral = [c for c in candidates if not any(_belongs(c, t) for t in tags)]
        mine = own or neutral
        return (mine[0] if len(mine) == 1 else ""), (mine or candidates)
    return (candidates[0] if len(candidates) == 1 else ""), candidates


def _feed_lines(md: ModelDescription, axis: _Axis, axes: list[_Axis]) -> list[str]:
    cands = feed_candidates(md)
    if len(axes) > 1:
        own = [c for c in cands if axis.tag is not None and _belongs(c[0], axis.tag)]
        cands = own or cands
    units = {v.name: variable_unit(v) for v in md.modelVariables}
    if cands:
        name, factor = cands[0]
        what = "a screw lead" if factor == 1.0 else "a pinion radius, times 2 pi"
        unit = units.get(name) or "no unit"
        lines = [f"feed_parameter = {_q(name)}  # {what} ({unit}); feed = value x factor / "
                 + "gear_ratio", f"feed_parameter_factor = {factor!r}"]
        if len(cands) > 1:
            lines.append("# other feed parameters: " + ", ".join(_q(c[0]) for c in cands[1:]))
    else:
        metres = [v.name for v in md.modelVariables
                  if v.causality == "parameter" and v.type == "Real"
                  and (variable_unit(v) or "") in ("m", "m/rad")]  # fmt: skip
        listed = f"; candidates: {', '.join(_q(n) for n in metres[:8])}" if metres else ""
        lines = ["# the feed (load travel per motor revolution) was not found among the",
                 "# parameters: set feed_constant_m, or feed_parameter and its factor",
                 "feed_constant_m = 0.0  # m per motor revolution",
                 f'# feed_parameter = ""  # a plant parameter giving it{listed}',
                 "# feed_parameter_factor = 1.0  # m per unit of it (6.283185307179586: a radius)"]
    lines.append("gear_ratio = 1.0  # motor revolutions per screw/pinion revolution")
    return lines


def _port_lines(md: ModelDescription, axis: _Axis, axes: list[_Axis], fast: bool) -> list[str]:
    roles = [r for r in PORT_ROLES if fast or r != "torque_output"]
    lines: list[str] = []
    taken: set[str] = set()
    for role in roles:
        if role == "torque_in" and axis.torque_in:
            lines.append(f"torque_in = {_q(axis.torque_in)}")
            taken.add(axis.torque_in)
            continue
        chosen, cands = _pick(port_candidates(md, role, exclude=taken), axis, axes)
        if chosen:
            lines.append(f"{role} = {_q(chosen)}")
            if role not in ("x_scale",):
                taken.add(chosen)
        else:
            what = f"candidates: {', '.join(_q(c) for c in cands[:8])}" if cands else (
                f"no candidate found ({ROLE_MEANING[role]}, a Real {PORT_ROLES[role]})")
            lines.append(f'# {role} = ""  # {what}')
    return lines


def _plant_lines(md: ModelDescription, axes: list[_Axis]) -> list[str]:
    controllers = controller_prefixes(md)
    lines = ["[plant]  # FMU parameters by name; uncomment what you change (start values shown)"]
    for v in md.modelVariables:
        if v.causality != "parameter":
            continue
        unit = variable_unit(v)
        desc = " ".join((v.description or "").split())
        note = ", ".join(x for x in (unit, desc) if x)
        owner = next((p for p in controllers if v.name.startswith(p)), None)
        if v.name == "tick":
            note = "set by cosim from timing.drive_tick_us" + (f"; {note}" if note else "")
        elif owner is not None and any(a.prefix == owner for a in axes):
            note = "drive firmware, set by cosim from [drive]" + (f"; {note}" if note else "")
        value = _toml_value(v)
        if v.type == "String":
            lines.append(f"# {toml_key(v.name)}: String parameter, not settable from [plant]")
            continue
        shown = value if value is not None else ""
        if value is None:
            note = "no start value in the FMU" + (f"; {note}" if note else "")
        lines.append(f"# {toml_key(v.name)} = {shown}" + (f"  # {note}" if note else ""))
    return lines


def _machine_name(md: ModelDescription) -> str:
    name = re.sub(r"[^A-Za-z0-9_-]+", "_", str(md.modelName or "machine")).strip("_")
    if not name:
        return "machine"
    return name if name[0].isalpha() else f"m_{name}"


def starter_machine_file(md: ModelDescription, fmu_ref: str) -> str:
    """A machine file (TOML) for ``md`` that the user edits.

    Parameters
    ----------
    md : ModelDescription
        The plant FMU.
    fmu_ref : str
        What ``machine.fmu`` says: a shipped plant name or a path to the ``.fmu``
        (relative to the machine file's folder).

    Returns
    -------
    str
        ``[machine]`` (name from the model name, ``type = "torque_axes"``, ``fmu``,
        ``firmware_path = "fast"`` with one axis per ``<prefix>enable`` firmware the FMU
        carries, else ``"python"`` with one axis per torque input), ``[plant]`` with every
        parameter commented out with its start value, unit and description, the default
        ``[drive.gains]`` as comments, and per axis ``[[axes]]`` (name, node_id 1, 2, ...,
        firmware_prefix, the feed guess) and ``[axes.ports]`` (matched ports set, the others
        commented with their candidates). It parses with :mod:`tomllib`; when every port
        matched it loads with :func:`cosim.scenario.load_scenario`.
    """
    axes, prefixes = _plan_axes(md)
    fast = bool(prefixes)
    used_inputs = {a.torque_in for a in axes}
    disturbances = [c for c in port_candidates(md, "torque_in") if c not in used_inputs]
    disturbances += [v.name for v in md.modelVariables
                     if v.causality == "input" and v.type == "Real" and v.name not in used_inputs
                     and v.name not in disturbances
                     and not any(v.name.startswith(p) for p in controller_prefixes(md))]  # fmt: skip
    path_note = (f'"fast": the drive firmware runs in C inside the FMU ({", ".join(prefixes)})'
                 if fast else '"python": the Python firmware steps the FMU each drive tick')
    lines = [
        f"# Machine file for the plant FMU {md.modelName} ({fmu_ref}), written by",
        "# `cosim inspect`. Check the ports and the feed below, then: cosim run <this file>",
        "",
        "[machine]",
        f"name = {_q(_machine_name(md))}",
        'type = "torque_axes"',
        f"fmu = {_q(fmu_ref)}",
        f"firmware_path = {_q('fast' if fast else 'python')}  # {path_note}",
        "disturbances = []  # Real inputs the experiments set each cycle"
        + (f"; candidates: {', '.join(_q(d) for d in disturbances[:8])}" if disturbances
           else ""),
        "",
        *_plant_lines(md, axes),
        "",
        "# [bus], [timing], [drive], [cnc], [experiments.*] and [output] take their defaults",
        "# (see the shipped scenarios, e.g. cosim/scenarios/ballscrew.toml). The drive gains,",
        "# written by SDO at bring-up, with their defaults:",
        "# [drive.gains]",
    ]
    for f in dataclasses.fields(GainsSection):
        unit = GAIN_UNITS.get(f.name, "")
        lines.append(f"# {f.name} = {f.default!r}" + (f"  # {unit}" if unit else ""))
    if not axes:
        lines += ["", "# no torque input was found: add one [[axes]] per drive, e.g.",
                  "# [[axes]]", '# name = "x"', "# node_id = 1", "# [axes.ports]",
                  '# torque_in = ""']
    for i, axis in enumerate(axes):
        lines += ["", "[[axes]]", f"name = {_q(axis.name)}", f"node_id = {i + 1}"]
        if axis.prefix:
            lines.append(f"firmware_prefix = {_q(axis.prefix)}  # its <prefix>* variables in "
                         "the FMU")
        lines += _feed_lines(md, axis, axes)
        lines += ["", "[axes.ports]  # FMU variables of this drive", *_port_lines(
            md, axis, axes, fast)]
    if axes and any(line.startswith("# x_scale = ") for line in lines):
        # A move on the linear scale needs one on every axis: close the loop on the motor.
        lines += ["", "[experiments.move]",
                  ('position_feedback = "motor"  # no linear scale matched (x_scale): the '
                   "position loop closes on the motor encoder")]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- command line


def _fmu_ref(fmu: Path, machine_file: Path) -> str:
    """``machine.fmu`` for ``fmu`` seen from the folder of ``machine_file``."""
    rel = os.path.relpath(fmu.resolve(), machine_file.resolve().parent)
    rel = rel.replace(os.sep, "/")
    return rel if fmu_is_path(rel) else f"./{rel}"


def run_inspect(args: argparse.Namespace) -> int:
    """``cosim inspect FMU [--out FILE]``: print the FMU's interface; with ``--out`` write a
    starter machine file and list what is left to fill in.

    Returns
    -------
    int
        0 (a bad FMU raises :class:`cosim.plant_check.PlantFmuError`, exit code 2).

    Raises
    ------
    cosim.plant_check.PlantFmuError
        When the file is no usable FMI 2.0 co-simulation FMU.
    """
    ref = str(args.fmu)
    path = Path(ref)
    shipped = not path.exists() and not fmu_is_path(ref)
    if shipped:
        from fmus.build import available_plants, ensure_fmu

        if ref in available_plants():
            path = ensure_fmu(ref)
    md = read_plant_fmu(path)
    print(inspect_text(md), end="")
    if args.out is None:
        print("\nwrite a starter machine file for it with: cosim inspect "
              f"{ref} --out FILE.toml")
        return 0
    out = Path(args.out)
    text = starter_machine_file(md, ref if shipped else _fmu_ref(path, out))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(f"\nstarter machine file written to {out}")
    todo = plant_problems(md, scenario_from_dict(tomllib.loads(text)))
    if todo:
        print(f"{len(todo)} thing(s) to settle in it before `cosim run`:")
        for line in todo:
            print(f"  - {line}")
    else:
        print("its ports and feed fit the FMU; review the gains and run it with "
              f"`cosim run {out}`")
    return 0


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``inspect`` to the ``cosim`` subcommands (``parser.add_subparsers()`` result).

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser; its ``func`` default is :func:`run_inspect`.
    """
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "inspect", help="list a plant FMU's variables; write a starter machine file for it",
        description="Print the inputs, outputs and parameters of a plant FMU (FMI 2.0 "
        "co-simulation). With --out, write a machine file for it with the drive ports "
        "matched by unit and name, and list what is left to fill in.",
        epilog="exit codes: 0 success, 2 the file is no usable FMU, 3 a shipped plant's build "
        "failed",
    )
    parser.add_argument("fmu", metavar="FMU", help="the .fmu file (or a shipped plant name)")
    parser.add_argument("--out", metavar="FILE", help="write a starter machine file (TOML)")
    parser.set_defaults(func=run_inspect)
    return parser


__all__ = ["inspect_text", "register", "run_inspect", "starter_machine_file"]
