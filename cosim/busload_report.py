"""Bus load of a scenario on classic CAN and CAN FD: the budget, the table, ``cosim busload``.

The cyclic budget of one bus cycle (:func:`cycle_budget`) is what the drives of a scenario
exchange as brought up (:func:`cosim.cnc.dbc.scenario_drive_configs`):

* the SYNC, 0 bytes, every cycle (CiA 301 SYNC, COB-ID 0x080, no counter);
* per drive its RPDOs and TPDOs (:meth:`~cosim.cnc.drive_config.DriveConfig.periodic_frames`),
  every cycle;
* per drive its heartbeat, 1 byte (the NMT state) every 0x1017 ms, averaged over its
  period in the load and counted once in the worst-case cycle;
* optionally the CNC's heartbeat (``cnc_heartbeat_ms``).

:func:`drivers.busload.bus_load_table` puts it on classic CAN 125 k..1 Mbit/s and CAN FD
(500 k / 1 M arbitration, 2 / 5 / 8 Mbit/s data, BRS), per PDO and with each drive's TPDOs
packed into one FD frame; see there for the fit criterion.

``cosim busload SCENARIO [--set K=V] [--mode CSV]`` prints the table; exit code 0, or 1 when
the scenario's own ``bus.bitrate`` (classic CAN) does not fit.
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from cosim.errors import ScenarioError
from drivers.busload import (
    FIT_LOAD_LIMIT_PERCENT,
    LOAD_TABLE_HEADER,
    STANDARD_CONFIGURATIONS,
    BusConfiguration,
    BusLoadRow,
    CycleBudget,
    PeriodicFrame,
    bus_load_table,
    cycle_warning,
    format_load_table,
    load_table_cells,
)
from drivers.cia402 import OperationMode

if TYPE_CHECKING:
    from cosim.cnc.drive_config import DriveConfig
    from cosim.report import Table
    from cosim.scenario import Scenario

#: Exit code of ``cosim busload`` when the configured bit rate fits (cosim.cli EXIT_OK).
EXIT_FITS = 0
#: Exit code when the scenario's own bit rate does not fit (cosim.cli EXIT_CHECK_FAILED).
EXIT_DOES_NOT_FIT = 1


def cycle_budget(
    configs: Sequence[DriveConfig],
    *,
    names: Sequence[str] | None = None,
    cnc_heartbeat_ms: int = 0,
) -> CycleBudget:
    """The cyclic traffic of one bus cycle of the drives ``configs`` (module docstring).

    Parameters
    ----------
    configs : sequence of DriveConfig
        The drives as brought up; all on the same bus cycle.
    names : sequence of str, optional
        Frame-name prefix per drive (default ``node<id>``).
    cnc_heartbeat_ms : int
        The CNC's heartbeat producer time, ms; 0: not sent (the CNC of this project sends
        none unless a drive consumes it).

    Returns
    -------
    CycleBudget
        SYNC and heartbeats as services, the PDOs as PDOs, and one pack group per drive
        with its TPDOs (when it has more than one).

    Raises
    ------
    cosim.errors.ScenarioError
        If ``configs`` is empty, the drives' cycles differ, ``names`` has the wrong length
        or ``cnc_heartbeat_ms`` is negative.
    """
    if not configs:
        raise ScenarioError("cycle_budget needs at least one DriveConfig")
    cycles = sorted({c.cycle_us for c in configs})
    if len(cycles) != 1:
        raise ScenarioError(f"the drives run on different bus cycles {cycles} µs; one SYNC "
                            "paces them all")
    if names is not None and len(names) != len(configs):
        raise ScenarioError(f"names={list(names)!r}: {len(names)} names for {len(configs)} "
                            "drives")
    if cnc_heartbeat_ms < 0:
        raise ScenarioError(f"cnc_heartbeat_ms={cnc_heartbeat_ms!r} must be >= 0")
    cycle_s = configs[0].cycle_s
    labels = list(names) if names is not None else [f"node{c.node_id}" for c in configs]
    pdos: list[PeriodicFrame] = []
    services = [PeriodicFrame("SYNC", 0, cycle_s)]
    groups: list[tuple[str, ...]] = []
    for config, label in zip(configs, labels):
        frames = config.periodic_frames(label)
        pdos += frames
        tpdos = tuple(f.name for f in frames if ".TPDO" in f.name)
        if len(tpdos) > 1:
            groups.append(tpdos)
        if config.heartbeat_ms:
            services.append(PeriodicFrame(f"{label}.heartbeat", 1, config.heartbeat_ms * 1e-3))
    if cnc_heartbeat_ms:
        for cnc_id in sorted({c.cnc_node_id for c in configs}):
            services.append(PeriodicFrame(f"CNC{cnc_id}.heartbeat", 1, cnc_heartbeat_ms * 1e-3))
    return CycleBudget(cycle_s, tuple(pdos), tuple(services), tuple(groups))


def configured_bus(scenario: Scenario) -> BusConfiguration:
    """The scenario's own bus: classic CAN at ``bus.bitrate``."""
    return BusConfiguration(int(scenario.bus.bitrate))


