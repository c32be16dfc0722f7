"""The variable table of a plant FMU: load, validate, and generate XML and C from it.

Each plant folder holds one ``variables.toml``, the single source of truth for the names,
value references, types, causality, variability, start values, units and descriptions of
its FMI variables. From it the build generates the ``modelDescription.xml`` of FMI 2.0 and of
FMI 3.0 and the C sources the shared glue of both versions compiles against
(``model_variables.h``: value-reference defines, a struct of all variables and the value
rules of the firmware blocks; ``model_variables.c``: the variable metadata table and the
start values).

This module re-exports the parts, each in the module that holds it:

* :mod:`fmus.variable_rows`: one row, its vocabulary (types, causalities, variabilities,
  :data:`UNITS`) and validation, ``count`` expansion (:class:`Row`, :class:`Variable`);
* :mod:`fmus.firmware_templates`: the firmware blocks written once as templates
  (``fmus/firmware_blocks.toml``), with their value rules (:func:`template_limits`);
* :mod:`fmus.firmware_blocks`: a plant's ``[[firmware]]`` declarations expanded per prefix;
* :mod:`fmus.variable_table`: :func:`load_table`, the table layout (see its docstring),
  firmware blocks merged in by value reference (:class:`VariableTable`);
* :mod:`fmus.model_description`: :func:`model_description_xml` (FMI 2.0; the FMI 3.0 writer is
  :mod:`fmus.model_description3`, which the FMI 3.0 build alone hashes);
* :mod:`fmus.model_description_common`: the variable rows and the elements around them, which
  both writers share;
* :mod:`fmus.model_variables_c`: :func:`c_header` and :func:`c_source`.
"""

from __future__ import annotations

from fmus.firmware_blocks import FirmwareBlock
from fmus.firmware_templates import Limit, template_limits
from fmus.model_description import model_description_xml
from fmus.model_variables_c import c_header, c_source
from fmus.variable_rows import CAUSALITIES, TYPES, UNITS, VARIABILITIES, Row, Variable
from fmus.variable_table import GLUE_PARAMETERS, VariableTable, load_table

#: Files of the ``fmus/`` folder that the generated XML and C depend on (besides
#: ``build.py``): the content hash of a build has to cover them all.
GENERATOR_FILES: tuple[str, ...] = (
    "variables.py",
    "variable_rows.py",
    "variable_table.py",
    "firmware_templates.py",
    "firmware_blocks.py",
    "firmware_blocks.toml",
    "model_description.py",
    "model_description_common.py",
    "model_variables_c.py",
)

__all__ = [
    "CAUSALITIES",
    "GENERATOR_FILES",
    "GLUE_PARAMETERS",
    "TYPES",
    "UNITS",
    "VARIABILITIES",
    "FirmwareBlock",
    "Limit",
    "Row",
    "Variable",
    "VariableTable",
    "c_header",
    "c_source",
    "load_table",
    "model_description_xml",
    "template_limits",
]
