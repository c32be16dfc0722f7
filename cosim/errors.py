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


class DcfError(ScenarioError):
    """A device configuration file (DCF) does not fit the drive it is given for: another node
    ID or device, an object its EDS lacks, a read-only object, or a value out of range; the
    message names the file, the object and the value. Nothing was sent (exit code 2)."""


class AnalysisError(CosimError, ValueError):
    """An FRF or modal fit cannot be computed from the given data."""


class CommissioningError(CosimError, RuntimeError):
    """A commissioning step failed (bring-up, drive fault, experiment)."""


class DriveSilentError(CommissioningError):
    """A drive stopped answering on the bus (no TPDO for a SYNC within the time-out)."""


class OutputFolderError(CosimError, ValueError):
    """The output folder cannot be used: it holds files this tool did not write, is a file,
    or is in use by another run. Nothing was simulated (the CLI exits with code 2)."""


class OutputWriteError(CosimError, OSError):
    """A result file could not be written (no space left on device, ...); what was written
    before is kept (the CLI exits with code 4). ``errno`` and ``filename`` are the cause's."""

    def __init__(self, message: str, errno: int | None = None,
                 filename: str | None = None) -> None:
        super().__init__(message)
        self.errno = errno  # type: ignore[misc]
        self.filename = filename

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class SspExportError(CosimError, ValueError):
    """A machine cannot be written as an SSP archive: the ``--out`` file cannot be written
    (its folder is missing or read-only, it is a folder, it does not end in ``.ssp``) or a
    plant parameter has no SSP value. Nothing was written (the CLI exits with code 2)."""
