"""Firmware templates: the FMI variables of an embedded controller, written once, with the
value rules the controller checks.

``fmus/firmware_blocks.toml`` (:data:`TEMPLATE_FILE`; its header explains the format) holds
one template per kind of firmware that runs inside a plant FMU: the drive firmware of
``fmus/common/drive_firmware.c`` and the hydraulic axis controller of
``fmus/pressbrake/hydraulic_axis.c``. A plant carries one copy per instance, under a prefix
(:mod:`fmus.firmware_blocks` expands them).

The template holds the value rules of the firmware's variables (:class:`Limit`), in one
place for C and Python: the generated ``model_variables.h`` defines them as macros for the
C checks (:func:`fmus.model_variables_c.c_header`), and :func:`template_limits` gives them
to the Python twins of the firmware.
"""

from __future__ import annotations

import functools
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmus.errors import VariableTableError
from fmus.variable_rows import check_number, is_c_identifier, parse_row, table_error

#: The templates of the firmware blocks, by name.
TEMPLATE_FILE = Path(__file__).resolve().with_name("firmware_blocks.toml")

_TEMPLATE_KEYS = frozenset({"description", "sections", "variables"})
_TEMPLATE_ROW_KEYS = frozenset({"section", "limit"})
_RULE = re.compile(r"^\s*(>=|>|<=|<)\s*(\S+)\s*$")


@dataclass(frozen=True)
class Limit:
    """The value rule of a firmware variable: finite, and within one or two bounds.

    Attributes
    ----------
    lower, upper : float | int | None
        Bounds (in the variable's unit), None for none.
    lower_strict, upper_strict : bool
        The bound itself is excluded (``>``, ``<``).
    """

    lower: float | int | None = None
    lower_strict: bool = False
    upper: float | int | None = None
    upper_strict: bool = False

    @property
    def rule(self) -> str:
        """The rule as text, e.g. ``> 0`` or ``>= 0 and < 1``."""
        parts = []
        if self.lower is not None:
            parts.append(f"{'>' if self.lower_strict else '>='} {self.lower:g}")
        if self.upper is not None:
            parts.append(f"{'<' if self.upper_strict else '<='} {self.upper:g}")
        return " and ".join(parts)

    def admits(self, value: float) -> bool:
        """True when ``value`` is finite and within the bounds.

        Parameters
        ----------
        value : float
            Value in the variable's unit.

        Returns
        -------
        bool
        """
        if not math.isfinite(value):
            return False
        if self.lower is not None and (
            value <= self.lower if self.lower_strict else value < self.lower
        ):
            return False
        return not (
            self.upper is not None
            and (value >= self.upper if self.upper_strict else value > self.upper)
        )

    def fmi_bounds(self, typ: str) -> tuple[float | int | None, float | int | None]:
        """The inclusive FMI ``min``/``max`` that state this rule exactly, where one does.

        An Integer's ``> b`` is ``min = b + 1``; a Real's strict bound has no inclusive
        equivalent and is declared as none.

        Parameters
        ----------
        typ : str
            FMI type of the variable, ``Real`` or ``Integer``.

        Returns
        -------
        (min, max)
            Each None where the rule states no exact inclusive bound.
        """
        lo, hi = self.lower, self.upper
        if typ == "Integer":
            lo = None if lo is None else int(lo) + (1 if self.lower_strict else 0)
            hi = None if hi is None else int(hi) - (1 if self.upper_strict else 0)
            return lo, hi
        return (None if self.lower_strict else lo), (None if self.upper_strict else hi)

    def c_condition(self, x: str, typ: str) -> str:
        """The rule as a C expression of ``x`` (finiteness not included).

        Parameters
        ----------
        x : str
            The C expression of the value (a macro argument).
        typ : str
            FMI type, for the literal of the bounds (``0.0`` or ``0``).

        Returns
        -------
        str
            E.g. ``((x) >= 0.0)``; ``(1)`` for a rule without bounds.
        """

        def literal(b: float) -> str:
            return str(int(b)) if typ == "Integer" else repr(float(b))

        parts = []
        if self.lower is not None:
            parts.append(f"({x}) {'>' if self.lower_strict else '>='} {literal(self.lower)}")
        if self.upper is not None:
            parts.append(f"({x}) {'<' if self.upper_strict else '<='} {literal(self.upper)}")
        return "(" + (" && ".join(parts) if parts else "1") + ")"


