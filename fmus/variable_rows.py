"""One row of a variable table: what it may hold, its validation, its expansion to variables.

A row of a plant's ``variables.toml`` (or of a firmware template, :mod:`fmus.firmware_templates`)
describes one FMI variable, or with ``count = N`` an array of ``N`` (``name_1 .. name_N``,
value references ``vr .. vr + N - 1``, one array member ``name[N]`` in C). This module
holds the vocabulary (types, causalities, variabilities, units) and :func:`parse_row`, which
checks a row against FMI 2.0 and returns the :class:`Row` (a C struct member) and its
scalar :class:`Variable` s. Every error names the file and the row.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeGuard

from fmus.errors import VariableTableError

#: FMI 2.0 base types supported by the glue.
TYPES: tuple[str, ...] = ("Real", "Integer", "Boolean")
#: FMI 2.0 causalities supported by the glue (no calculatedParameter, no independent).
CAUSALITIES: tuple[str, ...] = ("parameter", "input", "output", "local")
#: FMI 2.0 variabilities supported by the glue (no constant).
VARIABILITIES: tuple[str, ...] = ("fixed", "tunable", "discrete", "continuous")

#: Known units and their SI base-unit exponents (FMI 2.0 §2.2.2 BaseUnit attributes).
UNITS: dict[str, dict[str, int]] = {
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "m/rad": {"m": 1, "rad": -1},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "A": {"A": 1},
    "A/V": {"kg": -1, "m": -2, "s": 3, "A": 2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
}

#: Keys a row may hold.
ROW_KEYS: frozenset[str] = frozenset(
    {
        "name",
        "vr",
        "type",
        "causality",
        "variability",
        "start",
        "unit",
        "min",
        "max",
        "description",
        "count",
    }
)
#: Largest value reference; keeps the generated vr -> index table small.
MAX_VR = 65535

_C_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_C_KEYWORDS = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
    "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
    "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch", "typedef",
    "union", "unsigned", "void", "volatile", "while", "_Bool", "_Complex", "_Imaginary",
}  # fmt: skip


@dataclass(frozen=True)
class Variable:
    """One scalar FMI variable (after ``count`` expansion).

    Attributes
    ----------
    name : str
        FMI name, also the C identifier (for expanded rows ``base_k``).
    vr : int
        Value reference.
    type : str
        ``Real``, ``Integer`` or ``Boolean``.
    causality, variability : str
        FMI 2.0 causality and variability.
    start : float | int | bool | None
        Start value (None for outputs and locals, whose initial is ``calculated``).
    unit : str | None
        Unit name from :data:`UNITS`.
    min, max : float | int | None
        Declared range (documented in the XML; the model checks its own ranges).
    description : str
        Free text for the XML and the C comment.
    array : tuple[str, int] | None
        ``(base, index0)`` for a ``count`` row: the C member is ``base[index0]``.
    """

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    start: float | int | bool | None
    unit: str | None
    min: float | int | None
    max: float | int | None
    description: str
    array: tuple[str, int] | None = None

    @property
    def initial(self) -> str:
        """FMI 2.0 ``initial`` implied by causality (exact for parameters and inputs)."""
        return "exact" if self.causality in ("parameter", "input") else "calculated"

    @property
    def c_member(self) -> str:
        """C lvalue suffix inside the variables struct, e.g. ``J_m`` or ``tr_torque[3]``."""
        if self.array is None:
            return self.name
        return f"{self.array[0]}[{self.array[1]}]"


@dataclass(frozen=True)
class Row:
    """One table row before expansion (a struct member in C).

    Attributes
    ----------
    name : str
        Member name.
    type : str
        FMI base type.
    count : int
        0 for a scalar, else the length of the array.
    unit : str | None
        Unit name.
    description : str
        Free text (the C comment).
    """

    name: str
    type: str
    count: int
    unit: str | None
    description: str


@dataclass(frozen=True)
class TableEntry:
    """A validated row at its place in a table, ready to join the table's variables.

    Attributes
    ----------
    where : str
        Location for messages: ``variables[3]`` for a plant row, ``firmware[0].instances[1]``
        for a row of a firmware block.
    row : Row
        The struct member.
    variables : tuple[Variable, ...]
        Its scalar variables.
    """

    where: str
    row: Row
    variables: tuple[Variable, ...]

    @property
    def vr(self) -> int:
        """Value reference of the first variable (where the row sits in the table)."""
        return self.variables[0].vr


def table_error(path: Path, where: str, msg: str) -> VariableTableError:
    """The error for ``msg`` at ``where`` (a row or key) of the table file ``path``."""
    return VariableTableError(f"{path}: {where}: {msg}")


def is_c_identifier(name: Any) -> TypeGuard[str]:
    """True for a string that is a C identifier and no C keyword."""
    return isinstance(name, str) and bool(_C_IDENT.match(name)) and name not in _C_KEYWORDS


def check_number(path: Path, where: str, key: str, value: Any, typ: str) -> float | int | bool:
    """Check that ``value`` fits FMI type ``typ``; return it converted.

    Parameters
    ----------
    path : pathlib.Path
        Table file, for the message.
    where : str
        Row or section, for the message.
    key : str
        Key of the value, for the message.
    value : Any
        The value as read from TOML.
    typ : str
        ``Real`` (finite float), ``Integer`` (32-bit) or ``Boolean``.

    Returns
    -------
    float | int | bool
        The value as the Python type of ``typ``.

    Raises
    ------
    fmus.errors.VariableTableError
        If the value does not fit.
    """
    if typ == "Boolean":
        if not isinstance(value, bool):
            raise table_error(path, where, f"{key} = {value!r} must be true or false for a Boolean")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise table_error(path, where, f"{key} = {value!r} must be a number")
    if typ == "Integer":
        if isinstance(value, float):
            if not value.is_integer():
                raise table_error(
                    path, where, f"{key} = {value!r} must be an integer for an Integer"
                )
            value = int(value)
        if not -(2**31) <= value < 2**31:
            raise table_error(path, where, f"{key} = {value!r} does not fit a 32-bit fmi2Integer")
        return int(value)
    value = float(value)
    if not math.isfinite(value):
        raise table_error(path, where, f"{key} = {value!r} must be finite")
    return value


def _default_variability(typ: str, causality: str) -> str:
    if causality == "parameter":
        return "fixed"
    return "continuous" if typ == "Real" else "discrete"


def parse_row(
    path: Path,
    where: str,
    row: Any,
    *,
    extra_keys: frozenset[str] = frozenset(),
    require_start: bool = True,
) -> tuple[Row, list[Variable]]:
    """Validate one row and expand it into its scalar variables.

    Parameters
    ----------
    path : pathlib.Path
        Table file, for the messages.
    where : str
        Location of the row, e.g. ``variables[3]``; the row's name is appended.
    row : Any
        The row as read from TOML (a table).
    extra_keys : frozenset of str
        Keys allowed besides :data:`ROW_KEYS`, checked and used by the caller (e.g. the
        ``section`` and ``limit`` of a template row).
    require_start : bool
        Parameters and inputs need a start value (all but ``tick``); False for a template
        row, whose start a plant may give.

    Returns
    -------
    (Row, list of Variable)
        The struct member and its variables (one, or ``count``).

    Raises
    ------
    fmus.errors.VariableTableError
        If a key is unknown or missing, or a value or combination is not allowed by
        FMI 2.0 or the glue; the message names the file, the row and the key.
    """
    if not isinstance(row, dict):
        raise table_error(path, where, f"a row must be a table, got {row!r}")
    name = row.get("name")
    if isinstance(name, str):
        where = f"{where} ({name})"
    allowed = ROW_KEYS | extra_keys
    unknown = set(row) - allowed
    if unknown:
        raise table_error(
            path, where, f"unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}"
        )
    for key in ("name", "vr", "type", "causality"):
        if key not in row:
            raise table_error(path, where, f"missing key {key!r}")
    if not is_c_identifier(name):
        raise table_error(path, where, f"name = {name!r} must be a C identifier")
    vr = row["vr"]
    if isinstance(vr, bool) or not isinstance(vr, int) or not 0 <= vr <= MAX_VR:
        raise table_error(path, where, f"vr = {vr!r} must be an integer in 0..{MAX_VR}")
    typ = row["type"]
    if typ not in TYPES:
        raise table_error(path, where, f"type = {typ!r} must be one of {list(TYPES)}")
    causality = row["causality"]
    if causality not in CAUSALITIES:
        raise table_error(
            path, where, f"causality = {causality!r} must be one of {list(CAUSALITIES)}"
        )
    variability = row.get("variability", _default_variability(typ, causality))
    if variability not in VARIABILITIES:
        raise table_error(
            path, where, f"variability = {variability!r} must be one of {list(VARIABILITIES)}"
        )
    # Legal combinations, FMI 2.0 §2.2.7 table (constant and calculatedParameter unused).
    if causality == "parameter" and variability not in ("fixed", "tunable"):
        raise table_error(
            path, where, f"a parameter must be fixed or tunable, not {variability!r}"
        )
    if causality in ("input", "output", "local") and variability in ("fixed", "tunable"):
        raise table_error(
            path, where, f"an {causality} must be discrete or continuous, not {variability!r}"
        )
    if typ != "Real" and variability == "continuous":
        raise table_error(path, where, f"a {typ} cannot be continuous (FMI 2.0: Real only)")
    start = row.get("start")
    if causality in ("parameter", "input"):
        if start is None and name != "tick" and require_start:
            raise table_error(path, where, f"a {causality} needs a start value")
    elif start is not None:
        raise table_error(
            path, where, f"an {causality} is calculated and must not have a start value"
        )
    if start is not None:
        start = check_number(path, where, "start", start, typ)
    unit = row.get("unit")
    if unit is not None:
        if typ != "Real":
            raise table_error(path, where, f"unit = {unit!r} is only allowed on a Real")
        if unit not in UNITS:
            raise table_error(
                path, where, f"unit = {unit!r} is not defined; known: {sorted(UNITS)}"
            )
    lo = row.get("min")
    hi = row.get("max")
    if (lo is not None or hi is not None) and typ == "Boolean":
        raise table_error(path, where, "min/max are not allowed on a Boolean")
    lo = None if lo is None else check_number(path, where, "min", lo, typ)
    hi = None if hi is None else check_number(path, where, "max", hi, typ)
    if lo is not None and hi is not None and lo > hi:
        raise table_error(path, where, f"min = {lo} exceeds max = {hi}")
    if start is not None and not isinstance(start, bool):
        if lo is not None and start < lo:
            raise table_error(path, where, f"start = {start} is below min = {lo}")
        if hi is not None and start > hi:
            raise table_error(path, where, f"start = {start} is above max = {hi}")
    description = row.get("description", "")
    if not isinstance(description, str):
        raise table_error(path, where, f"description = {description!r} must be a string")
    count = row.get("count", 0)
    if isinstance(count, bool) or not isinstance(count, int) or count < 0 or count == 1:
        raise table_error(path, where, f"count = {count!r} must be an integer >= 2 (or absent)")
    if vr + max(count, 1) - 1 > MAX_VR:
        raise table_error(path, where, f"vr range {vr}..{vr + count - 1} exceeds {MAX_VR}")

    def make(vname: str, vvr: int, array: tuple[str, int] | None) -> Variable:
        return Variable(
            name=vname,
            vr=vvr,
            type=typ,
            causality=causality,
            variability=variability,
            start=start,
            unit=unit,
            min=lo,
            max=hi,
            description=description,
            array=array,
        )

    if count:
        variables = [make(f"{name}_{i + 1}", vr + i, (name, i)) for i in range(count)]
    else:
        variables = [make(name, vr, None)]
    return Row(name, typ, count, unit, description), variables
