"""``cosim drive-check``: what our CNC would do to a drive, from the drive's EDS alone, and
optionally what the live drive reports (read only).

``cosim drive-check --eds FILE [--node N] [--mode CSV|CSP|CST|IP] [--bus SPEC]``
``cosim drive-check --machine FILE [--axis I] [--set KEY=VALUE ...] [--eds FILE] ...``

Offline it prints the bring-up plan (:func:`cosim.cnc.bringup_plan.plan_bringup`) for that
EDS: what the CNC would write (object, value, why), read, map (the RPDO and TPDO layout),
skip (and what that means), and what is missing or refused. With ``--machine`` the
configuration is that of the machine file's axis ``--axis`` (its node-ID, EDS, feed,
encoder, gains, heartbeats and PDO mappings: what ``cosim cnc`` would bring up); without,
it is a real drive's with the ``[drive]`` and ``[cnc]`` defaults of a machine file
(``manufacturer_objects = false``).

With ``--bus`` it also reads the live drive: its identity 0x1018, the supported modes
0x6502, the mode 0x6060/0x6061, the statusword 0x6041 and every PDO's communication and
mapping parameters, compared with the EDS. It sends SDO uploads only: no SDO download, no
NMT command, nothing that changes the drive.

Exit codes: 0 the CNC can bring the drive up; 1 the live drive disagrees with what the CNC
needs (device type, mode, a fixed or kept mapping); 2 the CNC could not bring that drive up
(needed objects missing from the EDS), or bad usage; 4 the drive does not answer on the bus.
"""

from __future__ import annotations

import argparse
import configparser
import sys
from pathlib import Path
from typing import Any

from cosim.cnc.bringup import SdoSession
from cosim.cnc.bringup_plan import BringUpPlan, PdoLayout, mapping_text, mode_name, where
from cosim.cnc.bringup_plan import plan_bringup as _plan_bringup
from cosim.cnc.drive_config import DriveConfig, eds_pdos
from cosim.cnc.scenario_drives import drive_config_of
from cosim.errors import CommissioningError, ScenarioError
from cosim.exit_codes import EXIT_CHECK_FAILED, EXIT_OK, EXIT_RUNTIME, EXIT_USAGE
from cosim.scenario_sections import AxisSection, DriveSection, Scenario
from drivers.cia402 import MODE_NAMES, OperationMode, decode_statusword, modes_from_bits
from drivers.errors import DriversError, ProtocolError
from drivers.od import DataType, EdsError, ObjectDictionary, Value
from drivers.pdo import COB_ID_INVALID, COB_ID_MASK_11

#: Load travel per motor revolution the check assumes, m (it only scales 0x6065).
CHECK_FEED_M_PER_REV = 0.010
EXIT_HELP = ("exit codes: 0 the CNC can bring the drive up, 1 the live drive disagrees, "
             "2 the CNC could not bring it up (or bad usage), 4 no answer on the bus")


def check_config(eds: Path, node_id: int, mode: OperationMode) -> DriveConfig:
    """The configuration ``cosim cnc`` would bring a real drive up with: the ``[drive]`` and
    ``[cnc]`` defaults, ``manufacturer_objects = false``, the drive's EDS.

    Raises
    ------
    cosim.errors.ScenarioError
        For a node-ID outside 1..127 or an EDS that does not exist.
    """
    scenario = Scenario(axes=[AxisSection(node_id=node_id, eds=str(eds))],
                        drive=DriveSection(eds=str(eds), manufacturer_objects=False))
    return drive_config_of(scenario, mode, 0, feed_m_per_rev=CHECK_FEED_M_PER_REV,
                           check_plan=False)


