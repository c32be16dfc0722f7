"""Recorded CAN traces for replay: reading them, and splitting them into the controller's
and the drives' side (CiA 301 predefined connection set), segment by segment."""

from __future__ import annotations

import dataclasses
import enum
import re
import struct
from collections.abc import Collection, Sequence
from pathlib import Path

import can

from cosim.cnc.cyclic import SYNC_COB_ID
from cosim.errors import CosimError
from drivers.emcy import EMCY_BASE
from drivers.nmt import HEARTBEAT_BASE, NMT_COB_ID
from drivers.sdo import SDO_RX_BASE, SDO_TX_BASE

#: CiA 301 predefined connection set, function codes (COB-ID bits 7..10). NMT 0x000, SYNC
#: 0x080, EMCY 0x080 + node, SDO 0x580/0x600 + node and heartbeat 0x700 + node are the
#: protocol modules' own constants (imported above).
TIME_COB_ID = 0x100
TPDO_BASES = (0x180, 0x280, 0x380, 0x480)
RPDO_BASES = (0x200, 0x300, 0x400, 0x500)
_FUNCTION_MASK = 0x780
_NODE_MASK = 0x07F

#: How many mismatches ``replay.json`` lists in full (all are counted).
MISMATCHES_LISTED = 20


def default_cnc_node_id() -> int:
    """The CNC heartbeat node-ID of :class:`cosim.cnc.drive_config.DriveConfig` (0x7F)."""
    from cosim.cnc.drive_config import DriveConfig

    (field,) = [f for f in dataclasses.fields(DriveConfig) if f.name == "cnc_node_id"]
    return int(field.default)  # type: ignore[arg-type]


class ReplayError(CosimError, ValueError):
    """Bad replay usage (missing bus, wrong arguments, unreplayable scenario); exit code 2."""


class TraceFileError(ReplayError):
    """A trace file cannot be read: missing, truncated or malformed; names file and line."""


class Side(enum.Enum):
    """Which side of the bus sent a frame."""

    CONTROLLER = "controller"
    DRIVE = "drive"
    UNATTRIBUTED = "unattributed"


# ---------------------------------------------------------------------------------- frames


@dataclasses.dataclass(frozen=True)
class TraceFrame:
    """One frame of a trace (or one received during a replay).

    Attributes
    ----------
    cob_id : int
        CAN identifier.
    data : bytes
        Payload.
    dlc : int
        Data length code.
    timestamp_s : float
        Recorded timestamp, s (simulation time in a lockstep trace); never compared.
    is_extended, is_remote, is_error : bool
        Frame type.
    index : int
        0-based position in the trace (-1 for a received frame).
    line : int or None
        1-based line of a text trace (.log), for messages.
    """

    cob_id: int
    data: bytes
    dlc: int
    timestamp_s: float = 0.0
    is_extended: bool = False
    is_remote: bool = False
    is_error: bool = False
    index: int = -1
    line: int | None = None

    @property
    def key(self) -> tuple[int, bool, bool, bool, int, bytes]:
        """What "identical" compares: COB-ID, frame type, DLC and data (no timestamp)."""
        return (self.cob_id, self.is_extended, self.is_remote, self.is_error, self.dlc,
                self.data)

    @classmethod
    def from_message(cls, msg: can.Message, index: int = -1, line: int | None = None
                     ) -> TraceFrame:
        """Copy the compared fields of a python-can message."""
        return cls(cob_id=msg.arbitration_id, data=bytes(msg.data or b""), dlc=msg.dlc,
                   timestamp_s=float(msg.timestamp), is_extended=msg.is_extended_id,
                   is_remote=msg.is_remote_frame, is_error=msg.is_error_frame, index=index,
                   line=line)

    def message(self, timestamp_s: float = 0.0) -> can.Message:
        """A python-can message with this frame's content, stamped ``timestamp_s``."""
        return can.Message(arbitration_id=self.cob_id, data=self.data, dlc=self.dlc,
                           is_extended_id=self.is_extended, is_remote_frame=self.is_remote,
                           is_error_frame=self.is_error, timestamp=timestamp_s)

    def text(self) -> str:
        """candump-style ``181#5002000000000000``."""
        if self.is_remote:
            return f"{self.cob_id:03X}#R{self.dlc}"
        width = 8 if self.is_extended else 3
        return f"{self.cob_id:0{width}X}#{self.data.hex().upper()}"

    def where(self) -> str:
        """Position in the trace, for messages."""
        return f"line {self.line}" if self.line is not None else f"frame {self.index + 1}"


