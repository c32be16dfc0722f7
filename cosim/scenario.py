"""Machine files (scenarios): one TOML per machine, validated into typed dataclasses.

The sections are in :mod:`cosim.scenario_sections`, their building and checking in
:mod:`cosim.scenario_build`; this module loads a file (a shipped one by name, or a path),
applies ``--set`` overrides, resolves the files it names relative to its folder, and
re-exports the sections.

A scenario says which plant FMU to use and with which parameters, which bus, how the drive
is configured, and which commissioning experiments to run. Every key is checked: an unknown
key, a wrong type or a value out of range raises :class:`~cosim.errors.ScenarioError` with the
dotted name of the offending key, e.g. ``experiments.move.v_max_m_s = -1 must be > 0``.

Values can be overridden by dotted name (``cosim run ballscrew --set drive.gains.Kp=500``,
``--set axes.0.node_id=5`` for the first ``[[axes]]`` table);
the value is parsed as a TOML literal, so ``1e-3``, ``true`` and ``"socketcan:vcan0"`` work.
Plant parameters (``plant.J_m``) are free-form here and are checked against the FMU's own
variable table when the FMU is loaded.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
import warnings
from importlib import resources
from pathlib import Path
from typing import Any

from cosim.errors import ScenarioError
from cosim.scenario_build import apply_overrides, parse_pdo_mappings, scenario_from_dict
from cosim.scenario_sections import (
    PORT_ROLES,
    TRACE_SUFFIXES,
    ActiveDampingSection,
    AxisSection,
    BusSection,
    ChirpSection,
    CncSection,
    DriveSection,
    ExperimentsSection,
    FaultRuleSection,
    FaultsSection,
    GainsSection,
    LimitsSection,
    MachineSection,
    MoveSection,
    OutputSection,
    PlantValue,
    PortsSection,
    PressBrakeSection,
    RackPinionSection,
    Scenario,
    ShakerSection,
    TimingSection,
    fmu_is_path,
)


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package (``cosim/scenarios/*.toml``)."""
    folder = resources.files("cosim") / "scenarios"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def scenario_path(name_or_path: str) -> Path:
    """Resolve a shipped scenario name (``ballscrew``) or a path to a TOML file.

    Raises
    ------
    ScenarioError
        When neither a file nor a shipped scenario of that name exists.
    """
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.is_file():
        if not p.is_file():
            raise ScenarioError(f"scenario file {str(p)!r} does not exist")
        return p
    # A folder of that name (e.g. an output folder in the working directory) is no machine
    # file: the shipped machine of the name is meant.
    shipped = resources.files("cosim") / "scenarios" / f"{name_or_path}.toml"
    if not shipped.is_file():
        if p.exists():
            raise ScenarioError(f"scenario file {str(p)!r} is not a file")
        raise ScenarioError(
            f"unknown scenario {name_or_path!r}; shipped: {', '.join(shipped_scenarios())}"
        )
    return Path(str(shipped))


def load_scenario(name_or_path: str, overrides: list[str] | None = None) -> Scenario:
    """Load, override and validate a scenario.

    Parameters
    ----------
    name_or_path : str
        A shipped scenario name or a TOML file path.
    overrides : list of str, optional
        ``KEY=VALUE`` items applied before validation.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        For a missing file, a TOML syntax error (with line and column), or any invalid key.
    """
    path = scenario_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{path}: {err}") from err
    except UnicodeDecodeError as err:
        raise ScenarioError(f"{path}: not UTF-8 text ({err})") from err
    except ValueError as err:  # an integer of thousands of digits
        raise ScenarioError(f"{path}: {str(err).split(';')[0]}") from None
    overrides = list(overrides or [])
    try:
        return _built(data, overrides, path)
    except ScenarioError as err:
        if str(err).startswith("--set "):  # a malformed item (apply_overrides)
            raise
        raise ScenarioError(f"{_origin(data, overrides, path, str(err))}: {err}") from None


def _built(data: dict[str, Any], overrides: list[str], path: Path) -> Scenario:
    """The scenario of the document ``data`` (left unchanged) with ``overrides`` applied,
    its files resolved; a ScenarioError says what is wrong, without saying where."""
    data = apply_overrides(copy.deepcopy(data), overrides)
    return _resolve_paths(scenario_from_dict(data), path)