@dataclass(frozen=True)
class TemplateVariable:
    """One row of a firmware template.

    Attributes
    ----------
    member : str
        Name without prefix (``Kp``); an instance's variable is ``prefix + member``.
    section : str
        The value-reference range it is in.
    offset : int
        Value reference relative to the section's base.
    row : Mapping[str, Any]
        The other keys of the row, as in a plant table (type, causality, start, ...).
    limit : Limit | None
        The value rule the firmware checks.
    type : str
        FMI type.
    count : int
        0 for a scalar, else the array length.
    """

    member: str
    section: str
    offset: int
    row: Mapping[str, Any]
    limit: Limit | None
    type: str
    count: int

    @property
    def needs_start(self) -> bool:
        """A parameter or input whose start value the plant has to give."""
        return self.row.get("causality") in ("parameter", "input") and "start" not in self.row


@dataclass(frozen=True)
class FirmwareTemplate:
    """A validated template of ``firmware_blocks.toml``.

    Attributes
    ----------
    name : str
        Template name, a C identifier (``drive_firmware``).
    description : str
        What the block is and which C code runs it.
    sections : tuple[str, ...]
        Value-reference ranges; an instance gives each one its base.
    variables : tuple[TemplateVariable, ...]
        Rows in template order.
    """

    name: str
    description: str
    sections: tuple[str, ...]
    variables: tuple[TemplateVariable, ...]

    @property
    def c_name(self) -> str:
        """Prefix of the template's macros in ``model_variables.h`` (``DRIVE_FIRMWARE``)."""
        return self.name.upper()

    @property
    def members(self) -> tuple[str, ...]:
        """Member names in template order."""
        return tuple(v.member for v in self.variables)

    def limits(self) -> dict[str, Limit]:
        """The value rules, by member, in template order (members without one left out)."""
        return {v.member: v.limit for v in self.variables if v.limit is not None}


def parse_limit(path: Path, where: str, value: Any, typ: str) -> Limit:
    """Read a ``limit`` of a template row: ``"> 0"``, ``">= 0"``, or a list of two rules.

    Parameters
    ----------
    path : pathlib.Path
        Template file, for the messages.
    where : str
        Row, for the messages.
    value : Any
        The TOML value.
    typ : str
        FMI type of the row (``Real`` or ``Integer``; a Boolean has no limit).

    Returns
    -------
    Limit

    Raises
    ------
    fmus.errors.VariableTableError
        If the rule is malformed, on a Boolean, gives two lower (or upper) bounds, or an
        empty range.
    """
    if typ == "Boolean":
        raise table_error(path, where, "a Boolean cannot have a limit")
    rules = [value] if isinstance(value, str) else value
    if not isinstance(rules, list) or not 1 <= len(rules) <= 2:
        raise table_error(
            path, where, f"limit = {value!r} must be a rule like '> 0' or a list of two"
        )
    bounds: dict[str, tuple[float | int, bool]] = {}
    for rule in rules:
        m = _RULE.match(rule) if isinstance(rule, str) else None
        if m is None:
            raise table_error(
                path, where, f"limit rule {rule!r} must be '>', '>=', '<' or '<=' and a number"
            )
        op, text = m.groups()
        try:
            number: Any = int(text) if typ == "Integer" else float(text)
        except ValueError:
            raise table_error(
                path, where, f"limit rule {rule!r}: {text!r} is not a {typ} number"
            ) from None
        bound = check_number(path, where, "limit", number, typ)
        side = "lower" if op.startswith(">") else "upper"
        if side in bounds:
            raise table_error(path, where, f"limit = {value!r} has two {side} bounds")
        bounds[side] = (bound, op in (">", "<"))
    lower, lower_strict = bounds.get("lower", (None, False))
    upper, upper_strict = bounds.get("upper", (None, False))
    if lower is not None and upper is not None and (
        lower > upper or (lower == upper and (lower_strict or upper_strict))
    ):
        raise table_error(path, where, f"limit = {value!r} admits no value")
    return Limit(lower, lower_strict, upper, upper_strict)