# candump -L as python-can's CanutilsLogWriter writes it: "(ts) channel ID#DATA [R|T]".
_LOG_LINE = re.compile(
    r"^\((?P<ts>-?\d+(?:\.\d+)?)\)\s+(?P<channel>\S+)\s+"
    r"(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(?P<data>#[0-9A-Fa-f](?:[0-9A-Fa-f]{2})*|"
    r"[Rr]\d*|(?:[0-9A-Fa-f]{2})*)(?:\s+[RrTt])?$"
)
_CAN_ERR_FLAG = 0x20000000  # SocketCAN error frame flag in an extended ID


def _read_candump(path: Path) -> list[TraceFrame]:
    """Strict reader of a candump ``.log``: every line must parse, the last must be
    terminated (a writer killed mid-line leaves a truncated one)."""
    text = path.read_text(encoding="ascii", errors="replace")
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    elif lines:
        raise TraceFileError(
            f"{path}: line {len(lines)} is truncated (no end of line): {lines[-1]!r}"
        )
    frames: list[TraceFrame] = []
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        m = _LOG_LINE.match(line)
        if m is None:
            raise TraceFileError(f"{path}: line {number} is not a candump frame: {raw!r}")
        can_id = int(m["id"], 16)
        data_text = m["data"]
        extended = len(m["id"]) == 8
        remote = data_text[:1] in ("R", "r")
        if data_text.startswith("#"):  # "ID##<flags><data>": CAN FD
            raise TraceFileError(
                f"{path}: line {number} is a CAN FD frame ({raw!r}); replay covers classic CAN"
            )
        if remote:
            dlc, data = (int(data_text[1:]) if len(data_text) > 1 else 0), b""
        else:
            data = bytes.fromhex(data_text)
            dlc = len(data)
        if dlc > 8:
            raise TraceFileError(f"{path}: line {number} has {dlc} data bytes (> 8): {raw!r}")
        if not extended and can_id > 0x7FF:
            raise TraceFileError(f"{path}: line {number}: 11-bit ID 0x{can_id:X} > 0x7FF")
        error = extended and bool(can_id & _CAN_ERR_FLAG)
        frames.append(TraceFrame(cob_id=can_id & 0x1FFFFFFF, data=data, dlc=dlc,
                                 timestamp_s=float(m["ts"]), is_extended=extended,
                                 is_remote=remote, is_error=error, index=len(frames),
                                 line=number))
    return frames


def read_trace(path: Path | str) -> list[TraceFrame]:
    """Read every frame of a trace file.

    ``.log`` (candump) is read strictly line by line; other formats (``.asc``, ``.blf``,
    ``.csv``, ``.trc``) through python-can's :class:`can.LogReader`.

    Parameters
    ----------
    path : Path or str
        The trace.

    Returns
    -------
    list of TraceFrame
        In recorded order.

    Raises
    ------
    TraceFileError
        If the file is missing, empty, truncated or malformed (naming file and line or frame).
    """
    path = Path(path)
    if not path.is_file():
        raise TraceFileError(f"trace file {path} does not exist")
    if path.suffix.lower() == ".log":
        frames = _read_candump(path)
    else:
        frames = []
        try:
            for msg in can.LogReader(str(path)):
                frames.append(TraceFrame.from_message(msg, index=len(frames)))
        except (ValueError, struct.error, EOFError, OSError, IndexError, KeyError) as err:
            raise TraceFileError(
                f"{path}: cannot read frame {len(frames) + 1} ({type(err).__name__}: {err})"
            ) from err
        for f in frames:
            if f.dlc > 8 or len(f.data) > 8:
                raise TraceFileError(
                    f"{path}: frame {f.index + 1} has {len(f.data)} data bytes (> 8)")
    if not frames:
        raise TraceFileError(f"trace file {path} holds no frame")
    return frames


# ---------------------------------------------------------------------------------- sides


