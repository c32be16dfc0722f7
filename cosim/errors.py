"""Exception root of the :mod:`cosim` package.

Every error raised on purpose by :mod:`cosim` derives from :class:`CosimError`, and also
from the built-in exception that fits, so callers can catch either.
"""

from __future__ import annotations


class CosimError(Exception):
    """Root of all errors raised by :mod:`cosim`."""


class FmuCallError(CosimError, RuntimeError):
    """An FMI function returned fmi2Error/fmi2Fatal (or a status other than fmi2OK)."""


class ScenarioError(CosimError, ValueError):
    """A scenario file, key or value is malformed; the message names the offending item."""


class AnalysisError(CosimError, ValueError):
    """An FRF or modal fit cannot be computed from the given data."""


class CommissioningError(CosimError, RuntimeError):
    """A commissioning step failed (bring-up, drive fault, experiment)."""


class DriveSilentError(CommissioningError):
    """A drive stopped answering on the bus (no TPDO for a SYNC within the time-out)."""