def _parse_template(path: Path, name: str, raw: Any) -> FirmwareTemplate:
    where = f"[{name}]"
    if not is_c_identifier(name):
        raise table_error(path, where, "a template name must be a C identifier")
    if not isinstance(raw, dict):
        raise table_error(path, where, f"a template must be a table, got {raw!r}")
    unknown = set(raw) - _TEMPLATE_KEYS
    if unknown:
        raise table_error(
            path, where, f"unknown key(s) {sorted(unknown)}; allowed: {sorted(_TEMPLATE_KEYS)}"
        )
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise table_error(path, where, f"description = {description!r} must be a string")
    sections = raw.get("sections")
    if (
        not isinstance(sections, list)
        or not sections
        or not all(is_c_identifier(s) for s in sections)
        or len(set(sections)) != len(sections)
    ):
        raise table_error(
            path, where, f"sections = {sections!r} must be a list of distinct identifiers"
        )
    rows = raw.get("variables")
    if not isinstance(rows, list) or not rows:
        raise table_error(path, where, "missing or empty 'variables' array")
    out: list[TemplateVariable] = []
    used: dict[tuple[str, int], str] = {}
    for i, raw_row in enumerate(rows):
        row_where = f"{where}.variables[{i}]"
        if not isinstance(raw_row, dict):
            raise table_error(path, row_where, f"a row must be a table, got {raw_row!r}")
        member = raw_row.get("name")
        if isinstance(member, str):
            row_where = f"{row_where} ({member})"
        section = raw_row.get("section")
        if not isinstance(section, str) or section not in sections:
            raise table_error(
                path, row_where, f"section = {section!r} must be one of {sections}"
            )
        if "limit" in raw_row and ("min" in raw_row or "max" in raw_row):
            raise table_error(
                path, row_where, "give a limit or min/max, not both: min/max follow from it"
            )
        plain = {k: v for k, v in raw_row.items() if k not in _TEMPLATE_ROW_KEYS}
        row, variables = parse_row(
            path,
            f"{where}.variables[{i}]",
            raw_row,
            extra_keys=_TEMPLATE_ROW_KEYS,
            require_start=False,
        )
        limit = None
        if "limit" in raw_row:
            limit = parse_limit(path, row_where, raw_row["limit"], row.type)
            start = variables[0].start
            if start is not None and not limit.admits(start):
                raise table_error(
                    path, row_where, f"start = {start} must be {limit.rule} (the limit)"
                )
        for k in range(max(row.count, 1)):
            key = (section, variables[0].vr + k)
            if key in used:
                raise table_error(
                    path,
                    row_where,
                    f"offset {key[1]} in section {section!r} is already used by {used[key]!r}",
                )
            used[key] = row.name
        if row.name in {v.member for v in out}:
            raise table_error(path, row_where, "duplicate member name")
        out.append(
            TemplateVariable(
                member=row.name,
                section=section,
                offset=variables[0].vr,
                row={k: v for k, v in plain.items() if k not in ("name", "vr")},
                limit=limit,
                type=row.type,
                count=row.count,
            )
        )
    unused = [s for s in sections if s not in {v.section for v in out}]
    if unused:
        raise table_error(path, where, f"section(s) {unused} hold no variable")
    return FirmwareTemplate(name, description, tuple(sections), tuple(out))


def load_templates(path: Path = TEMPLATE_FILE) -> dict[str, FirmwareTemplate]:
    """Load and validate a file of firmware templates (default :data:`TEMPLATE_FILE`).

    Parameters
    ----------
    path : pathlib.Path
        The TOML file, one top-level table per template.

    Returns
    -------
    dict[str, FirmwareTemplate]
        The templates by name, in file order.

    Raises
    ------
    fmus.errors.VariableTableError
        If the file is missing, not TOML, or a template or row is malformed.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise VariableTableError(f"{path}: firmware templates not found") from err
    except tomllib.TOMLDecodeError as err:
        raise VariableTableError(f"{path}: not valid TOML: {err}") from err
    return {name: _parse_template(path, name, raw) for name, raw in data.items()}


@functools.cache
def firmware_templates() -> dict[str, FirmwareTemplate]:
    """The templates of :data:`TEMPLATE_FILE`, loaded once per process.

    Returns
    -------
    dict[str, FirmwareTemplate]
        By name (``drive_firmware``, ``hydraulic_axis``).
    """
    return load_templates(TEMPLATE_FILE)


def template_limits(template: str) -> dict[str, Limit]:
    """The value rules of a template's variables, by member name (without prefix).

    The one source of the firmware's gain limits: the C checks get the same rules through
    ``model_variables.h``.

    Parameters
    ----------
    template : str
        Template name, e.g. ``"drive_firmware"``.

    Returns
    -------
    dict[str, Limit]
        E.g. ``{"Kp": Limit(0.0), "Ka": Limit(0.0, lower_strict=True), ...}`` in template
        order.

    Raises
    ------
    KeyError
        If there is no such template (the message lists the known ones).
    """
    templates = firmware_templates()
    if template not in templates:
        raise KeyError(f"no firmware template {template!r}; known: {sorted(templates)}")
    return templates[template].limits()


__all__ = [
    "TEMPLATE_FILE",
    "FirmwareTemplate",
    "Limit",
    "TemplateVariable",
    "firmware_templates",
    "load_templates",
    "parse_limit",
    "template_limits",
]
