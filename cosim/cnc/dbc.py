"""A DBC of the bus traffic, generated from the effective PDO mapping (:func:`build_database`).

Every PDO of each :class:`~cosim.cnc.drive_config.DriveConfig` becomes a message named by
its real PDO number (``rpdo_numbers`` / ``tpdo_numbers``: ``RPDO3_node1`` when the CNC sends
RPDO3) at the CAN-ID the CNC gives it (``rpdo_cob_ids`` / ``tpdo_cob_ids``: the predefined
connection set, CiA 301 §7.3.5, or the EDS's own) with one signal per mapped object, packed back to back little endian
exactly as :mod:`drivers.pdo` packs it: the start bit is the sum of the lengths before it, the
length is the mapping's, the signedness follows the object's EDS data type (INTEGERn signed,
UNSIGNEDn unsigned, REAL32/64 float) and the signal name is the EDS ParameterName made an
identifier (``Position_actual_value``). Where the drive configuration knows the scaling, the
signal's factor turns drive units into SI units, the same arithmetic as the CNC's
:class:`~cosim.cnc.cyclic.CyclicAxis`, with the drive's
:class:`~drivers.unit_scaling.DriveUnits` (given, e.g. a bring-up's
:attr:`~cosim.cnc.bringup.BringUpReport.units`; offline the best knowledge: the EDS defaults
of the factor group with the values the CNC writes, :attr:`BringUpPlan.units
<cosim.cnc.bringup_plan.BringUpPlan.units>`, the machine file's for what the EDS lacks):

==========================================  ====================================  ======
objects                                      factor                                unit
==========================================  ====================================  ======
0x6064, 0x607A, 0x60C1, 0x60F4, 0x6062      m per position unit (0x608F, 0x6092)  m
0x606C, 0x60FF, 0x60B1 (velocity)            m per position unit                   m/s
0x6077, 0x6071, 0x60B2, 0x6074 (torque)      0x6076 rated torque / 1000            N m
0x60E4.n (additional position, the scale)    scale resolution (0x2200.1)           m
==========================================  ====================================  ======

The RPDO of every mode of the run is a message of its own (each at its own COB-ID, see
:mod:`cosim.cnc.drive_config`), so one DBC decodes a run that switches modes.

The bus's other fixed-layout frames are added too: NMT (0x000), SYNC (0x080, no counter),
per drive EMCY (0x080 + node, CiA 301 §7.2.7), heartbeat (0x700 + node, with the NMT state
as choices), SDO request/response (0x600/0x580 + node, CiA 301 §7.2.4.3: multiplexed by the
command specifier, bits 5..7 of the first byte, into initiate and abort frames with index,
sub-index and data or abort code, segments with their toggle bit and 7 data bytes, and
block transfer frames as raw bytes), and the CNC's heartbeat.
"""

from __future__ import annotations

import re
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import cantools
from cantools.database.can import Database, Message, Node, Signal
from cantools.database.conversion import BaseConversion

from cosim.cnc.bringup_plan import plan_bringup
from cosim.cnc.drive_config import DriveConfig, Mapping
from cosim.cnc.scenario_drives import drive_config_of, feed_constants_of
from cosim.errors import ScenarioError
from drivers.cia402 import OperationMode
from drivers.od import DataType, ObjectDictionary, OdAccessError
from drivers.unit_scaling import DriveUnits

if TYPE_CHECKING:
    from cosim.scenario import Scenario

NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_BASE = 0x080
SDO_TX_BASE = 0x580  # drive -> CNC (server -> client)
SDO_RX_BASE = 0x600  # CNC -> drive
HEARTBEAT_BASE = 0x700
#: Name of the CNC node in the DBC (the NMT master, SYNC producer, SDO client).
CNC_NODE = "CNC"

#: Objects in position units (increments of the motor encoder, CiA 402 0x608F).
POSITION_OBJECTS = frozenset({0x6062, 0x6064, 0x607A, 0x60C1, 0x60F4})
#: Objects in velocity units (increments per second).
VELOCITY_OBJECTS = frozenset({0x606C, 0x60FF, 0x60B1})
#: Objects in ‰ of the rated torque 0x6076.
TORQUE_OBJECTS = frozenset({0x6071, 0x6074, 0x6077, 0x60B2})
#: Additional position actual value (CiA 402 0x60E4.n): the linear scale.
SCALE_OBJECT = 0x60E4

_SIGNED = frozenset({DataType.INTEGER8, DataType.INTEGER16, DataType.INTEGER32,
                     DataType.INTEGER64})