def machine_config(machine: str, overrides: list[str], axis: int, mode: OperationMode, *,
                   eds: Path | None = None, node_id: int | None = None) -> DriveConfig:
    """The configuration ``cosim cnc`` would bring drive number ``axis`` of a machine file
    up with (optionally with another EDS or node-ID).

    Raises
    ------
    cosim.errors.ScenarioError
        For a machine file that does not load, an axis it does not have, or a bad override.
    """
    import dataclasses

    from cosim.cnc.scenario_drives import feed_constants_of
    from cosim.machines import load_machine

    scenario = load_machine(machine, overrides, check_fmu=False)
    if not 0 <= axis < len(scenario.axes):
        raise ScenarioError(f"--axis {axis}: the machine has drives 0..{len(scenario.axes) - 1}")
    if eds is not None or node_id is not None:
        axes = list(scenario.axes)
        ax = axes[axis]
        axes[axis] = dataclasses.replace(
            ax, eds=str(eds) if eds is not None else ax.eds,
            node_id=node_id if node_id is not None else ax.node_id)
        scenario = dataclasses.replace(scenario, axes=axes)
    return drive_config_of(scenario, mode, axis, feed_m_per_rev=feed_constants_of(scenario)[axis],
                           check_plan=False)


def _value_text(index: int, subindex: int, value: Value) -> str:
    """COB-IDs and mapping entries in hex, other values as they are."""
    if isinstance(value, float):
        return f"{value:g}"
    if not isinstance(value, int):  # a DCF's string or bytes
        return repr(value)
    comm = 0x1400 <= index < 0x1600 or 0x1800 <= index < 0x1A00
    mapping = 0x1600 <= index < 0x1800 or 0x1A00 <= index < 0x1C00
    if (comm and subindex == 1) or (mapping and subindex >= 1) or index == 0x1016:
        return f"0x{value:08X}"
    return str(value)


def _entries_text(od: ObjectDictionary, entries: tuple[tuple[int, int, int], ...]) -> str:
    parts = []
    for index, subindex, bits in entries:
        name = od.entry(index, subindex).name if (index, subindex) in od else "dummy"
        parts.append(f"0x{index:04X}:{subindex:02X}/{bits} {name}")
    return ", ".join(parts) or "empty"


def _layout_line(od: ObjectDictionary, p: PdoLayout) -> str:
    cob = f"0x{p.cob_id:03X}" if p.cob_id is not None else "-"
    note = f" ({p.note})" if p.note else ""
    entries = f": {_entries_text(od, p.entries)}" if p.entries else ""
    return f"  {p.name:<6} {cob:<6} {p.action}{note}{entries}"


def units_text(plan: BringUpPlan) -> list[str]:
    """What the CNC takes as the drive's units from its EDS (the factor group's defaults,
    with what the plan writes; the machine file's for what it lacks), one line each:
    ``position unit: 1/2048 rev from 0x6092 = 2048/1 (0x6091 absent: gear 1)``."""
    c, units = plan.config, plan.units
    if units is None:
        return []
    od = ObjectDictionary.from_eds(plan.eds_path, c.node_id)
    written = {(w.index, w.subindex): w.value for w in plan.writes}

    def value(index: int, subindex: int) -> str | None:
        key = (index, subindex)
        if key in written:
            return str(written[key])
        return str(od.get(*key)) if key in od else None

    counts = units.counts_per_rev
    if value(0x608F, 1) is not None and value(0x608F, 2) is not None:
        how = "written" if (0x608F, 1) in written else "EDS default"
        enc = f"0x608F = {value(0x608F, 1)}/{value(0x608F, 2)} ({how})"
    else:
        enc = f"0x608F absent: the machine file's {counts}"
    ppr = units.position_units_per_rev
    feed, gear = (value(0x6092, 1), value(0x6092, 2)), (value(0x6091, 1), value(0x6091, 2))
    if None not in feed:
        gear_text = ("0x6091 absent: gear 1" if None in gear
                     else f"0x6091 = {gear[0]}/{gear[1]}")
        same = ", one encoder increment" if ppr == counts else ""
        position = (f"position unit: 1/{ppr} rev from 0x6092 = {feed[0]}/{feed[1]} "
                    f"({gear_text}{same}); encoder {counts} inc/rev ({enc})")
    else:
        position = (f"position unit: one encoder increment, 1/{counts} rev (0x6092 absent; "
                    f"{enc})")
    um = units.m_per_position_unit * 1e6
    feed_mm = units.feed_m_per_rev * 1e3
    if (0x6076, 0) in written:
        torque_from = "written: the machine file's"
    elif (0x6076, 0) in od:
        torque_from = "0x6076 EDS default until read from the drive"
    else:
        torque_from = "0x6076 absent: the machine file's"
    return [
        "units (the EDS defaults with the writes; the bring-up reads the drive's own):",
        f"  {position}",
        f"  velocity unit: 1/{ppr} rev/s (position units/s); acceleration 1/{ppr} rev/s²",
        f"  at a feed of {feed_mm:g} mm/rev: {um:g} µm of travel per position unit",
        f"  torque unit: ‰ of {units.rated_torque_Nm:g} N m ({torque_from})",
    ]