def frame_side(
    frame: TraceFrame, cnc_node_id: int, drive_nodes: Collection[int] | None = None
) -> Side:
    """Which side sent ``frame``, by COB-ID (CiA 301 predefined connection set).

    Parameters
    ----------
    frame : TraceFrame
        The frame.
    cnc_node_id : int
        Node-ID of the controller's own heartbeat (0x700 + it is the controller's).
    drive_nodes : collection of int, optional
        The drives' node-IDs; a per-node frame of another node is unattributed. None: any
        node 1..127.

    Returns
    -------
    Side
        UNATTRIBUTED for frames this model does not place (see the module docstring).
    """
    if frame.is_extended or frame.is_remote or frame.is_error:
        return Side.UNATTRIBUTED
    cob = frame.cob_id
    if cob in (NMT_COB_ID, SYNC_COB_ID):
        return Side.CONTROLLER
    function, node = cob & _FUNCTION_MASK, cob & _NODE_MASK
    if node == 0:
        return Side.UNATTRIBUTED  # TIME 0x100, or a per-node function without a node
    if function == HEARTBEAT_BASE and node == cnc_node_id:
        return Side.CONTROLLER
    if drive_nodes is not None and node not in drive_nodes:
        return Side.UNATTRIBUTED
    if function in RPDO_BASES or function == SDO_RX_BASE:
        return Side.CONTROLLER
    if (function in TPDO_BASES or function in (EMCY_BASE, SDO_TX_BASE, HEARTBEAT_BASE)):
        return Side.DRIVE
    return Side.UNATTRIBUTED  # 0x780 + node (LSS range 0x7E4/0x7E5 among them)


def describe_cob_id(cob_id: int, cnc_node_id: int | None = None) -> str:
    """What a COB-ID is in the predefined connection set, e.g. ``"TPDO2 of node 1"``."""
    if cob_id == NMT_COB_ID:
        return "NMT node control"
    if cob_id == SYNC_COB_ID:
        return "SYNC"
    function, node = cob_id & _FUNCTION_MASK, cob_id & _NODE_MASK
    if function in TPDO_BASES:
        return f"TPDO{TPDO_BASES.index(function) + 1} of node {node}"
    if function in RPDO_BASES:
        return f"RPDO{RPDO_BASES.index(function) + 1} to node {node}"
    if function == EMCY_BASE:
        return f"EMCY of node {node}"
    if function == SDO_TX_BASE:
        return f"SDO response of node {node}"
    if function == SDO_RX_BASE:
        return f"SDO request to node {node}"
    if function == HEARTBEAT_BASE:
        who = "the CNC" if node == cnc_node_id else "node"
        return f"heartbeat/boot-up of {who} {node}"
    return f"COB-ID 0x{cob_id:03X} (not in the predefined connection set)"


@dataclasses.dataclass
class Segment:
    """A run of controller frames and the run of drive frames that followed it.

    Attributes
    ----------
    number : int
        0-based position among the segments.
    cycle : int
        SYNCs in the trace up to the end of this segment's controller frames (cycle 1 is
        the first SYNC; 0: before any SYNC, e.g. the first bring-up).
    controller, drive : list of TraceFrame
        The frames of each side, in recorded order.
    """

    number: int
    cycle: int
    controller: list[TraceFrame]
    drive: list[TraceFrame]


@dataclasses.dataclass
class SplitTrace:
    """A trace cut into :class:`Segment` s (see :func:`split_trace`)."""

    preroll: list[TraceFrame]
    segments: list[Segment]
    unattributed: list[TraceFrame]

    @property
    def cycles(self) -> int:
        """SYNCs in the trace."""
        return self.segments[-1].cycle if self.segments else 0

    def count(self, side: Side) -> int:
        """Frames of one side."""
        if side is Side.UNATTRIBUTED:
            return len(self.unattributed)
        if side is Side.CONTROLLER:
            return sum(len(s.controller) for s in self.segments)
        return len(self.preroll) + sum(len(s.drive) for s in self.segments)


def split_trace(
    frames: Sequence[TraceFrame], cnc_node_id: int, drive_nodes: Collection[int] | None = None
) -> SplitTrace:
    """Attribute each frame to a side (:func:`frame_side`) and cut the trace into segments.

    Parameters
    ----------
    frames : sequence of TraceFrame
        The trace in recorded order.
    cnc_node_id : int
        The controller's heartbeat node-ID.
    drive_nodes : collection of int, optional
        The drives' node-IDs (None: any).

    Returns
    -------
    SplitTrace
        Drive frames before the first controller frame form the pre-roll; unattributed
        frames are kept apart and do not cut a segment.
    """
    preroll: list[TraceFrame] = []
    segments: list[Segment] = []
    unattributed: list[TraceFrame] = []
    cycle = 0
    current: Segment | None = None
    for f in frames:
        side = frame_side(f, cnc_node_id, drive_nodes)
        if side is Side.UNATTRIBUTED:
            unattributed.append(f)
        elif side is Side.DRIVE:
            if current is None:
                preroll.append(f)
            else:
                current.drive.append(f)
        else:
            if current is None or current.drive:
                current = Segment(len(segments), cycle, [], [])
                segments.append(current)
            current.controller.append(f)
            if f.cob_id == SYNC_COB_ID:
                cycle += 1
                current.cycle = cycle
    return SplitTrace(preroll, segments, unattributed)