_FLOAT = frozenset({DataType.REAL32, DataType.REAL64})
#: NMT states of the heartbeat byte (CiA 301 table 57).
_NMT_STATES = {0: "boot_up", 4: "stopped", 5: "operational", 127: "pre_operational"}
#: NMT command specifiers (CiA 301 §7.2.8.3.1).
_NMT_COMMANDS = {1: "start", 2: "stop", 128: "enter_pre_operational", 129: "reset_node",
                 130: "reset_communication"}


def drive_node(node_id: int) -> str:
    """DBC node name of the drive with ``node_id``."""
    return f"Drive{node_id}"


def identifier(text: str) -> str:
    """``text`` as a DBC identifier: runs of other characters become ``_``.

    Raises
    ------
    cosim.errors.ScenarioError
        If nothing of ``text`` is left.
    """
    name = re.sub(r"[^A-Za-z0-9_]+", "_", text).strip("_")
    if not name:
        raise ScenarioError(f"name {text!r} gives an empty DBC identifier")
    return name if not name[0].isdigit() else f"_{name}"


def offline_units(config: DriveConfig) -> DriveUnits:
    """The drive's units as far as its EDS and the machine file tell (nothing is read from
    a drive): :attr:`cosim.cnc.bringup_plan.BringUpPlan.units`, else ``config.units``."""
    units = plan_bringup(config).units
    return config.units if units is None else units


def signal_scaling(config: DriveConfig, index: int, subindex: int,
                   units: DriveUnits | None = None) -> tuple[float, str]:
    """(factor, unit) from drive units to SI of object ``index:subindex`` (module table);
    (1.0, "") where the drive configuration knows no scaling.

    Parameters
    ----------
    config : DriveConfig
        The drive.
    index, subindex : int
        The object.
    units : DriveUnits, optional
        The drive's units; default ``config.units`` (the machine file's: encoder increments).
    """
    u = config.units if units is None else units
    if index in POSITION_OBJECTS:
        return u.m_per_position_unit, "m"
    if index in VELOCITY_OBJECTS:
        return u.m_per_position_unit, "m/s"
    if index in TORQUE_OBJECTS:
        # ‰ of 0x6076: 1 ‰ = rated_torque_Nm / 1000 N m
        return u.rated_torque_Nm / 1000.0, "N m"
    if index == SCALE_OBJECT and subindex >= 1:
        return u.scale_resolution_m, "m"
    return 1.0, ""


def pdo_signals(config: DriveConfig, mapping: Mapping, od: ObjectDictionary,
                units: DriveUnits | None = None) -> list[Signal]:
    """One signal per mapped object of ``mapping``, back to back from bit 0 (CiA 301 §7.2.2),
    scaled with ``units`` (default ``config.units``).

    Raises
    ------
    cosim.errors.ScenarioError
        If an object is not in the drive's EDS.
    """
    signals: list[Signal] = []
    start = 0
    used: set[str] = set()
    for index, subindex, bits in mapping:
        try:
            entry = od.entry(index, subindex)
        except OdAccessError as err:
            raise ScenarioError(f"node {config.node_id}: {err.message}") from err
        name = identifier(entry.name)
        while name in used:  # the same object mapped twice keeps both, distinguishable
            name += "_"
        used.add(name)
        factor, unit = signal_scaling(config, index, subindex, units)
        signals.append(Signal(
            name=name,
            start=start,
            length=bits,
            byte_order="little_endian",
            is_signed=entry.data_type in _SIGNED,
            conversion=BaseConversion.factory(
                scale=factor, offset=0, is_float=entry.data_type in _FLOAT
            ),
            unit=unit or None,
            comment=f"0x{index:04X}:{subindex:02X} {entry.name} ({entry.data_type.name})",
        ))
        start += bits
    return signals


def _cycle_ms(config: DriveConfig) -> int | None:
    return config.cycle_us // 1000 if config.cycle_us % 1000 == 0 else None