def plan_text(plan: BringUpPlan, source: str = "the [drive] defaults") -> list[str]:
    """The lines ``cosim drive-check`` prints for ``plan`` (offline part); ``source`` says
    where the configuration comes from."""
    c = plan.config
    od = ObjectDictionary.from_eds(plan.eds_path, c.node_id)
    lines = [
        f"drive-check of {plan.eds_path} for node {c.node_id}, {c.mode.name}",
        (f"configuration: {source}, manufacturer_objects = "
         f"{str(c.manufacturer_objects).lower()}: {c.encoder_counts_per_rev} inc/rev, rated torque "
         f"{c.rated_torque_Nm:g} N m, cycle {c.cycle_us} µs, heartbeat {c.heartbeat_ms} ms, "
         f"CNC heartbeat watched for {c.heartbeat_consumer_ms} ms"),
        "",
        *units_text(plan),
        "",
        "writes (object = value: why):",
    ]
    for w in plan.writes:
        tag = "needed" if w.needed else "optional"
        lines.append(f"  {where(w.index, w.subindex):<9} = "
                     f"{_value_text(w.index, w.subindex, w.value):<11} {w.purpose} ({tag})")
    lines += ["", "reads:"]
    for r in plan.reads:
        tag = "needed" if r.needed else "optional"
        when = ", after the writes" if r.after_writes else ""
        expect = (f", must be {_value_text(r.index, r.subindex, r.expected)}"
                  if r.expected is not None else "")
        lines.append(f"  {where(r.index, r.subindex):<9} {r.purpose} ({tag}{when}{expect})")
    for kind, layouts in (("RPDO", plan.rpdos), ("TPDO", plan.tpdos)):
        lines += ["", f"{kind} layout ({len(layouts)} in the EDS):"]
        lines += [_layout_line(od, p) for p in layouts] or ["  none"]
        if kind == "RPDO" and plan.rpdo_values:
            values = ", ".join(
                f"{where(i, s)} = " + (mode_name(int(v)) if (i, s) == (0x6060, 0) else repr(v))
                for (i, s), v in plan.rpdo_values.items())
            lines.append(f"  objects the CNC does not drive are sent with the drive's value, "
                         f"read at bring-up (before: {values})")
    lines += ["", "skipped:"]
    lines += [f"  {text}" for text in plan.skipped] or ["  nothing"]
    lines += ["", "missing / refused:"]
    lines += [f"  {text}" for text in plan.refused] or ["  nothing"]
    lines.append("")
    if plan.ok:
        lines.append(f"result: the CNC can bring this drive up in {c.mode.name}")
    else:
        lines.append(f"result: the CNC cannot bring this drive up in {c.mode.name}: "
                     f"{len(plan.refused)} needed object(s) missing or refused "
                     f"(exit code {EXIT_USAGE})")
    return lines


class _LiveReader:
    """SDO uploads of the live check; an abort is a line, not an error."""

    def __init__(self, sdo: SdoSession, lines: list[str]) -> None:
        self.sdo = sdo
        self.lines = lines

    def read(self, index: int, subindex: int, label: str,
             data_type: DataType | None = None) -> Value | None:
        if data_type is None and (index, subindex) not in self.sdo.types:
            return None
        try:
            return self.sdo.read(index, subindex, data_type=data_type)
        except CommissioningError as err:
            code = getattr(err, "abort_code", None)
            if code is None:
                raise
            self.lines.append(f"  {where(index, subindex):<9} {label}: SDO abort 0x{code:08X}")
            return None


