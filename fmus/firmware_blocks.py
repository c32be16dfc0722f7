"""Firmware blocks: the variables of a firmware template, expanded per prefix into a plant table.

A plant's ``variables.toml`` declares the firmware it embeds in ``[[firmware]]`` tables (see
:mod:`fmus.variable_table`): a template of :mod:`fmus.firmware_templates` and its instances,
each with a prefix (``fw1_``), the base value reference of each of the template's sections,
and the text of the description placeholders; the plant's start values, units and
descriptions apply to every instance. :func:`expand_firmware` turns the declarations into
validated table rows, refusing an unknown template, a duplicate prefix, and every
incomplete or inconsistent declaration with a message naming it.
"""

from __future__ import annotations

import string
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmus.firmware_templates import TEMPLATE_FILE, FirmwareTemplate, firmware_templates
from fmus.variable_rows import MAX_VR, TableEntry, is_c_identifier, parse_row, table_error

#: Keys of one ``[[firmware]]`` declaration of a plant table.
DECLARATION_KEYS: frozenset[str] = frozenset(
    {"template", "instances", "start", "unit", "description"}
)
#: Keys of one instance of a declaration.
INSTANCE_KEYS: frozenset[str] = frozenset({"prefix", "vr", "text"})


@dataclass(frozen=True)
class FirmwareBlock:
    """One instance of a firmware template in a plant table.

    Attributes
    ----------
    template : str
        Template name.
    prefix : str
        Prefix of its variables (``fw1_``).
    vr_bases : Mapping[str, int]
        Base value reference of each section.
    text : Mapping[str, str]
        The instance's description placeholders.
    declaration : int
        Index of its ``[[firmware]]`` declaration in the table.
    variables : tuple[str, ...]
        Names of its scalar variables (arrays expanded), in template order.
    """

    template: str
    prefix: str
    vr_bases: Mapping[str, int]
    text: Mapping[str, str]
    declaration: int
    variables: tuple[str, ...]


def _placeholders(text: str) -> list[str]:
    """The ``{name}`` fields of a description (ValueError on a malformed one)."""
    names = []
    for _, name, spec, conversion in string.Formatter().parse(text):
        if name is None:
            continue
        if not name.isidentifier() or spec or conversion:
            raise ValueError(f"{{{name}}} is not a plain {{name}} placeholder")
        names.append(name)
    return names


def _table_of(path: Path, where: str, key: str, value: Any, members: tuple[str, ...]) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise table_error(path, where, f"{key} must be a table of member = value")
    unknown = [k for k in value if k not in members]
    if unknown:
        raise table_error(
            path, where, f"{key}: {unknown} not in the template; its members: {list(members)}"
        )
    return value


def _check_instance(
    path: Path, where: str, raw: Any, template: FirmwareTemplate
) -> tuple[str, dict[str, int], dict[str, str]]:
    """The prefix, section bases and text of one instance."""
    if not isinstance(raw, dict):
        raise table_error(path, where, f"an instance must be a table, got {raw!r}")
    unknown = set(raw) - INSTANCE_KEYS
    if unknown:
        raise table_error(
            path, where, f"unknown key(s) {sorted(unknown)}; allowed: {sorted(INSTANCE_KEYS)}"
        )
    prefix = raw.get("prefix")
    if not is_c_identifier(prefix):
        raise table_error(path, where, f"prefix = {prefix!r} must be a C identifier like 'fw1_'")
    where = f"{where} ({prefix})"
    bases = raw.get("vr")
    if not isinstance(bases, dict):
        raise table_error(
            path, where, f"vr must be a table of each section's base: {list(template.sections)}"
        )
    missing = [s for s in template.sections if s not in bases]
    extra = [s for s in bases if s not in template.sections]
    if missing or extra:
        raise table_error(
            path,
            where,
            f"vr must give the base of each section {list(template.sections)} of template "
            f"{template.name!r}" + (f"; missing {missing}" if missing else "")
            + (f"; unknown {extra}" if extra else ""),
        )
    for section, base in bases.items():
        if isinstance(base, bool) or not isinstance(base, int) or not 0 <= base <= MAX_VR:
            raise table_error(
                path, where, f"vr.{section} = {base!r} must be an integer in 0..{MAX_VR}"
            )
    text = raw.get("text", {})
    if not isinstance(text, dict) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in text.items()
    ):
        raise table_error(path, where, f"text = {text!r} must be a table of strings")
    if "prefix" in text:
        raise table_error(path, where, "text.prefix is reserved: {prefix} is the instance's prefix")
    return prefix, dict(bases), dict(text)


