"""The plant FMU of a machine file: where it is, and whether it can run as a plant here.

:func:`read_plant_fmu` refuses a file that is no usable plant (missing, not an FMU, FMI 1.0 or
3.0, model exchange only, no binary for this platform) with a :class:`PlantFmuError` naming
the file, before an FMU instance exists; :func:`plant_fmu_path` finds the file a machine
file names (a shipped plant is built on demand). Whether its variables fit the machine file
is :mod:`cosim.plant_check`'s question.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Iterable
from pathlib import Path
from xml.etree import ElementTree

import fmpy
from fmpy.model_description import ModelDescription

from cosim.errors import ScenarioError
from cosim.scenario import Scenario
from fmus.build import available_plants, ensure_fmu


class PlantFmuError(ScenarioError):
    """The file named as the plant is no usable FMI 2.0 co-simulation FMU for this platform
    (the message names the file and says what it is instead)."""


def _fmi_version_of(path: Path, xml: bytes) -> str:
    """The ``fmiVersion`` attribute of a modelDescription.xml, read from its root element."""
    try:
        for _, elem in ElementTree.iterparse(io.BytesIO(xml), events=("start",)):
            return str(elem.get("fmiVersion") or "")
    except ElementTree.ParseError as err:
        raise PlantFmuError(
            f"plant FMU {path}: modelDescription.xml is not well-formed XML ({err})"
        ) from err
    raise PlantFmuError(f"plant FMU {path}: modelDescription.xml is empty")  # pragma: no cover


def binary_platforms(names: Iterable[str]) -> list[str]:
    """The platforms an FMU carries binaries for, from its archive member names.

    Parameters
    ----------
    names : iterable of str
        The zip member names (``binaries/linux64/m.so``, ``sources/model.c``...).

    Returns
    -------
    list of str
        Sorted folder names under ``binaries/`` that hold a file (``linux64``, ``win64``,
        ``x86_64-linux``...), then ``c-code`` when the FMU carries C sources.
    """
    platforms: set[str] = set()
    sources = False
    for name in names:
        parts = name.split("/")
        if len(parts) >= 3 and parts[0] == "binaries" and parts[-1]:
            platforms.add(parts[1])
        elif parts[0] == "sources" and name.endswith(".c"):
            sources = True
    return sorted(platforms) + (["c-code"] if sources else [])


def read_plant_fmu(path: Path) -> ModelDescription:
    """Read the model description of a plant FMU, refusing what cannot run as a plant here.

    Parameters
    ----------
    path : pathlib.Path
        The ``.fmu`` file.

    Returns
    -------
    fmpy.model_description.ModelDescription
        The parsed (and validated) FMI 2.0 co-simulation model description.

    Raises
    ------
    PlantFmuError
        Naming ``path``, when it does not exist or is a folder; is not a zip archive or has
        no ``modelDescription.xml``; is FMI 1.0 or FMI 3.0 (this tool needs FMI 2.0
        co-simulation); has an invalid model description; is model exchange only; or has
        no binary for this platform (the message lists the platforms it has).
    """
    path = Path(path)
    if not path.exists():
        raise PlantFmuError(f"plant FMU {path}: no such file")
    if path.is_dir():
        raise PlantFmuError(f"plant FMU {path} is a folder; name the .fmu file (a zip archive)")
    if not zipfile.is_zipfile(path):
        raise PlantFmuError(
            f"plant FMU {path} is not an FMU: not a zip archive (an FMU is a zip with a "
            "modelDescription.xml)"
        )
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            if "modelDescription.xml" not in names:
                raise PlantFmuError(
                    f"plant FMU {path} is not an FMU: the zip archive has no "
                    "modelDescription.xml at its top level"
                )
            xml = zf.read("modelDescription.xml")
    except (zipfile.BadZipFile, OSError) as err:
        raise PlantFmuError(f"plant FMU {path}: cannot read the zip archive ({err})") from err
    version = _fmi_version_of(path, xml)
    needs = "this tool needs FMI 2.0 co-simulation"
    if version.startswith("1."):
        raise PlantFmuError(f"plant FMU {path} is FMI {version}; {needs}")
    if version.startswith("3."):
        raise PlantFmuError(f"plant FMU {path} is FMI 3.0; {needs} (export the model as "
                            "FMI 2.0)")
    if not version.startswith("2."):
        raise PlantFmuError(
            f"plant FMU {path}: fmiVersion = {version!r} is no FMI version; {needs}"
        )
    try:
        md = fmpy.read_model_description(str(path))
    except Exception as err:  # fmpy raises ValidationError (a bare Exception) and lxml's
        raise PlantFmuError(
            f"plant FMU {path}: its modelDescription.xml is not valid FMI 2.0: {err}"
        ) from err
    if md.coSimulation is None:
        raise PlantFmuError(
            f"plant FMU {path} is a model-exchange FMU only (no CoSimulation element); "
            f"{needs}"
        )
    platform = fmpy.platform  # linux64 here
    binary = f"binaries/{platform}/{md.coSimulation.modelIdentifier}{fmpy.sharedLibraryExtension}"
    if binary not in names:
        have = binary_platforms(names)
        hint = (
            "; it carries C sources: compile them for this platform "
            "(fmpy.util.compile_platform_binary)" if "c-code" in have else ""
        )
        raise PlantFmuError(
            f"plant FMU {path} has no binary for this platform ({platform}: no {binary}); "
            f"it has: {', '.join(have) if have else 'no binaries at all'}{hint}"
        )
    return md


# --------------------------------------------------------------------------- helpers


def plant_fmu_path(scenario: Scenario) -> Path:
    """The plant FMU of the machine file: its path, or the shipped plant built on demand.

    Raises
    ------
    ScenarioError
        For an unknown shipped plant (the message lists the shipped ones).
    """
    if scenario.machine.fmu_is_path:
        return Path(scenario.machine.fmu)
    if scenario.machine.fmu not in available_plants():
        raise ScenarioError(
            f"machine.fmu = {scenario.machine.fmu!r} is neither a shipped plant "
            f"({', '.join(available_plants())}) nor a path to an FMU (end it in .fmu)"
        )
    return ensure_fmu(scenario.machine.fmu)


__all__ = ["PlantFmuError", "binary_platforms", "plant_fmu_path", "read_plant_fmu"]