def live_check(bus: Any, plan: BringUpPlan, *, timeout_s: float = 1.0
               ) -> tuple[list[str], list[str]]:
    """Read the live drive (SDO uploads only) and compare it with what the CNC needs.

    Parameters
    ----------
    bus : can.BusABC
        The bus the drive is on.
    plan : BringUpPlan
        The plan of its EDS.
    timeout_s : float
        SDO response timeout, s.

    Returns
    -------
    lines, problems : list of str
        What was read, and where the drive disagrees with the CNC's needs.

    Raises
    ------
    cosim.errors.CommissioningError
        If the drive does not answer (no SDO answer within ``timeout_s``) or the bus fails.
    """
    c = plan.config
    od = ObjectDictionary.from_eds(plan.eds_path, c.node_id)
    lines: list[str] = []
    problems: list[str] = []
    with SdoSession(bus, c.node_id, eds_path=c.eds_path, timeout_s=timeout_s) as sdo:
        r = _LiveReader(sdo, lines)
        device = r.read(0x1000, 0, "device type",
                        None if (0x1000, 0) in od else DataType.UNSIGNED32)
        if isinstance(device, int):
            profile = device & 0xFFFF
            lines.append(f"  0x1000    device type = 0x{device:08X} (profile {profile})")
            if profile != 402:
                problems.append(f"0x1000 device type 0x{device:08X} is not a CiA 402 device")
        for sub, name in ((1, "vendor-ID"), (2, "product code"), (3, "revision number"),
                          (4, "serial number")):
            value = r.read(0x1018, sub, name)
            if isinstance(value, int):
                lines.append(f"  0x1018:{sub:02X} {name} = 0x{value:08X}")
        bits = r.read(0x6502, 0, "supported drive modes")
        if isinstance(bits, int):
            modes = modes_from_bits(bits)
            names = ", ".join(m.name for m in modes) or "none"
            lines.append(f"  0x6502    supported drive modes = 0x{bits:08X}: {names}")
            if c.mode not in modes:
                problems.append(f"0x6502: the drive does not support {c.mode.name} ({names})")
        for index, name in ((0x6060, "modes of operation"),
                            (0x6061, "modes of operation display")):
            value = r.read(index, 0, name)
            if isinstance(value, int):
                lines.append(f"  0x{index:04X}    {name} = {value} ({mode_name(value)})")
        status = r.read(0x6041, 0, "statusword")
        if isinstance(status, int):
            try:
                state = decode_statusword(status).name
            except ProtocolError:
                state = "no CiA 402 state"
            lines.append(f"  0x6041    statusword = 0x{status:04X}: {state}")
        used = {(p.kind, p.number): p for p in (*plan.rpdos, *plan.tpdos)}
        for rx in (True, False):
            for pdo in eds_pdos(od, rx=rx):
                cob = r.read(pdo.comm_index, 1, f"{pdo.name} COB-ID")
                kind = r.read(pdo.comm_index, 2, f"{pdo.name} transmission type")
                count = r.read(pdo.map_index, 0, f"{pdo.name} mapping count")
                entries: list[tuple[int, int, int]] = []
                for sub in range(1, int(count) + 1 if isinstance(count, int) else 1):
                    raw = r.read(pdo.map_index, sub, f"{pdo.name} mapping entry {sub}")
                    if isinstance(raw, int):
                        entries.append(((raw >> 16) & 0xFFFF, (raw >> 8) & 0xFF, raw & 0xFF))
                state = ("-" if not isinstance(cob, int) else
                         f"0x{cob & COB_ID_MASK_11:03X} "
                         f"{'disabled' if cob & COB_ID_INVALID else 'enabled'}")
                same = ("" if tuple(entries) == pdo.mapping
                        else f" (the EDS default: {mapping_text(pdo.mapping)})")
                kind_text = str(kind) if isinstance(kind, int) else "-"
                lines.append(f"  {pdo.name:<6} {state}, transmission type {kind_text}: "
                             f"{_entries_text(od, tuple(entries))}{same}")
                layout = used.get((pdo.kind, pdo.number))
                if (layout is not None and layout.action in ("fixed", "kept")
                        and tuple(entries) != layout.entries):
                    problems.append(
                        f"{pdo.name}: the drive maps {mapping_text(tuple(entries))}, the CNC "
                        f"decodes it as {mapping_text(layout.entries)} (its EDS default)")
    return lines, problems