def load_table(
    budget: CycleBudget, configured: BusConfiguration, *, warn: bool = True
) -> list[BusLoadRow]:
    """:func:`drivers.busload.bus_load_table` over the standard configurations with
    ``configured`` marked (and added when it is not a standard one); with ``warn`` a
    :class:`~drivers.busload.BusCycleWarning` for each row that does not fit."""
    rows = bus_load_table(budget, STANDARD_CONFIGURATIONS, configured=configured, pack=True,
                          warn=False)
    if warn:
        for row in rows:
            if not row.fits:
                warnings.warn(cycle_warning(row), stacklevel=2)
    return rows


def scenario_load_table(
    scenario: Scenario, mode: OperationMode = OperationMode.CSV, *, warn: bool = True
) -> tuple[CycleBudget, list[BusLoadRow]]:
    """The budget and load table of ``scenario``'s drives as brought up for ``mode``.

    Raises
    ------
    cosim.errors.ScenarioError
        If the scenario does not load or ``mode`` is not cyclic synchronous.
    """
    from cosim.cnc.dbc import scenario_drive_configs

    budget = cycle_budget(scenario_drive_configs(scenario, mode),
                          cnc_heartbeat_ms=scenario.cnc.heartbeat_ms)
    return budget, load_table(budget, configured_bus(scenario), warn=warn)


def configured_row(rows: Sequence[BusLoadRow]) -> BusLoadRow:
    """The row of the scenario's own configuration.

    Raises
    ------
    cosim.errors.ScenarioError
        If no row is marked configured.
    """
    for row in rows:
        if row.configured:
            return row
    raise ScenarioError("the load table has no row of the configured bus")


def summary_entry(budget: CycleBudget, rows: Sequence[BusLoadRow]) -> dict[str, Any]:
    """The ``bus_load_table`` entry of ``summary.json``: the frames and the rows."""
    return {
        "cycle_us": budget.cycle_us,
        "load_limit_percent": FIT_LOAD_LIMIT_PERCENT,
        "criterion": "fits: worst-case cycle time <= cycle and load <= load_limit_percent; "
                     "worst-case bit stuffing; heartbeats averaged in the load, all in one "
                     "cycle in the worst case",
        "frames": [
            {"name": f.name, "n_bytes": f.n_bytes, "period_s": f.period_s}
            for f in (*budget.services, *budget.pdos)
        ],
        "rows": [dataclasses.asdict(row) for row in rows],
    }


def run_entry(configs: Sequence[DriveConfig], bitrate: int, cnc_heartbeat_ms: int = 0
              ) -> dict[str, Any]:
    """The ``bus_load_table`` entry of a commissioning run's ``summary.json``.

    The table of the drives as the run brought them up, over the standard configurations
    and ``bitrate`` (classic, the scenario's ``bus.bitrate``). Only the configured row is
    warned on (:class:`drivers.busload.BusCycleWarning`): the run uses that bus, the other
    rows are for planning and marked in the table. ``cnc_heartbeat_ms`` adds the CNC's own
    heartbeat (the scenario's ``cnc.heartbeat_ms``).

    Raises
    ------
    cosim.errors.ScenarioError
        As :func:`cycle_budget`.
    """
    budget = cycle_budget(configs, cnc_heartbeat_ms=cnc_heartbeat_ms)
    rows = load_table(budget, BusConfiguration(int(bitrate)), warn=False)
    mine = configured_row(rows)
    if not mine.fits:
        warnings.warn(cycle_warning(mine), stacklevel=2)
    return summary_entry(budget, rows)


def rows_from_entry(entry: dict[str, Any]) -> list[BusLoadRow]:
    """The rows of a ``bus_load_table`` summary entry (:func:`summary_entry`), back as
    :class:`~drivers.busload.BusLoadRow`.

    Raises
    ------
    cosim.errors.ScenarioError
        If a row lacks a field or has an unknown one.
    """
    try:
        return [BusLoadRow(**row) for row in entry["rows"]]
    except (KeyError, TypeError) as err:
        raise ScenarioError(f"bus_load_table entry is malformed: {err}") from err


def report_parts(entry: dict[str, Any]) -> tuple[str, Table]:
    """(paragraph, table) for the bus section of ``report.md`` from a summary entry."""
    rows = rows_from_entry(entry)
    cycle_us = float(entry["cycle_us"])
    n_pdos = sum(1 for f in entry["frames"] if ".RPDO" in f["name"] or ".TPDO" in f["name"])
    n_heartbeats = sum(1 for f in entry["frames"] if f["name"].endswith(".heartbeat"))
    return _report_text(cycle_us, n_pdos, n_heartbeats), report_table(rows)


