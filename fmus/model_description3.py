"""Generate the FMI 3.0 co-simulation ``modelDescription.xml`` and ``buildDescription.xml``.

The FMI 3.0 twin of :mod:`fmus.model_description`, from the same variable table and with the
same value formatting: the same variables in the same order, with the same names, value
references, causalities, variabilities, start values, ranges and units. FMI 3.0 names the
types by size (Real is ``Float64``, Integer ``Int32``, Boolean stays ``Boolean``), asks for
exactly one independent variable (``time``, in s, value reference :data:`TIME_VR`, served by
the glue ``fmus/common/fmi3_glue.c``), and lists unknowns by value reference
(``<Output>``, ``<InitialUnknown>``). The source files go to ``sources/buildDescription.xml``
(:func:`build_description_xml`), which replaces FMI 2.0's ``<SourceFiles>``. The rows and the
elements around them are written by :mod:`fmus.model_description_common`, shared with the
FMI 2.0 writer.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from fmus.errors import FmuBuildError
from fmus.model_description_common import (
    add_default_experiment,
    add_log_categories,
    add_unit_definitions,
    to_xml,
    value_attributes,
    variable_attributes,
)
from fmus.variable_table import VariableTable

#: Value reference of the independent variable ``time``; the glue (``TIME_VR`` in
#: ``fmus/common/fmi3_glue.c``) serves it, so no table row may use it.
TIME_VR = 0
#: Name of the independent variable.
TIME_NAME = "time"
#: FMI 3.0 element of each table type.
FMI3_TYPES: dict[str, str] = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def check_fmi3_table(table: VariableTable) -> None:
    """Check that a table leaves room for the FMI 3.0 independent variable ``time``.

    Parameters
    ----------
    table : VariableTable
        The validated table.

    Raises
    ------
    fmus.errors.FmuBuildError
        If a variable is named ``time`` or uses value reference :data:`TIME_VR`; the message
        names the table file and the variable.
    """
    for var in table.variables:
        if var.vr == TIME_VR or var.name == TIME_NAME:
            raise FmuBuildError(
                f"{table.path}: variable {var.name!r} (vr {var.vr}) clashes with the FMI 3.0 "
                f"independent variable {TIME_NAME!r} (vr {TIME_VR}): rename it or move it to "
                "another value reference to build an FMI 3.0 FMU"
            )


def model_description3_xml(table: VariableTable, instantiation_token: str) -> str:
    """Generate the FMI 3.0 co-simulation ``modelDescription.xml``.

    Parameters
    ----------
    table : VariableTable
        The validated variable table (checked with :func:`check_fmi3_table`).
    instantiation_token : str
        The FMU's ``instantiationToken`` (``{...}``), deterministic from the build's content
        hash like the FMI 2.0 GUID.

    Returns
    -------
    str
        The XML text (UTF-8 declaration included). The default experiment's ``stopTime``
        and ``stepSize`` are the table's ``stop_time_s`` and ``tick_s``, in s.

    Raises
    ------
    fmus.errors.FmuBuildError
        As :func:`check_fmi3_table`.
    """
    check_fmi3_table(table)
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "3.0",
            "modelName": table.model_identifier,
            "instantiationToken": instantiation_token,
            "description": table.description,
            "generationTool": "feeddrive-cosim fmus.build",
            "variableNamingConvention": "flat",
        },
    )
    ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": table.model_identifier,
            "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canGetAndSetFMUState": "false",
            "canSerializeFMUState": "false",
            "providesDirectionalDerivatives": "false",
            "providesAdjointDerivatives": "false",
            "providesPerElementDependencies": "false",
            "canHandleVariableCommunicationStepSize": "true",
            "maxOutputDerivativeOrder": "0",
            "providesIntermediateUpdate": "false",
            "mightReturnEarlyFromDoStep": "false",
            "canReturnEarlyAfterIntermediateUpdate": "false",
            "hasEventMode": "false",
            "providesEvaluateDiscreteStates": "false",
        },
    )

    # the unit of time, s, besides the table's units
    add_unit_definitions(root, {v.unit for v in table.variables if v.unit is not None} | {"s"})
    add_log_categories(root, "fmi3Error")
    add_default_experiment(root, table)

    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(
        mv,
        "Float64",
        {
            "name": TIME_NAME,
            "valueReference": str(TIME_VR),
            "description": "simulation time (the FMU's tick clock)",
            "causality": "independent",
            "variability": "continuous",
            "unit": "s",
        },
    )
    outputs: list[int] = []
    for var in table.variables:
        attrs = variable_attributes(var) | value_attributes(var)  # all on the variable
        ET.SubElement(mv, FMI3_TYPES[var.type], attrs)
        if var.causality == "output":
            outputs.append(var.vr)

    ms = ET.SubElement(root, "ModelStructure")
    # No 'dependencies' attribute: each output may depend on every input. All outputs have
    # initial="calculated", so all are initial unknowns (FMI 3.0 ModelStructure).
    for vr in outputs:
        ET.SubElement(ms, "Output", {"valueReference": str(vr)})
    for vr in outputs:
        ET.SubElement(ms, "InitialUnknown", {"valueReference": str(vr)})
    return to_xml(root)


def build_description_xml(table: VariableTable, source_files: list[str]) -> str:
    """Generate ``sources/buildDescription.xml`` of an FMI 3.0 FMU.

    Parameters
    ----------
    table : VariableTable
        The validated variable table (for the modelIdentifier).
    source_files : list[str]
        The ``.c`` files under ``sources/`` to compile; the headers sit beside them.

    Returns
    -------
    str
        The XML text: one build configuration, one C99 source file set, linked with the
        C math library.
    """
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": table.model_identifier})
    files = ET.SubElement(config, "SourceFileSet", {"language": "C99"})
    for name in source_files:
        ET.SubElement(files, "SourceFile", {"name": name})
    ET.SubElement(
        config,
        "Library",
        {"name": "m", "external": "true", "description": "the C math library (link with -lm)"},
    )
    return to_xml(root)