def _drive_messages(config: DriveConfig, units: DriveUnits | None = None) -> list[Message]:
    node = config.node_id
    drive = drive_node(node)
    od = ObjectDictionary.from_eds(config.eds_path, node)
    cycle = _cycle_ms(config)
    if units is None:
        units = offline_units(config)
    messages: list[Message] = []
    for n, cob_id, mapping, served in zip(config.rpdo_numbers, config.rpdo_cob_ids,
                                          config.rpdos, config.rpdo_modes, strict=True):
        what = (f"{'/'.join(m.name for m in served)} setpoints (sent in "
                f"{' and '.join(m.name for m in served)})" if served
                else "not sent by the CNC (it carries no mode's target)")
        messages.append(Message(
            frame_id=cob_id, name=f"RPDO{n}_node{node}",
            length=sum(e[2] for e in mapping) // 8,
            signals=pdo_signals(config, mapping, od, units),
            senders=[CNC_NODE], cycle_time=cycle, comment=what,
        ))
    for n, cob_id, mapping in zip(config.tpdo_numbers, config.tpdo_cob_ids, config.tpdos,
                                  strict=True):
        messages.append(Message(
            frame_id=cob_id, name=f"TPDO{n}_node{node}",
            length=sum(e[2] for e in mapping) // 8,
            signals=pdo_signals(config, mapping, od, units),
            senders=[drive], cycle_time=cycle, comment="actual values (synchronous)",
        ))
    messages.append(Message(
        frame_id=EMCY_BASE + node, name=f"EMCY_node{node}", length=8, senders=[drive],
        signals=[
            Signal("Error_code", 0, 16, comment="CiA 301 / CiA 402 error code (0x603F)"),
            Signal("Error_register", 16, 8, comment="0x1001"),
            Signal("Manufacturer_error", 24, 40),
        ],
        comment="CiA 301 7.2.7 emergency object",
    ))
    messages.append(_heartbeat(node, f"Heartbeat_node{node}", drive, config.heartbeat_ms))
    messages.append(Message(
        frame_id=SDO_RX_BASE + node, name=f"SDO_request_node{node}", length=8,
        signals=_sdo_signals(request=True), senders=[CNC_NODE],
        comment="CiA 301 7.2.4 SDO client -> server (ccs in bits 5..7 of byte 0)",
    ))
    messages.append(Message(
        frame_id=SDO_TX_BASE + node, name=f"SDO_response_node{node}", length=8,
        signals=_sdo_signals(request=False), senders=[drive],
        comment="CiA 301 7.2.4 SDO server -> client (scs in bits 5..7 of byte 0)",
    ))
    return messages


#: CiA 301 §7.2.4.3 command specifiers of an SDO request (ccs) and response (scs).
SDO_REQUEST_SPECIFIERS = {0: "download_segment", 1: "initiate_download",
                          2: "initiate_upload", 3: "upload_segment", 4: "abort",
                          5: "block_upload", 6: "block_download", 7: "reserved"}
SDO_RESPONSE_SPECIFIERS = {0: "upload_segment", 1: "download_segment",
                           2: "initiate_upload", 3: "initiate_download", 4: "abort",
                           5: "block_download", 6: "block_upload", 7: "reserved"}


def _sdo_signals(*, request: bool) -> list[Signal]:
    """The SDO frame multiplexed by its command specifier (module docstring)."""
    mux = "Command_specifier"
    initiate = [1, 2] if request else [2, 3]
    segment = [0, 3] if request else [0, 1]
    specifiers = SDO_REQUEST_SPECIFIERS if request else SDO_RESPONSE_SPECIFIERS

    def muxed(name: str, start: int, length: int, ids: list[int], comment: str) -> Signal:
        return Signal(name, start, length, multiplexer_ids=ids, multiplexer_signal=mux,
                      comment=comment)

    return [
        Signal(mux, 5, 3, is_multiplexer=True, conversion=BaseConversion.factory(
            scale=1, offset=0, choices=OrderedDict(specifiers))),
        muxed("Size_indicated", 0, 1, initiate, "s: the data size is indicated"),
        muxed("Expedited", 1, 1, initiate, "e: the data is in this frame"),
        muxed("Unused_bytes", 2, 2, initiate, "n: bytes of Data that carry nothing"),
        muxed("Index", 8, 16, [*initiate, 4], "object index"),
        muxed("Subindex", 24, 8, [*initiate, 4], "object sub-index"),
        muxed("Data", 32, 32, initiate, "expedited data, or the size of a segmented "
              "transfer"),
        muxed("Abort_code", 32, 32, [4], "SDO abort code (CiA 301 table 22)"),
        muxed("Last_segment", 0, 1, segment, "c: no more segments"),
        muxed("Segment_unused_bytes", 1, 3, segment, "n: bytes of Segment_data that carry "
              "nothing"),
        muxed("Toggle", 4, 1, segment, "t: alternates from segment to segment"),
        muxed("Segment_data", 8, 56, segment, "7 data bytes of a segment, little endian"),
        muxed("Block_payload", 8, 56, [5, 6, 7], "block transfer frame, raw"),
    ]


def _heartbeat(node_id: int, name: str, sender: str, period_ms: int) -> Message:
    return Message(
        frame_id=HEARTBEAT_BASE + node_id, name=name, length=1,
        senders=[sender], cycle_time=period_ms or None,
        signals=[Signal("NMT_state", 0, 8, conversion=BaseConversion.factory(
            scale=1, offset=0, choices=OrderedDict(_NMT_STATES)))],
    )