def run(args: argparse.Namespace) -> int:
    """Run ``cosim drive-check`` (see the module docstring); returns the exit code."""
    from cosim.scenario_build import refuse_network_bus

    eds = Path(args.eds) if args.eds else None
    mode = MODE_NAMES[args.mode]
    try:
        if args.bus is not None:  # before anything is printed or opened
            refuse_network_bus(args.bus, "--bus", allowed=args.allow_network_bus,
                               how_to_allow="--allow-network-bus")
        if args.machine:
            config = machine_config(args.machine, args.set, args.axis, mode, eds=eds,
                                    node_id=args.node)
        elif eds is None:
            print("cosim drive-check: give --eds FILE, or --machine FILE", file=sys.stderr)
            return EXIT_USAGE
        else:
            config = check_config(eds, 1 if args.node is None else args.node, mode)
        eds = config.eds_path
        plan = _plan_bringup(config)
    except ScenarioError as err:
        print(f"cosim drive-check: {err}", file=sys.stderr)
        return EXIT_USAGE
    except (EdsError, configparser.Error) as err:
        print(f"cosim drive-check: {eds}: {err}", file=sys.stderr)
        return EXIT_USAGE
    source = (f"drive {args.axis} of {args.machine}" if args.machine
              else "the [drive] defaults")
    for line in plan_text(plan, source):
        print(line)
    if args.bus is None:
        return EXIT_OK if plan.ok else EXIT_USAGE
    from drivers.bus import open_bus

    try:
        bus = open_bus(args.bus)
    except DriversError as err:
        print(f"cosim drive-check: {err}", file=sys.stderr)
        return EXIT_USAGE
    print()
    print(f"the drive on {args.bus}, node {config.node_id} (read only: SDO uploads):")
    try:
        lines, problems = live_check(bus, plan, timeout_s=args.timeout)
    except CommissioningError as err:
        print(f"cosim drive-check: {err}", file=sys.stderr)
        return EXIT_RUNTIME
    finally:
        bus.shutdown()
    for line in lines:
        print(line)
    print()
    if problems:
        print(f"live check: {len(problems)} problem(s):")
        for text in problems:
            print(f"  {text}")
    else:
        print("live check: the drive agrees with its EDS where the CNC relies on it")
    if not plan.ok:
        return EXIT_USAGE
    return EXIT_CHECK_FAILED if problems else EXIT_OK


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``drive-check`` to the ``cosim`` subcommands (``parser.add_subparsers()`` result).

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser; its ``func`` default is :func:`run`.
    """
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "drive-check", help="what the CNC would write, read, map and skip on a drive, from "
        "its EDS (and, with --bus, what the live drive reports, read only)",
        description="Print the CNC's bring-up plan for a drive's EDS or DCF: the SDO writes "
        "(object, value, why), the reads, the RPDO/TPDO layout, what is skipped and what is "
        "missing. With --bus, also read the live drive's identity, modes, state and PDO "
        "mappings by SDO upload; nothing is written.",
        epilog=EXIT_HELP,
    )
    parser.add_argument("--eds", metavar="FILE", help="the drive's EDS or DCF (with --machine: "
                        "instead of the axis's)")
    parser.add_argument("--machine", metavar="FILE", help="a machine file (or a shipped "
                        "machine's name): check its drive --axis as cosim cnc configures it")
    parser.add_argument("--axis", type=int, default=0, metavar="I",
                        help="with --machine: the drive's index in [[axes]] (default 0)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="with --machine: override a machine-file value (repeatable)")
    parser.add_argument("--node", type=int, default=None,
                        help="the drive's node-ID (default 1, or the machine file's)")
    parser.add_argument("--mode", choices=list(MODE_NAMES), default="CSV",
                        help="the mode the CNC would run: CSV, CSP, CST or IP (interpolated "
                        "position) (default CSV)")
    parser.add_argument("--bus", metavar="SPEC", help="also read the live drive on this bus, "
                        "e.g. socketcan:can0, pcan:PCAN_USBBUS1")
    parser.add_argument("--allow-network-bus", action="store_true",
                        help="allow a --bus whose frames leave this machine (udp_multicast, "
                        "socketcand, a serial URL to another host)")
    parser.add_argument("--timeout", type=float, default=1.0, metavar="SECONDS",
                        help="SDO response timeout, s (default 1)")
    parser.set_defaults(func=run)
    return parser


__all__ = ["CHECK_FEED_M_PER_REV", "check_config", "live_check", "machine_config",
           "plan_text", "register", "run", "units_text"]