def _origin(data: dict[str, Any], overrides: list[str], path: Path, message: str) -> str:
    """Where the error ``message`` of the file ``path`` with ``overrides`` comes from: the
    first ``--set`` item that brings it (``--set KEY=VALUE``), else the file's name (a file
    that fails the same way without the overrides is the file's own error)."""
    before: str | None = None
    for k in range(len(overrides) + 1):
        try:
            _built(data, overrides[:k], path)
            now = None
        except ScenarioError as err:
            now = str(err)
        if now == message and before != message:
            return path.name if k == 0 else f"--set {_shortened(overrides[k - 1])}"
        before = now
    return path.name


def _shortened(item: str, limit: int = 60) -> str:
    """A ``KEY=VALUE`` item for a message: its value cut to fit ``limit`` characters (the
    message repeats the value as read)."""
    if len(item) <= limit:
        return item
    key, _, value = item.partition("=")
    return f"{key}={value[:max(8, limit - len(key) - 2)]}…"


def _relative_file(value: str, key: str, path: Path) -> str:
    """``value`` (a path relative to the machine file ``path``) as an absolute path."""
    p = Path(value).expanduser()
    p = p if p.is_absolute() else (path.parent / p)
    if not p.is_file():
        raise ScenarioError(f"{key} = {value!r}: no such file ({p})")
    return str(p.resolve())


def _eds_file(value: str, key: str, path: Path, node_id: int) -> str:
    """``value`` as :func:`_relative_file`, checked to be an EDS or DCF that parses (the
    message names the key and the file, never the file's contents)."""
    from drivers.od import EdsError, ObjectDictionary

    eds = _relative_file(value, key, path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the bring-up reads it again and warns then
        try:
            ObjectDictionary.from_eds(eds, node_id)
        except EdsError as err:
            raise ScenarioError(f"{key} = {value!r} is not a usable EDS: "
                                f"{err}") from None
        except OSError as err:
            raise ScenarioError(f"{key} = {value!r} cannot be read: "
                                f"{err.strerror or type(err).__name__}") from None
    return eds


def _resolve_paths(sc: Scenario, path: Path) -> Scenario:
    """The files a machine file names, taken from its folder and checked to exist: the
    plant FMU (when ``machine.fmu`` is a path), ``drive.eds`` and ``axes[i].eds`` (which
    must also parse as an EDS), and ``axes[i].dcf``."""
    replace = dataclasses.replace
    if sc.machine.fmu_is_path:
        sc = replace(sc, machine=replace(
            sc.machine, fmu=_relative_file(sc.machine.fmu, "machine.fmu", path)))
    if sc.drive.eds:
        node = next((ax.node_id for ax in sc.axes if not ax.eds), 1)
        sc = replace(sc, drive=replace(
            sc.drive, eds=_eds_file(sc.drive.eds, "drive.eds", path, node)))
    axes = [replace(ax, eds=_eds_file(ax.eds, f"axes[{i}].eds", path, ax.node_id))
            if ax.eds else ax for i, ax in enumerate(sc.axes)]
    axes = [replace(ax, dcf=_relative_file(ax.dcf, f"axes[{i}].dcf", path))
            if ax.dcf else ax for i, ax in enumerate(axes)]
    return replace(sc, axes=axes)


__all__ = [
    "PORT_ROLES",
    "TRACE_SUFFIXES",
    "ActiveDampingSection",
    "AxisSection",
    "BusSection",
    "ChirpSection",
    "CncSection",
    "DriveSection",
    "ExperimentsSection",
    "FaultRuleSection",
    "FaultsSection",
    "GainsSection",
    "LimitsSection",
    "MachineSection",
    "MoveSection",
    "OutputSection",
    "PlantValue",
    "PortsSection",
    "PressBrakeSection",
    "RackPinionSection",
    "Scenario",
    "ShakerSection",
    "TimingSection",
    "apply_overrides",
    "fmu_is_path",
    "load_scenario",
    "parse_pdo_mappings",
    "scenario_from_dict",
    "scenario_path",
    "shipped_scenarios",
]