def expand_firmware(path: Path, declarations: Any) -> tuple[list[TableEntry], list[FirmwareBlock]]:
    """Expand the ``[[firmware]]`` declarations of a plant table into validated rows.

    Each declaration names a template and lists its instances; its ``start``, ``unit`` and
    ``description`` tables (by member) apply to every instance. A member's start value
    comes from the declaration, else from the template (the plant must give those the
    template has none of); its description is the declaration's, else the template's, with
    the instance's ``text`` (and ``{prefix}``) filled in.

    Parameters
    ----------
    path : pathlib.Path
        The plant table, for the messages.
    declarations : Any
        The TOML value of ``firmware`` (an array of tables), or None.

    Returns
    -------
    (list of TableEntry, list of FirmwareBlock)
        The rows of every instance (for the table to merge by value reference), and the
        instances.

    Raises
    ------
    fmus.errors.VariableTableError
        On an unknown template, a duplicate prefix, a missing or unknown section base, an
        override of an unknown member, a missing start value, a start value outside the
        limit, a placeholder without text, or any row error; the message names the
        declaration, the instance and the variable.
    """
    if declarations is None:
        return [], []
    if not isinstance(declarations, list):
        raise table_error(path, "firmware", "must be an array of tables ([[firmware]])")
    templates = firmware_templates()
    entries: list[TableEntry] = []
    blocks: list[FirmwareBlock] = []
    prefixes: dict[str, str] = {}
    for i, decl in enumerate(declarations):
        dwhere = f"firmware[{i}]"
        if not isinstance(decl, dict):
            raise table_error(path, dwhere, f"a declaration must be a table, got {decl!r}")
        unknown = set(decl) - DECLARATION_KEYS
        if unknown:
            raise table_error(
                path,
                dwhere,
                f"unknown key(s) {sorted(unknown)}; allowed: {sorted(DECLARATION_KEYS)}",
            )
        name = decl.get("template")
        template = templates.get(name) if isinstance(name, str) else None
        if template is None:
            raise table_error(
                path,
                dwhere,
                f"template = {name!r} is not a firmware template of {TEMPLATE_FILE.name}; "
                f"known: {sorted(templates)}",
            )
        members = template.members
        starts = _table_of(path, dwhere, "start", decl.get("start"), members)
        units = _table_of(path, dwhere, "unit", decl.get("unit"), members)
        descriptions = _table_of(path, dwhere, "description", decl.get("description"), members)
        instances = decl.get("instances")
        if not isinstance(instances, list) or not instances:
            raise table_error(path, dwhere, "instances must be a non-empty array of tables")
        for j, raw in enumerate(instances):
            iwhere = f"{dwhere}.instances[{j}]"
            prefix, bases, text = _check_instance(path, iwhere, raw, template)
            if prefix in prefixes:
                raise table_error(
                    path,
                    f"{iwhere} ({prefix})",
                    f"duplicate prefix: {prefix!r} is already used by {prefixes[prefix]}",
                )
            prefixes[prefix] = iwhere
            fields = {**text, "prefix": prefix}
            used_text: set[str] = set()
            names: list[str] = []
            for tv in template.variables:
                vwhere = f"{iwhere} ({prefix}{tv.member})"
                row: dict[str, Any] = dict(tv.row)
                row["name"] = prefix + tv.member
                row["vr"] = bases[tv.section] + tv.offset
                if tv.member in starts:
                    row["start"] = starts[tv.member]
                elif tv.needs_start:
                    raise table_error(
                        path,
                        vwhere,
                        f"template {template.name!r} has no start value for {tv.member!r}; "
                        f"give it in {dwhere}.start",
                    )
                if tv.member in units:
                    row["unit"] = units[tv.member]
                description = descriptions.get(tv.member, row.get("description", ""))
                if isinstance(description, str):
                    try:
                        keys = _placeholders(description)
                    except ValueError as err:
                        raise table_error(path, vwhere, f"description: {err}") from None
                    missing = [k for k in keys if k not in fields]
                    if missing:
                        raise table_error(
                            path,
                            vwhere,
                            f"the description uses {{{missing[0]}}}; give it in the "
                            f"instance's text (has: {sorted(text)})",
                        )
                    used_text.update(keys)
                    description = description.format_map(fields)
                row["description"] = description
                if tv.limit is not None:
                    lo, hi = tv.limit.fmi_bounds(tv.type)
                    if lo is not None:
                        row["min"] = lo
                    if hi is not None:
                        row["max"] = hi
                parsed_row, variables = parse_row(path, iwhere, row)
                start = variables[0].start
                if tv.limit is not None and start is not None and not tv.limit.admits(start):
                    raise table_error(
                        path, vwhere, f"start = {start} must be {tv.limit.rule} (the limit)"
                    )
                entries.append(TableEntry(iwhere, parsed_row, tuple(variables)))
                names.extend(v.name for v in variables)
            unused = sorted(set(text) - used_text)
            if unused:
                raise table_error(
                    path, f"{iwhere} ({prefix})", f"text {unused} is used by no description"
                )
            blocks.append(FirmwareBlock(template.name, prefix, bases, text, i, tuple(names)))
    return entries, blocks


__all__ = [
    "DECLARATION_KEYS",
    "INSTANCE_KEYS",
    "FirmwareBlock",
    "expand_firmware",
]
