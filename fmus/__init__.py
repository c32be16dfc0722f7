"""Plant FMUs: C sources, the shared FMI 2.0 glue and drive firmware, and their build.

One folder per plant (``ballscrew/``: ``variables.toml``, ``model.c``, ``reference/``) and
``common/`` (FMI glue, model API, drive firmware). :mod:`fmus.build` turns a plant into a
standard FMI 2.0 co-simulation FMU; :mod:`fmus.variables` generates the XML and C header
from the variable table.
"""

from fmus.build import available_plants, build_all, build_fmu, ensure_fmu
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
]
