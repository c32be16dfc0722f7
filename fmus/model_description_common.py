"""The parts the FMI 2.0 and FMI 3.0 ``modelDescription.xml`` writers share.

:mod:`fmus.model_description` (FMI 2.0) and :mod:`fmus.model_description3` (FMI 3.0) write the
same variables from one table with the same value formatting; what differs is where the parts
go (FMI 2.0 puts a variable's unit, range and start on its type element, FMI 3.0 on the
variable element) and the names of the types. The helpers here build the parts:

* :func:`variable_attributes` and :func:`value_attributes`: the attributes of one variable row;
* :func:`add_unit_definitions`, :func:`add_log_categories`, :func:`add_default_experiment`:
  the elements around the variables;
* :func:`to_xml`: the indented text with its XML declaration.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable

from fmus.variable_rows import UNITS, Variable
from fmus.variable_table import VariableTable

_XML_DECLARATION = '<?xml version="1.0" encoding="UTF-8"?>\n'


def fmt_value(value: float | bool) -> str:
    """An XML attribute value: ``true``/``false``, an integer, or a float's shortest repr."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def variable_attributes(var: Variable) -> dict[str, str]:
    """The attributes that name and classify a variable, in the order both versions write.

    Parameters
    ----------
    var : Variable
        One variable of the table.

    Returns
    -------
    dict[str, str]
        ``name``, ``valueReference``, ``description`` (when there is one), ``causality``,
        ``variability`` and, except for inputs, ``initial`` (inputs must not declare it in
        FMI 2.0 and are exact by default in FMI 3.0).
    """
    attrs = {"name": var.name, "valueReference": str(var.vr)}
    if var.description:
        attrs["description"] = var.description
    attrs["causality"] = var.causality
    attrs["variability"] = var.variability
    if var.causality != "input":
        attrs["initial"] = var.initial
    return attrs


def value_attributes(var: Variable) -> dict[str, str]:
    """The attributes of a variable's values: ``unit``, ``min``, ``max``, ``start``, each
    when the table gives it."""
    attrs: dict[str, str] = {}
    if var.unit is not None:
        attrs["unit"] = var.unit
    if var.min is not None:
        attrs["min"] = fmt_value(var.min)
    if var.max is not None:
        attrs["max"] = fmt_value(var.max)
    if var.start is not None:
        attrs["start"] = fmt_value(var.start)
    return attrs


def add_unit_definitions(root: ET.Element, units: Iterable[str]) -> None:
    """``<UnitDefinitions>`` with the SI base units of each unit name, sorted; none when
    ``units`` is empty."""
    names = sorted(set(units))
    if not names:
        return
    el = ET.SubElement(root, "UnitDefinitions")
    for unit in names:
        unit_el = ET.SubElement(el, "Unit", {"name": unit})
        ET.SubElement(unit_el, "BaseUnit", {k: str(e) for k, e in UNITS[unit].items()})


def add_log_categories(root: ET.Element, error_status: str) -> None:
    """``<LogCategories>``: ``logStatusError`` (the calls that return ``error_status``,
    always on) and ``logAll``."""
    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(
        cats,
        "Category",
        {"name": "logStatusError", "description": f"calls that return {error_status} (always on)"},
    )
    ET.SubElement(cats, "Category", {"name": "logAll", "description": "informational messages"})


def add_default_experiment(root: ET.Element, table: VariableTable) -> None:
    """``<DefaultExperiment>`` from 0 s to the table's ``stop_time_s`` in steps of its
    ``tick_s``."""
    ET.SubElement(
        root,
        "DefaultExperiment",
        {
            "startTime": "0.0",
            "stopTime": repr(table.stop_time_s),
            "stepSize": repr(table.tick_s),
        },
    )


def to_xml(root: ET.Element) -> str:
    """The document as text: indented by two spaces, with the UTF-8 declaration and a final
    newline."""
    ET.indent(root, space="  ")
    return _XML_DECLARATION + ET.tostring(root, encoding="unicode") + "\n"