def build_database(configs: Sequence[DriveConfig],
                   units: Sequence[DriveUnits | None] | None = None) -> Database:
    """The DBC database of the drives ``configs`` and their CNC (module docstring).

    Parameters
    ----------
    configs : sequence of DriveConfig
        The drives as brought up, with distinct node IDs; their CNC heartbeat node-IDs are
        taken once each.
    units : sequence of DriveUnits or None, optional
        Each drive's units (e.g. read at bring-up); None (or a None entry): the offline
        knowledge, :func:`offline_units`.

    Returns
    -------
    cantools.database.can.Database

    Raises
    ------
    cosim.errors.ScenarioError
        If ``configs`` is empty, a node ID is used twice, or two frames would share a CAN-ID
        (e.g. a CNC heartbeat node-ID equal to another drive's node ID), or ``units`` is
        not one per drive.
    """
    if not configs:
        raise ScenarioError("build_database needs at least one DriveConfig")
    given = list(units) if units is not None else [None] * len(configs)
    if len(given) != len(configs):
        raise ScenarioError(f"build_database: {len(given)} units for {len(configs)} drives")
    node_ids = [c.node_id for c in configs]
    for node_id in node_ids:
        if node_ids.count(node_id) > 1:
            raise ScenarioError(f"node_id={node_id} is given {node_ids.count(node_id)} times; "
                                "each drive needs its own node ID")
    cycle = _cycle_ms(configs[0])
    messages = [
        Message(frame_id=NMT_COB_ID, name="NMT", length=2, senders=[CNC_NODE], signals=[
            Signal("Command_specifier", 0, 8, conversion=BaseConversion.factory(
                scale=1, offset=0, choices=OrderedDict(_NMT_COMMANDS))),
            Signal("Node_ID", 8, 8, comment="0 = all nodes"),
        ]),
        Message(frame_id=SYNC_COB_ID, name="SYNC", length=0, signals=[], senders=[CNC_NODE],
                cycle_time=cycle, comment="CiA 301 SYNC without counter (0x1019 = 0)"),
    ]
    nodes = [Node(CNC_NODE, comment="CNC: NMT master, SYNC producer, SDO client")]
    cnc_ids: set[int] = set()
    for config, drive_units in zip(configs, given, strict=True):
        messages += _drive_messages(config, drive_units)
        modes = ", ".join(m.name for m in config.run_modes) or config.mode.name
        nodes.append(Node(drive_node(config.node_id), comment=f"CiA 402 drive, node "
                          f"{config.node_id}, {modes}"))
        cnc_ids.add(config.cnc_node_id)
    for cnc_id in sorted(cnc_ids):
        messages.append(_heartbeat(cnc_id, f"Heartbeat_CNC_node{cnc_id}", CNC_NODE, 0))
    seen: dict[int, str] = {}
    for msg in messages:
        if msg.frame_id in seen:
            raise ScenarioError(
                f"CAN-ID 0x{msg.frame_id:03X} of {msg.name} is already used by "
                f"{seen[msg.frame_id]}"
            )
        seen[msg.frame_id] = msg.name
    return Database(messages=messages, nodes=nodes)


def write_dbc(path: Path | str, configs: Sequence[DriveConfig],
              units: Sequence[DriveUnits | None] | None = None) -> Path:
    """Write the DBC of ``configs`` (:func:`build_database`, with ``units``) to ``path``.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    cosim.errors.ScenarioError
        As :func:`build_database`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cantools.database.dump_file(build_database(configs, units), str(path),
                                database_format="dbc")
    return path


def scenario_drive_configs(
    scenario: Scenario, mode: OperationMode = OperationMode.CSV,
    modes: Sequence[OperationMode] = (),
) -> list[DriveConfig]:
    """The DriveConfig of each of the machine's drives, as the CNC brings them up for
    ``mode`` with an RPDO for each of ``modes`` too (the modes a run switches to; the
    effective mapping, node IDs and scaling of that run; nothing is simulated).
    ``scenario`` is the machine as it runs (:func:`cosim.machines.load_machine`).

    Raises
    ------
    cosim.errors.ScenarioError
        If a mode is not CSP, CSV, CST or interpolated position, or the scenario does not
        give a feed constant.
    """
    feeds = feed_constants_of(scenario)
    return [drive_config_of(scenario, mode, i, feed_m_per_rev=feed, modes=tuple(modes))
            for i, feed in enumerate(feeds)]
