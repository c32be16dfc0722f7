"""Plant FMUs: C sources, the shared FMI 2.0 and FMI 3.0 glue and drive firmware, and their build.

One folder per plant (``ballscrew/``: ``variables.toml``, ``model.c``, ``reference/``) and
``common/`` (the FMI 2.0 and FMI 3.0 glue over one co-simulation core, model API, drive
firmware). :mod:`fmus.build` turns a plant into a standard FMI 2.0 co-simulation FMU or,
from the same sources, an FMI 3.0 one (:func:`fmu_name` names either file);
:mod:`fmus.variables` generates the XML and C header from the variable table.
"""

from fmus.build import available_plants, build_all, build_fmu, ensure_fmu, fmu_name
from fmus.errors import (
    CompilerNotFoundError,
    FmuBuildError,
    FmuMismatchError,
    FmusError,
    VariableTableError,
)

__all__ = [
    "CompilerNotFoundError",
    "FmuBuildError",
    "FmuMismatchError",
    "FmusError",
    "VariableTableError",
    "available_plants",
    "build_all",
    "build_fmu",
    "ensure_fmu",
    "fmu_name",
]
