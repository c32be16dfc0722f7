"""The variable table of a plant FMU: load and validate a plant's ``variables.toml``.

Each plant folder holds one ``variables.toml``, the single source of truth for the names,
value references, types, causality, variability, start values, units and descriptions of
its FMI variables. Table layout::

    modelIdentifier = "ballscrew"       # a C identifier; also the shared library's name
    description = "..."
    tick_s = 125e-6                     # default drive tick (DefaultExperiment stepSize)
    stop_time_s = 1.0                   # optional, DefaultExperiment stopTime

    variables = [
      { name = "J_m", vr = 1, type = "Real", causality = "parameter", variability = "fixed",
        start = 5.0853e-4, unit = "kg.m2", min = 0.0, description = "motor inertia" },
      { name = "tr_torque", vr = 300, type = "Real", causality = "output", count = 16 },
    ]

    [[firmware]]                        # optional: embedded firmware, one block per prefix
    template = "drive_firmware"         # a template of fmus/firmware_blocks.toml
    instances = [
      { prefix = "fw_", vr = { parameters = 40, commands = 102, excitation = 120, status = 208 },
        text = { torque_input = "T_m" } },
    ]
    start = { Kp = 700.0, Ki = 500.0 }  # the plant's values, by member (also unit, description)

A row with ``count = N`` expands into ``name_1 .. name_N`` with value references
``vr .. vr + N - 1``; in C it becomes one array member ``name[N]`` (:mod:`fmus.variable_rows`).
The rows of a firmware block (:mod:`fmus.firmware_blocks`) join the plant's rows by value
reference: each one sits before the first plant row with a larger value reference, so a
table written in value-reference order stays in that order.

The shared glue needs two fixed Real parameters in every table: ``tick`` (s; its start
defaults to ``tick_s``) and ``max_substep`` (s).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

from fmus.errors import VariableTableError
from fmus.firmware_blocks import FirmwareBlock, expand_firmware
from fmus.variable_rows import (
    Row,
    TableEntry,
    Variable,
    check_number,
    is_c_identifier,
    parse_row,
    table_error,
)

#: Variables the shared glue core (fmus/common/cs_core.c) reads by name.
GLUE_PARAMETERS: tuple[str, ...] = ("tick", "max_substep")

_MODEL_KEYS = {"modelIdentifier", "description", "tick_s", "stop_time_s"}
_TABLE_KEYS = _MODEL_KEYS | {"variables", "firmware"}


@dataclass(frozen=True)
class VariableTable:
    """A validated variable table.

    Attributes
    ----------
    path : pathlib.Path
        The ``variables.toml`` it was loaded from.
    model_identifier : str
        FMI modelIdentifier (C identifier; the shared library is ``<id>.so``).
    description : str
        Model description for the XML.
    tick_s : float
        Default drive tick, s.
    stop_time_s : float
        DefaultExperiment stop time, s.
    rows : tuple[Row, ...]
        Rows (struct members), firmware blocks expanded, in table order.
    variables : tuple[Variable, ...]
        Scalar variables after expansion, in table order.
    blocks : tuple[FirmwareBlock, ...]
        The firmware blocks declared in ``[[firmware]]``, in declaration order.
    """

    path: Path
    model_identifier: str
    description: str
    tick_s: float
    stop_time_s: float
    rows: tuple[Row, ...]
    variables: tuple[Variable, ...]
    blocks: tuple[FirmwareBlock, ...] = ()

    def by_name(self) -> dict[str, Variable]:
        """Map of variable name to :class:`Variable`."""
        return {v.name: v for v in self.variables}


def _merge(plant: list[TableEntry], firmware: list[TableEntry]) -> list[TableEntry]:
    """The plant's entries in table order, each firmware entry before the first plant entry
    with a larger value reference (firmware entries in value-reference order)."""
    pending = sorted(firmware, key=lambda e: e.vr)
    out: list[TableEntry] = []
    k = 0
    for entry in plant:
        while k < len(pending) and pending[k].vr < entry.vr:
            out.append(pending[k])
            k += 1
        out.append(entry)
    out.extend(pending[k:])
    return out


def load_table(path: Path) -> VariableTable:
    """Load and validate a plant's ``variables.toml``.

    Parameters
    ----------
    path : pathlib.Path
        The table file.

    Returns
    -------
    VariableTable
        The validated table, ``count`` rows and firmware blocks expanded.

    Raises
    ------
    fmus.errors.VariableTableError
        If the file is missing, not TOML, or any row, key or firmware declaration is
        malformed; the message names the file, the row (or declaration) and the key.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise VariableTableError(f"{path}: variable table not found") from err
    except tomllib.TOMLDecodeError as err:
        raise VariableTableError(f"{path}: not valid TOML: {err}") from err
    unknown = set(data) - _TABLE_KEYS
    if unknown:
        raise table_error(
            path,
            "top level",
            f"unknown key(s) {sorted(unknown)}; allowed: {sorted(_TABLE_KEYS)}",
        )
    ident = data.get("modelIdentifier")
    if not is_c_identifier(ident):
        raise table_error(
            path, "model fields", f"modelIdentifier = {ident!r} must be a C identifier"
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise table_error(path, "model fields", f"description = {description!r} must be a string")
    if "tick_s" not in data:
        raise table_error(path, "model fields", "missing key 'tick_s'")
    tick_s = check_number(path, "model fields", "tick_s", data["tick_s"], "Real")
    if tick_s <= 0:
        raise table_error(path, "model fields", f"tick_s = {tick_s} must be > 0")
    stop = check_number(path, "model fields", "stop_time_s", data.get("stop_time_s", 1.0), "Real")
    if stop <= 0:
        raise table_error(path, "model fields", f"stop_time_s = {stop} must be > 0")

    raw_rows = data.get("variables")
    if not isinstance(raw_rows, list) or not raw_rows:
        raise table_error(path, "variables", "missing or empty 'variables' array")
    plant: list[TableEntry] = []
    for i, raw in enumerate(raw_rows):
        row, expanded = parse_row(path, f"variables[{i}]", raw)
        plant.append(TableEntry(f"variables[{i}]", row, tuple(expanded)))
    firmware, blocks = expand_firmware(path, data.get("firmware"))

    rows: list[Row] = []
    variables: list[Variable] = []
    row_names: set[str] = set()
    names: dict[str, str] = {}
    vrs: dict[int, str] = {}
    for entry in _merge(plant, firmware):
        if entry.row.name in row_names:
            raise table_error(path, f"{entry.where} ({entry.row.name})", "duplicate row name")
        row_names.add(entry.row.name)
        for var in entry.variables:
            if var.name in names:
                raise table_error(
                    path, f"{entry.where} ({var.name})", f"duplicate name (also {names[var.name]})"
                )
            if var.vr in vrs:
                raise table_error(
                    path,
                    f"{entry.where} ({var.name})",
                    f"value reference {var.vr} already used by {vrs[var.vr]!r}",
                )
            names[var.name] = entry.where
            vrs[var.vr] = var.name
        rows.append(entry.row)
        variables.extend(entry.variables)

    by_name = {v.name: v for v in variables}
    for glue_name in GLUE_PARAMETERS:
        glue = by_name.get(glue_name)
        if glue is None or (glue.type, glue.causality, glue.variability) != (
            "Real",
            "parameter",
            "fixed",
        ):
            raise table_error(
                path,
                "variables",
                f"the glue needs a fixed Real parameter {glue_name!r} (unit s)",
            )
    tick_var = by_name["tick"]
    if tick_var.start is None:
        tick_var = replace(tick_var, start=tick_s)
        variables = [tick_var if v.name == "tick" else v for v in variables]
    elif tick_var.start != tick_s:
        raise table_error(
            path,
            "variables (tick)",
            f"start = {tick_var.start} differs from tick_s = {tick_s}",
        )
    return VariableTable(
        path=path,
        model_identifier=ident,
        description=description,
        tick_s=float(tick_s),
        stop_time_s=float(stop),
        rows=tuple(rows),
        variables=tuple(variables),
        blocks=tuple(blocks),
    )
