"""Exception root of the :mod:`fmus` package (FMU build and variable tables).

Every error raised on purpose by :mod:`fmus` derives from :class:`FmusError`, and also from
the built-in exception that fits, so callers can catch either.
"""

from __future__ import annotations

import os
from pathlib import Path


class FmusError(Exception):
    """Root of all errors raised by :mod:`fmus`."""


class FmuBuildError(FmusError, RuntimeError):
    """An FMU could not be built: the compiler failed (its stderr is in the message), or an
    input of the build is missing or malformed."""


class VariableTableError(FmuBuildError, ValueError):
    """A ``variables.toml`` table is malformed; the message names the file, row and key."""


class CompilerNotFoundError(FmuBuildError, FileNotFoundError):
    """No C compiler was found; the message names what was looked for."""


class UnknownPlantError(FmuBuildError, KeyError):
    """No plant folder of that name exists under ``fmus/``."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0]) if self.args else ""


class FmuMismatchError(FmuBuildError, FileExistsError):
    """A file in the user's FMU folder (``$COSIM_FMU_DIR``) is not the FMU this version builds.

    Files in that folder belong to the user and are never overwritten: the message names the
    file, the GUID found (or why none could be read: truncated, not a zip) and the GUID
    expected, and says how to fix it (delete the file, or unset ``COSIM_FMU_DIR``).

    Parameters
    ----------
    path : str or os.PathLike
        The refused ``.fmu`` file.
    found_guid : str or None
        GUID in its ``modelDescription.xml``; None when it could not be read.
    expected_guid : str
        GUID of the current build of that plant (from its content hash).
    problem : str, optional
        Why the file is unusable beyond the GUID, e.g. ``"not a zip archive (9 bytes)"``.
    env_var : str, optional
        Name of the environment variable that selected the folder.

    Attributes
    ----------
    path : pathlib.Path
        The refused file (left as it was).
    found_guid : str or None
        GUID found in it, if any.
    expected_guid : str
        GUID expected.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        found_guid: str | None,
        expected_guid: str,
        problem: str | None = None,
        env_var: str = "COSIM_FMU_DIR",
    ) -> None:
        self.path = Path(path)
        self.found_guid = found_guid
        self.expected_guid = expected_guid
        self.problem = problem
        self.env_var = env_var
        found = f"GUID {found_guid}" if found_guid is not None else "no readable GUID"
        if problem:
            found = f"{found} ({problem})"
        super().__init__(
            f"{self.path} is not the FMU this version builds: found {found}, expected GUID "
            f"{expected_guid}. Files in ${env_var} ({self.path.parent}) are never overwritten: "
            f"delete {self.path} to have it rebuilt there, or unset {env_var} to build into "
            "the per-user cache."
        )

    def __reduce__(
        self,
    ) -> tuple[type[FmuMismatchError], tuple[Path, str | None, str, str | None, str]]:
        # picklable with its fields (e.g. raised in a sweep worker process)
        return (
            type(self),
            (self.path, self.found_guid, self.expected_guid, self.problem, self.env_var),
        )
