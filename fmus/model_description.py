"""Generate the FMI 2.0 co-simulation ``modelDescription.xml`` of a plant from its table.

The variables appear in table order (:mod:`fmus.variable_table`, firmware blocks expanded),
with the units they use, their ranges and start values; every output is also an initial
unknown. The rows and the elements around them are written by
:mod:`fmus.model_description_common`, shared with the FMI 3.0 writer.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from fmus.model_description_common import (
    add_default_experiment,
    add_log_categories,
    add_unit_definitions,
    to_xml,
    value_attributes,
    variable_attributes,
)
from fmus.variable_table import VariableTable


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

    add_unit_definitions(root, (v.unit for v in table.variables if v.unit is not None))
    add_log_categories(root, "fmi2Error")
    add_default_experiment(root, table)

    mv = ET.SubElement(root, "ModelVariables")
    outputs: list[int] = []
    for index, var in enumerate(table.variables, start=1):
        sv = ET.SubElement(mv, "ScalarVariable", variable_attributes(var))
        ET.SubElement(sv, var.type, value_attributes(var))  # unit, range, start on the type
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
    return to_xml(root)
