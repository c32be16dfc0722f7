"""Generate the FMI 2.0 co-simulation ``modelDescription.xml`` of a plant from its table.

The variables appear in table order (:mod:`fmus.variable_table`, firmware blocks expanded),
with the units they use, their ranges and start values; every output is also an initial
unknown.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from fmus.variable_rows import UNITS
from fmus.variable_table import VariableTable


def _fmt_value(value: float | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def model_description_xml(table: VariableTable, guid: str, source_files: list[str]) -> str:
    """Generate the FMI 2.0 co-simulation ``modelDescription.xml``.

    Parameters
    ----------
    table : VariableTable
        The validated variable table.
    guid : str
        The FMU's GUID (``{...}``), deterministic from the build's content hash.
    source_files : list[str]
        The ``.c`` files under ``sources/`` to list in ``<SourceFiles>`` (FMI 2.0 §4.3.1).

    Returns
    -------
    str
        The XML text (UTF-8 declaration included).
    """
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": table.model_identifier,
            "guid": guid,
            "description": table.description,
            "generationTool": "feeddrive-cosim fmus.build",
            "variableNamingConvention": "flat",
            "numberOfEventIndicators": "0",
        },
    )
    cs = ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": table.model_identifier,
            "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": "true",
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            # the glue allocates with calloc/free itself (allowed by FMI 2.0 §2.1.5)
            "canNotUseMemoryManagementFunctions": "true",
            "canGetAndSetFMUstate": "false",
            "canSerializeFMUstate": "false",
            "providesDirectionalDerivative": "false",
        },
    )
    files = ET.SubElement(cs, "SourceFiles")
    for name in source_files:
        ET.SubElement(files, "File", {"name": name})

    used_units = sorted({v.unit for v in table.variables if v.unit is not None})
    if used_units:
        units = ET.SubElement(root, "UnitDefinitions")
        for unit in used_units:
            el = ET.SubElement(units, "Unit", {"name": unit})
            ET.SubElement(el, "BaseUnit", {k: str(e) for k, e in UNITS[unit].items()})

    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(
        cats,
        "Category",
        {"name": "logStatusError", "description": "calls that return fmi2Error (always on)"},
    )
    ET.SubElement(cats, "Category", {"name": "logAll", "description": "informational messages"})
    ET.SubElement(
        root,
        "DefaultExperiment",
        {
            "startTime": "0.0",
            "stopTime": repr(table.stop_time_s),
            "stepSize": repr(table.tick_s),
        },
    )

    mv = ET.SubElement(root, "ModelVariables")
    outputs: list[int] = []
    for index, var in enumerate(table.variables, start=1):
        attrs = {
            "name": var.name,
            "valueReference": str(var.vr),
            "description": var.description,
            "causality": var.causality,
            "variability": var.variability,
        }
        if var.causality != "input":  # FMI 2.0: inputs must not declare initial
            attrs["initial"] = var.initial
        if not var.description:
            del attrs["description"]
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs: dict[str, str] = {}
        if var.unit is not None:
            tattrs["unit"] = var.unit
        if var.min is not None:
            tattrs["min"] = _fmt_value(var.min)
        if var.max is not None:
            tattrs["max"] = _fmt_value(var.max)
        if var.start is not None:
            tattrs["start"] = _fmt_value(var.start)
        ET.SubElement(sv, var.type, tattrs)
        if var.causality == "output":
            outputs.append(index)

    ms = ET.SubElement(root, "ModelStructure")
    if outputs:
        out_el = ET.SubElement(ms, "Outputs")
        init_el = ET.SubElement(ms, "InitialUnknowns")
        # No 'dependencies' attribute: each output may depend on every input (FMI 2.0
        # §2.2.8). All outputs have initial="calculated", so all are initial unknowns.
        for index in outputs:
            ET.SubElement(out_el, "Unknown", {"index": str(index)})
        for index in outputs:
            ET.SubElement(init_el, "Unknown", {"index": str(index)})
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