def report_section(summary: dict[str, Any]) -> tuple[list[str], list[Table]]:
    """(paragraphs, tables) of the load table for a report's bus section, from a run's
    summary; both empty when the summary has no ``bus_load_table``."""
    if "bus_load_table" not in summary:
        return [], []
    text, table = report_parts(summary["bus_load_table"])
    return [text], [table]


def report_table(rows: Sequence[BusLoadRow]) -> Table:
    """The load table for ``report.md`` (:class:`cosim.report.Table`)."""
    from cosim.report import Table

    return Table(list(LOAD_TABLE_HEADER), [list(cells) for cells in load_table_cells(rows)])


def report_text(budget: CycleBudget) -> str:
    """The paragraph above the report's load table: what is counted and the criterion."""
    heartbeats = sum(1 for f in budget.services if f.name.endswith(".heartbeat"))
    return _report_text(budget.cycle_us, len(budget.pdos), heartbeats)


def _report_text(cycle_us: float, n_pdos: int, n_heartbeats: int) -> str:
    return (
        f"Cyclic budget per {cycle_us:.0f} µs cycle ({n_pdos} PDOs, SYNC, {n_heartbeats} "
        "heartbeat(s)) on classic CAN and CAN FD (BRS on; PDOs as FD frames of the same "
        "bytes, SYNC and heartbeats classic), worst-case bit stuffing. Heartbeats are "
        "averaged over their period in the load and all counted in the worst-case cycle. A "
        "configuration fits when the worst-case cycle time is ≤ the cycle and the load ≤ "
        f"{FIT_LOAD_LIMIT_PERCENT:.0f} % (room for SDO, EMCY and error recovery). \"TPDOs "
        "packed\": each drive's TPDOs in one FD frame, which needs CANopen FD drives (PDOs "
        "over 8 bytes)."
    )


def run_busload(args: argparse.Namespace) -> int:
    """``cosim busload``: print the scenario's load table.

    Parameters
    ----------
    args : argparse.Namespace
        ``scenario`` (name or TOML path), ``set`` (list of ``KEY=VALUE``), ``mode``
        (``CSP``/``CSV``/``CST``), and ``load_machine``, the machine-file loader
        (:func:`cosim.machines.load_machine`, given to :func:`register`).

    Returns
    -------
    int
        :data:`EXIT_FITS`, or :data:`EXIT_DOES_NOT_FIT` when the scenario's own
        ``bus.bitrate`` does not fit its cycle.

    Raises
    ------
    cosim.errors.ScenarioError
        If the scenario does not load.
    """
    from cosim.cnc.dbc import scenario_drive_configs

    scenario = args.load_machine(args.scenario, list(args.set), check_fmu=False)
    mode = OperationMode[args.mode]
    configs = scenario_drive_configs(scenario, mode)
    budget = cycle_budget(configs, cnc_heartbeat_ms=scenario.cnc.heartbeat_ms)
    rows = load_table(budget, configured_bus(scenario), warn=True)
    nodes = ", ".join(str(c.node_id) for c in configs)
    print(f"{scenario.machine.name}: drive node(s) {nodes} in {mode.name}, "
          f"{budget.cycle_us:.0f} µs cycle, {len(budget.pdos)} PDOs")
    print(format_load_table(rows))
    mine = configured_row(rows)
    print(f"configured {mine.configuration}: {'fits' if mine.fits else mine.verdict}")
    return EXIT_FITS if mine.fits else EXIT_DOES_NOT_FIT


def register(subparsers: Any, load_machine: Any) -> argparse.ArgumentParser:
    """Add ``busload`` to the ``cosim`` subcommands (``parser.add_subparsers()`` result);
    ``load_machine`` is the machine-file loader the command uses
    (:func:`cosim.machines.load_machine`: the CLI composes the layers).

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser; its ``func`` default is :func:`run_busload`.
    """
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "busload", help="bus load of a scenario on classic CAN and CAN FD",
        description="Print the cyclic bus load of the scenario's drives as brought up for "
        "MODE (PDOs, SYNC, heartbeats) on classic CAN 125 k..1 Mbit/s and CAN FD (500 k / 1 M "
        "arbitration, 2/5/8 Mbit/s data): load, worst-case cycle time and whether it fits, "
        "with a warning for each configuration that does not.",
        epilog="exit codes: 0 the configured bus.bitrate fits, 1 it does not, 2 bad scenario",
    )
    parser.add_argument("scenario", help="shipped scenario name (ballscrew) or a TOML file")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario value by dotted name, e.g. bus.bitrate=500000 "
                        "(repeatable)")
    parser.add_argument("--mode", choices=["CSP", "CSV", "CST"], default="CSV",
                        help="cyclic mode whose RPDO is counted (default CSV)")
    parser.set_defaults(func=run_busload, load_machine=load_machine)
    return parser
