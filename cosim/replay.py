"""``cosim replay``: play one side of a recorded CAN trace, check what the other side answers.

A bus trace (``bus.log`` of a :class:`~cosim.commissioning.session.CommissioningSession`,
``cosim machine``'s trace, or any python-can log) holds two conversations interleaved: what
the controller sent and what the drives answered. Replay is a regression test of one side
against the recording of the other:

* ``cosim replay --to machine SCENARIO TRACE`` plays the **controller side** into a fresh
  virtual machine of SCENARIO and compares what its drives send with the drive side of the
  recording (a check of drive firmware, plant or gains against a reference run);
* ``cosim replay --to cnc TRACE --bus SPEC`` plays the **drive side** for a CNC under test on
  a bus: it waits for each recorded controller frame, compares it with the one received, and
  answers with the drive frames that followed it in the recording (a check of CNC code
  against a recorded machine).

The two sides (:func:`frame_side`)
----------------------------------
Frames are attributed by COB-ID, CiA 301 predefined connection set: the controller sends
NMT 0x000, SYNC 0x080, RPDO1..4 0x200/0x300/0x400/0x500 + node, SDO requests 0x600 + node
and its own heartbeat 0x700 + CNC node-ID (``DriveConfig.cnc_node_id``); the drives send
EMCY 0x080 + node, TPDO1..4 0x180/0x280/0x380/0x480 + node, SDO responses 0x580 + node,
boot-up and heartbeat 0x700 + node. Anything else (TIME 0x100, LSS, node 0 of a per-node
function, extended, remote or error frames, a node the scenario has no drive for) is not
guessed: it is counted and listed as *unattributed* and not played.

The model
---------
The trace is cut into *segments* (:func:`split_trace`): a run of controller frames and the
run of drive frames that followed it. A lockstep run writes exactly this structure: in one
bus cycle the CNC sends its RPDOs, queued SDO requests and the SYNC, then the drives answer
(heartbeat when due, SDO answers, TPDOs, EMCY after the plant step). During a bring-up each
SDO request and its answer form a segment. Drive frames before the first controller frame
(the boot-ups, when the trace listened before the drives booted) are the *pre-roll*.

In-process replay to a machine is lockstep, with no thread: for each segment the recorded
controller frames are sent in order on a fresh virtual channel; after each SYNC every drive
is polled, the plant is stepped one bus cycle and every drive runs ``after_cycle``, in the
order of :class:`cosim.master.LockstepMaster`; controller frames after the segment's last
SYNC (bring-up SDO, NMT) are handed to the drives with a poll at the current cycle time, as
``cosim machine`` does. Then the frames the drives sent are compared, position by position,
with the drive frames of the recorded segment.

"Identical" means: the same number of drive frames in every segment, and each with the same
COB-ID, frame type (extended, remote, error), DLC and data bytes. Heartbeats are the one
exception to "in its segment": they are paced by time, and a drive sends a due heartbeat
when it is polled, which the lockstep master does after the CNC's frames of the cycle and
``cosim machine`` right after the previous cycle. So heartbeats are matched per node in
order, NMT state byte and count exact, within one cycle of the recorded one (a heartbeat of
the trace's last cycle that only one side sent is counted apart). Timestamps are ignored:
they are simulation time in a lockstep trace but reception time on a kernel bus, .log keeps
only microseconds, and the bytes already carry everything the other side can act on. The
replay keeps its own integer clock (one bus cycle per SYNC, as the master does). A run is a
pure function of scenario and frames, so a replay of an unchanged machine is bit-identical;
a changed plant parameter or gain shows up at the first TPDO whose value it changes.

What cannot be replayed
-----------------------
* What never crossed the bus: the drive's measuring-function trace (fetched from the drive's
  buffer, not by SDO), the plant's own states, the CNC's internal position loop.
* Fault injection (``[bus.faults]``): the injector would act a second time on the replay;
  such scenarios are refused.
* A recording from a :class:`~cosim.commissioning.session.CommissioningSession` answers its
  bring-up SDO from the drive's ``serving()`` thread, which sends no heartbeat; the replay
  polls instead (like ``cosim machine``). A re-configuration that falls exactly on a due
  heartbeat would show that heartbeat one segment early (reported as a mismatch, not hidden).
* Over a real bus (``--bus``) the replay waits for the recorded number of drive frames per
  segment (bounded by ``--timeout-s``); a machine that sends an extra frame shifts it into the
  next segment, where it is reported. The pre-roll (boot-ups) is not compared there: the
  machine booted before the replay started.

Exit codes: 0 identical, 1 mismatches found (or the other side fell silent), 2 bad usage or
trace; ``replay.json`` in ``--out`` (default ``results/replay``) holds the counts and the
first mismatches.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import json
import math
import re
import struct
import time
import uuid
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from cosim.errors import CosimError

if TYPE_CHECKING:
    from cosim.scenario import Scenario

#: CiA 301 predefined connection set: function codes (COB-ID bits 7..10).
NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_BASE = 0x080
TIME_COB_ID = 0x100
TPDO_BASES = (0x180, 0x280, 0x380, 0x480)
RPDO_BASES = (0x200, 0x300, 0x400, 0x500)
SDO_TX_BASE = 0x580  # server -> client: the drive's SDO response
SDO_RX_BASE = 0x600  # client -> server: the controller's SDO request
HEARTBEAT_BASE = 0x700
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


# ---------------------------------------------------------------------------------- results


@dataclasses.dataclass
class Mismatch:
    """One position where the replay and the recording differ.

    Attributes
    ----------
    segment : int
        Segment number (0-based; -1: the pre-roll).
    cycle : int
        Bus cycle (SYNCs so far; 1 = the first SYNC).
    sim_time_s : float
        The replay's simulation time at that point, s (the SYNC's time; NaN when unknown).
    expected, got : TraceFrame or None
        The recorded frame and the one the replay saw (None: missing on that side).
    meaning : str
        The frame decoded where easy (which TPDO of which node, the signals that differ).
    """

    segment: int
    cycle: int
    sim_time_s: float
    expected: TraceFrame | None
    got: TraceFrame | None
    meaning: str = ""

    def describe(self) -> str:
        """One paragraph for the console."""
        exp = self.expected.text() if self.expected else "nothing"
        got = self.got.text() if self.got else "nothing"
        where = f" ({self.expected.where()} of the trace)" if self.expected else ""
        t = "" if math.isnan(self.sim_time_s) else f", sim time {self.sim_time_s:.6f} s"
        return (f"cycle {self.cycle}{t}, segment {self.segment}{where}: expected {exp}, "
                f"got {got}" + (f"; {self.meaning}" if self.meaning else ""))

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``replay.json``."""
        def frame(f: TraceFrame | None) -> dict[str, Any] | None:
            if f is None:
                return None
            return {"cob_id": f"0x{f.cob_id:03X}", "dlc": f.dlc, "data": f.data.hex(),
                    "trace_line": f.line, "trace_index": f.index if f.index >= 0 else None,
                    "recorded_timestamp_s": f.timestamp_s}
        return {"segment": self.segment, "cycle": self.cycle,
                "sim_time_s": None if math.isnan(self.sim_time_s) else self.sim_time_s,
                "expected": frame(self.expected), "got": frame(self.got),
                "meaning": self.meaning}


@dataclasses.dataclass
class ReplayResult:
    """Counts of a replay and its mismatches.

    Attributes
    ----------
    direction : str
        ``"machine"`` or ``"cnc"`` (which side was under test).
    trace : str
        The trace file.
    cycles : int
        SYNCs played (to a machine) or received and compared (from a CNC).
    segments : int
        Segments played.
    frames_played : int
        Recorded frames sent to the side under test.
    frames_compared : int
        Positions compared (the longer of recorded and received, per segment).
    mismatch_count : int
        Positions that differ.
    mismatches : list of Mismatch
        The first :data:`MISMATCHES_LISTED` of them.
    unattributed : list of TraceFrame
        Frames neither side could be given.
    preroll_skipped : int
        Recorded pre-roll (boot-up) frames not compared.
    heartbeats_at_end : int
        Heartbeats of the last cycle only one side sent (not compared, see
        :meth:`_Comparator.finish`).
    stopped : str
        Why the replay ended early (the other side fell silent); empty when it ran through.
    wall_s : float
        Wall-clock time of the replay, s.
    """

    direction: str
    trace: str
    cycles: int = 0
    segments: int = 0
    frames_played: int = 0
    frames_compared: int = 0
    mismatch_count: int = 0
    mismatches: list[Mismatch] = dataclasses.field(default_factory=list)
    unattributed: list[TraceFrame] = dataclasses.field(default_factory=list)
    preroll_skipped: int = 0
    heartbeats_at_end: int = 0
    stopped: str = ""
    wall_s: float = 0.0

    @property
    def identical(self) -> bool:
        """True when every compared frame matched and the replay ran through."""
        return self.mismatch_count == 0 and not self.stopped

    @property
    def first(self) -> Mismatch | None:
        """The first mismatch, if any."""
        return self.mismatches[0] if self.mismatches else None

    def add(self, mismatch: Mismatch) -> None:
        """Count a mismatch (keep the first few in full)."""
        self.mismatch_count += 1
        # Heartbeats are matched a cycle late (see _Comparator): keep enough candidates
        # that sorting them by trace position still finds the first ones.
        if len(self.mismatches) < 10 * MISMATCHES_LISTED:
            self.mismatches.append(mismatch)

    @property
    def frames_per_s(self) -> float:
        """Compared frames per wall-clock second."""
        return self.frames_compared / self.wall_s if self.wall_s > 0 else math.nan

    @property
    def cycles_per_s(self) -> float:
        """Replayed bus cycles per wall-clock second."""
        return self.cycles / self.wall_s if self.wall_s > 0 else math.nan

    def text_summary(self) -> str:
        """A few lines for the console."""
        side = "drive" if self.direction == "machine" else "controller"
        lines = [(
            f"replay to {self.direction}: {self.cycles} cycles, {self.segments} segments, "
            f"{self.frames_played} frames played, {self.frames_compared} {side} frames "
            f"compared, {self.mismatch_count} mismatch(es) "
            f"({self.wall_s:.3f} s wall, {self.cycles_per_s:.0f} cycles/s)"
        )]
        if self.unattributed:
            shown = ", ".join(f"{f.text()} ({f.where()})" for f in self.unattributed[:5])
            lines.append(f"{len(self.unattributed)} unattributed frame(s), not played: {shown}")
        if self.preroll_skipped:
            lines.append(f"{self.preroll_skipped} pre-roll frame(s) (boot-up) not compared")
        if self.heartbeats_at_end:
            lines.append(f"{self.heartbeats_at_end} heartbeat(s) of the last cycle on one side "
                         "only, not compared")
        if self.stopped:
            lines.append(f"stopped early: {self.stopped}")
        first = self.first
        lines.append("identical" if self.identical else
                     f"first mismatch: {first.describe()}" if first else "not identical")
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``replay.json``."""
        return {
            "direction": self.direction, "trace": self.trace, "identical": self.identical,
            "cycles": self.cycles, "segments": self.segments,
            "frames_played": self.frames_played, "frames_compared": self.frames_compared,
            "mismatches": self.mismatch_count,
            "first_mismatch": self.first.to_json() if self.first else None,
            "listed_mismatches": [m.to_json() for m in self.mismatches],
            "unattributed": [{"cob_id": f"0x{f.cob_id:X}", "where": f.where(),
                              "data": f.data.hex()} for f in self.unattributed],
            "preroll_skipped": self.preroll_skipped,
            "heartbeats_at_end": self.heartbeats_at_end, "stopped": self.stopped,
            "wall_s": self.wall_s, "cycles_per_s": _finite(self.cycles_per_s),
            "frames_per_s": _finite(self.frames_per_s),
        }


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


# ---------------------------------------------------------------------------------- decoding


class _Decoder:
    """Decodes frames for mismatch messages: TPDO signals through the scenario's DBC
    (:mod:`cosim.cnc.dbc`, the mapping the session brings up), EMCY code, NMT state, SDO
    object."""

    def __init__(self, cnc_node_id: int, scenario: Scenario | None = None) -> None:
        self.cnc_node_id = cnc_node_id
        self.scenario = scenario
        self._db: Any = None
        self._db_error = ""

    def _database(self) -> Any:
        if self._db is None and not self._db_error and self.scenario is not None:
            from cosim.cnc.dbc import build_database, scenario_drive_configs

            try:
                self._db = build_database(scenario_drive_configs(self.scenario))
            except CosimError as err:
                self._db_error = f"no DBC of the scenario: {err}"
        return self._db

    def meaning(self, expected: TraceFrame | None, got: TraceFrame | None) -> str:
        ref = expected or got
        assert ref is not None
        name = describe_cob_id(ref.cob_id, self.cnc_node_id)
        if expected is not None and got is not None and expected.cob_id != got.cob_id:
            return (f"expected {name}, got {describe_cob_id(got.cob_id, self.cnc_node_id)}")
        if expected is None:
            return f"an extra {name} that the recording does not have"
        if got is None:
            return f"{name} missing"
        detail = self._detail(expected, got)
        return f"{name}" + (f": {detail}" if detail else "")

    def _detail(self, expected: TraceFrame, got: TraceFrame) -> str:
        function = expected.cob_id & _FUNCTION_MASK
        if expected.dlc != got.dlc:
            return f"DLC {expected.dlc} expected, {got.dlc} received"
        if function == EMCY_BASE and expected.cob_id != SYNC_COB_ID and expected.dlc == 8:
            e = struct.unpack_from("<HB", expected.data)
            g = struct.unpack_from("<HB", got.data)
            return f"error code/register 0x{e[0]:04X}/0x{e[1]:02X} expected, " \
                   f"0x{g[0]:04X}/0x{g[1]:02X} received"
        if function == HEARTBEAT_BASE and expected.dlc == 1:
            return f"NMT state 0x{expected.data[0]:02X} expected, 0x{got.data[0]:02X} received"
        if function in (SDO_TX_BASE, SDO_RX_BASE) and expected.dlc >= 4:
            index, sub = struct.unpack_from("<HB", expected.data, 1)
            return f"SDO 0x{index:04X}:{sub:02X}"
        db = self._database()
        if db is None:
            return self._db_error
        try:
            message = db.get_message_by_frame_id(expected.cob_id)
        except KeyError:
            return "not in the scenario's DBC"
        from cantools.database import DecodeError

        try:
            want = message.decode(expected.data, decode_choices=False)
            have = message.decode(got.data, decode_choices=False)
        except DecodeError as err:
            return f"not decodable with the scenario's mapping ({err})"
        diffs = []
        for sig in message.signals:
            if want[sig.name] != have[sig.name]:
                unit = f" {sig.unit}" if sig.unit else ""
                diffs.append(f"{sig.name} {want[sig.name]:.6g}{unit} expected, "
                             f"{have[sig.name]:.6g}{unit} received")
        return "; ".join(diffs)


def _is_heartbeat(frame: TraceFrame) -> bool:
    return (frame.cob_id & _FUNCTION_MASK) == HEARTBEAT_BASE and not frame.is_extended


class _Comparator:
    """Compares segment by segment (see the module docstring: "identical").

    Heartbeats (0x700 + node) are paced by time, not by the other side's frames: a drive in
    the lockstep master sends a due heartbeat when it is polled after the CNC's frames of
    that cycle, ``cosim machine`` right after the previous cycle, before them. They are
    therefore matched per node in order, content (NMT state) and count exact, and their
    cycle within one cycle of the recorded one; every other frame is compared position by
    position within its segment.
    """

    def __init__(self, result: ReplayResult, decoder: _Decoder) -> None:
        self.result = result
        self.decoder = decoder
        #: per COB-ID: (segment, cycle, sim time, frame) still to be matched
        self._expected: dict[int, list[tuple[int, int, float, TraceFrame]]] = {}
        self._got: dict[int, list[tuple[int, int, float, TraceFrame]]] = {}

    def segment(self, segment: int, cycle: int, sim_time_s: float,
                expected: Sequence[TraceFrame], got: Sequence[TraceFrame],
                heartbeats_apart: bool = True) -> None:
        """Compare one segment's recorded and received frames."""
        if heartbeats_apart:
            for frames, queues in ((expected, self._expected), (got, self._got)):
                for f in frames:
                    if _is_heartbeat(f):
                        queues.setdefault(f.cob_id, []).append((segment, cycle, sim_time_s, f))
            expected = [f for f in expected if not _is_heartbeat(f)]
            got = [f for f in got if not _is_heartbeat(f)]
        self.positional(segment, cycle, sim_time_s, expected, got)
        self._match_heartbeats(cycle, final=False)

    def positional(self, segment: int, cycle: int, sim_time_s: float,
                   expected: Sequence[TraceFrame], got: Sequence[TraceFrame]) -> None:
        """Compare position by position."""
        n = max(len(expected), len(got))
        self.result.frames_compared += n
        for i in range(n):
            e = expected[i] if i < len(expected) else None
            g = got[i] if i < len(got) else None
            if e is None or g is None or e.key != g.key:
                self.result.add(Mismatch(segment, cycle, sim_time_s, e, g))

    def _match_heartbeats(self, cycle: int, final: bool) -> None:
        result = self.result
        for cob in sorted(set(self._expected) | set(self._got)):
            exp, got = self._expected.get(cob, []), self._got.get(cob, [])
            while exp and got:
                (seg, c_e, t, e), (_, c_g, _, g) = exp.pop(0), got.pop(0)
                result.frames_compared += 1
                if e.key != g.key or abs(c_e - c_g) > 1:
                    m = Mismatch(seg, c_e, t, e, g)
                    if e.key == g.key:
                        m.meaning = f"sent in cycle {c_g} instead of {c_e}"
                    result.add(m)
            for queue, missing in ((exp, True), (got, False)):
                while queue and (final or cycle - queue[0][1] > 1):
                    seg, c, t, f = queue.pop(0)
                    result.frames_compared += 1
                    result.add(Mismatch(seg, c, t, f, None) if missing
                               else Mismatch(seg, c, t, None, f))

    def finish(self, last_cycle: int) -> None:
        """Match the last heartbeats; order the mismatches by trace position and decode the
        listed ones.

        A heartbeat left unmatched in the trace's last cycle is not a mismatch: it fell due
        at the end of that cycle, which one side reached and the other did not (``cosim
        machine`` polls once more after a cycle, the lockstep master does not).
        """
        result = self.result
        for queues in (self._expected, self._got):
            for queue in queues.values():
                while queue and queue[-1][1] >= last_cycle:
                    queue.pop()
                    result.heartbeats_at_end += 1
        self._match_heartbeats(0, final=True)

        def order(m: Mismatch) -> tuple[int, int]:
            return (m.segment, m.expected.index if m.expected else 1 << 62)

        result.mismatches = sorted(result.mismatches, key=order)[:MISMATCHES_LISTED]
        for m in result.mismatches:
            detail = self.decoder.meaning(m.expected, m.got)
            m.meaning = f"{detail}; {m.meaning}" if m.meaning else detail


# ---------------------------------------------------------------------------------- replay


def replay_to_machine(
    scenario: Scenario,
    trace: Path | str,
    *,
    bus: str | None = None,
    cnc_node_id: int | None = None,
    timeout_s: float = 1.0,
) -> ReplayResult:
    """Play the controller side of ``trace`` into a machine and compare its drive frames.

    Parameters
    ----------
    scenario : Scenario
        The machine: a fresh in-process :class:`~cosim.machine.VirtualMachine` is built
        from it (its drives' node-IDs also select the trace's drive frames).
    trace : Path or str
        The recording.
    bus : str, optional
        Play onto this bus instead (e.g. ``socketcan:vcan0`` with a ``cosim machine``
        serving there): per segment, wait up to ``timeout_s`` for the recorded number of
        drive frames.
    cnc_node_id : int, optional
        The controller's heartbeat node-ID (default :func:`default_cnc_node_id`).
    timeout_s : float
        Longest wait for a segment's answer on ``bus``, s.

    Returns
    -------
    ReplayResult

    Raises
    ------
    TraceFileError
        If the trace cannot be read.
    ReplayError
        If the scenario injects bus faults, or ``bus`` cannot be opened.
    """
    from cosim.cnc.scenario_drives import effective_scenario
    from cosim.machine import VirtualMachine

    cnc = default_cnc_node_id() if cnc_node_id is None else cnc_node_id
    if scenario.bus.faults.rules:
        raise ReplayError(
            f"scenario {scenario.machine.name} injects bus faults ([bus.faults], "
            f"{len(scenario.bus.faults.rules)} rule(s)): a replay would inject them twice; "
            "replay with the rules removed"
        )
    frames = read_trace(trace)
    n_drives = _drive_count(scenario)
    nodes = range(scenario.drive.node_id, scenario.drive.node_id + n_drives)
    split = split_trace(frames, cnc, set(nodes))
    result = ReplayResult("machine", str(trace), segments=len(split.segments),
                          unattributed=split.unattributed)
    compare = _Comparator(result, _Decoder(cnc, scenario))
    t0 = time.perf_counter()
    if bus is not None:
        _play_to_remote_machine(split, bus, compare, timeout_s, set(nodes))
        result.wall_s = time.perf_counter() - t0
        compare.finish(split.cycles)
        return result
    from drivers.bus import BusSpec, open_bus

    # A channel of its own, whatever bus the scenario names: the replay is in-process.
    spec = BusSpec.parse(f"virtual:cosim-replay-{uuid.uuid4().hex[:8]}")
    ctrl = open_bus(spec, preserve_timestamps=True)  # listens before the drives boot
    try:
        with VirtualMachine(effective_scenario(scenario), spec) as machine:
            t0 = time.perf_counter()  # the FMU load is not the replay's speed
            _play_lockstep(machine, ctrl, split, compare)
            result.wall_s = time.perf_counter() - t0
    finally:
        ctrl.shutdown()
    compare.finish(split.cycles)
    return result


def _drive_count(scenario: Scenario) -> int:
    from cosim.machine import PLANT_DRIVES

    layout = PLANT_DRIVES.get(scenario.machine.fmu)
    return len(layout) if layout else 1


def _drain(bus: can.BusABC) -> list[TraceFrame]:
    out = []
    while (msg := bus.recv(0.0)) is not None:
        out.append(TraceFrame.from_message(msg))
    return out


def _play_lockstep(machine: Any, ctrl: can.BusABC, split: SplitTrace, compare: _Comparator
                   ) -> None:
    """The in-process lockstep replay (the cycle order of :class:`LockstepMaster`)."""
    drives, plant, clock = machine.drives, machine.plant, machine.clock
    result = compare.result
    boot = _drain(ctrl)
    if split.preroll:  # the boot-ups, in order
        compare.positional(-1, 0, 0.0, split.preroll, boot)
    # else: the recording started listening after the drives booted; nothing to compare
    send = ctrl.send
    for seg in split.segments:
        t_poll = clock.time_ns
        pending = False  # controller frames sent since the last poll
        for f in seg.controller:
            t_poll = clock.time_ns
            send(f.message(t_poll * 1e-9))
            result.frames_played += 1
            if f.cob_id != SYNC_COB_ID:
                pending = True
                continue
            for d in drives:
                d.poll(t_poll)
            plant.step_cycle()
            clock.advance_cycle()
            t_end = clock.time_ns
            for d in drives:
                d.after_cycle(t_end)
            result.cycles += 1
            pending = False
        if pending:  # bring-up SDO, NMT: answered at the current time, as cosim machine does
            t_poll = clock.time_ns
            for d in drives:
                d.poll(t_poll)
        compare.segment(seg.number, seg.cycle, t_poll * 1e-9, seg.drive, _drain(ctrl))


def _open(bus: str) -> can.BusABC:
    from drivers.bus import open_bus
    from drivers.errors import BusConfigError

    try:
        return open_bus(bus)
    except BusConfigError as err:
        raise ReplayError(f"--bus {bus!r}: {err}") from err


def _play_to_remote_machine(split: SplitTrace, bus: str, compare: _Comparator,
                            timeout_s: float, nodes: set[int]) -> None:
    """Play onto a bus a machine serves; wait for each segment's recorded answer count
    (heartbeats aside: they come when they are due)."""
    handle = _open(bus)
    result = compare.result
    result.preroll_skipped = len(split.preroll)
    cnc = compare.decoder.cnc_node_id
    try:
        for seg in split.segments:
            for f in seg.controller:
                handle.send(f.message())
                result.frames_played += 1
                if f.cob_id == SYNC_COB_ID:
                    result.cycles += 1
            want = sum(1 for f in seg.drive if not _is_heartbeat(f))
            got: list[TraceFrame] = []
            n_got = 0
            deadline = time.monotonic() + timeout_s
            while n_got < want:
                left = deadline - time.monotonic()
                msg = handle.recv(left) if left > 0 else None
                if msg is None:
                    break
                frame = TraceFrame.from_message(msg)
                if frame_side(frame, cnc, nodes) is Side.DRIVE:  # other nodes: not ours
                    got.append(frame)
                    n_got += not _is_heartbeat(frame)
            # frames already there (a heartbeat due now) go with this segment
            got.extend(f for f in _drain(handle) if frame_side(f, cnc, nodes) is Side.DRIVE)
            compare.segment(seg.number, seg.cycle, math.nan, seg.drive, got)
            if n_got < want:
                result.stopped = (
                    f"segment {seg.number} (cycle {seg.cycle}): {n_got} of {want} drive "
                    f"frames within {timeout_s} s on {bus}")
                return
    finally:
        handle.shutdown()


def replay_to_cnc(
    trace: Path | str,
    bus: str,
    *,
    cnc_node_id: int | None = None,
    timeout_s: float = 1.0,
    scenario: Scenario | None = None,
) -> ReplayResult:
    """Play the drive side of ``trace`` for a CNC under test on ``bus``.

    For each segment: wait (up to ``timeout_s`` per frame) for the recorded controller
    frames and compare each with the one received, then answer with the segment's recorded
    drive frames. The pre-roll (boot-ups) is sent first. A silent CNC ends the replay
    (:attr:`ReplayResult.stopped`); differing frames are counted and the replay goes on.

    Parameters
    ----------
    trace : Path or str
        The recording.
    bus : str
        Bus spec the CNC is on (``virtual:NAME`` in one process, ``socketcan:vcan0``).
    cnc_node_id : int, optional
        The controller's heartbeat node-ID (default :func:`default_cnc_node_id`).
    timeout_s : float
        Longest wait for each controller frame, s.
    scenario : Scenario, optional
        Only to decode PDOs in the mismatch message.

    Returns
    -------
    ReplayResult

    Raises
    ------
    TraceFileError
        If the trace cannot be read.
    ReplayError
        If ``bus`` cannot be opened.
    """
    cnc = default_cnc_node_id() if cnc_node_id is None else cnc_node_id
    split = split_trace(read_trace(trace), cnc)
    result = ReplayResult("cnc", str(trace), segments=len(split.segments),
                          unattributed=split.unattributed)
    compare = _Comparator(result, _Decoder(cnc, scenario))
    handle = _open(bus)
    t0 = time.perf_counter()
    try:
        _play_to_cnc(handle, split, compare, timeout_s)
    finally:
        result.wall_s = time.perf_counter() - t0
        handle.shutdown()
    compare.finish(split.cycles)
    return result


def _play_to_cnc(handle: can.BusABC, split: SplitTrace, compare: _Comparator,
                 timeout_s: float) -> None:
    result = compare.result
    cnc = compare.decoder.cnc_node_id
    for f in split.preroll:
        handle.send(f.message())
        result.frames_played += 1
    for seg in split.segments:
        # The CNC's own heartbeat comes when it is due, not at a place among its frames.
        beats = [f for f in seg.controller if _is_heartbeat(f)]
        received: list[TraceFrame] = []
        expected = [f for f in seg.controller if not _is_heartbeat(f)]
        for i, want in enumerate(expected):
            got = _next_controller_frame(handle, cnc, timeout_s, received)
            if got is None:
                compare.segment(seg.number, seg.cycle, math.nan, beats + expected,
                                received)
                result.stopped = (f"the CNC sent nothing for {timeout_s} s; waiting for "
                                  f"{want.text()} ({want.where()} of the trace)")
                return
            received.append(got)
            if got.cob_id == SYNC_COB_ID:
                result.cycles += 1
        received.extend(f for f in _drain(handle) if frame_side(f, cnc) is Side.CONTROLLER)
        compare.segment(seg.number, seg.cycle, math.nan, beats + expected, received)
        for f in seg.drive:
            handle.send(f.message())
            result.frames_played += 1


def _next_controller_frame(handle: can.BusABC, cnc: int, timeout_s: float,
                           beats: list[TraceFrame]) -> TraceFrame | None:
    """The next non-heartbeat controller frame; heartbeats met on the way go to ``beats``."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        msg = handle.recv(left)
        if msg is None:
            return None
        frame = TraceFrame.from_message(msg)
        if frame_side(frame, cnc) is not Side.CONTROLLER:
            continue
        if _is_heartbeat(frame):
            beats.append(frame)
            continue
        return frame
    return None


# ---------------------------------------------------------------------------------- CLI


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``replay`` subcommand.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned in :func:`cosim.cli.build_parser`.
    """
    from cosim.cli import _EPILOG

    p = subparsers.add_parser(
        "replay", help="play one side of a recorded CAN trace, check the other (regression)",
        epilog=_EPILOG + "\nreplay: 0 identical, 1 mismatches found, 2 bad usage or trace",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage="cosim replay --to machine SCENARIO TRACE [--bus SPEC] [options]\n"
        "       cosim replay --to cnc TRACE --bus SPEC [options]",
        description="""\
--to machine SCENARIO TRACE: play the controller frames of TRACE into a fresh
  virtual machine of SCENARIO (lockstep, in-process; or onto --bus, where a machine
  serves) and compare the drives' frames with the recording: COB-ID, DLC and data
  bytes, segment by segment; timestamps are not compared.
--to cnc TRACE --bus SPEC: play the recorded drive frames for a CNC under test on
  SPEC, comparing each controller frame it sends with the recording.
Writes replay.json (counts, first mismatches) to --out.""",
    )
    p.add_argument("--to", choices=["machine", "cnc"], required=True,
                   help="the side under test")
    p.add_argument("inputs", nargs="+", metavar="SCENARIO|TRACE",
                   help="machine: scenario name or TOML file, then the trace; cnc: the trace")
    p.add_argument("--bus", help="python-can interface[:channel], e.g. socketcan:vcan0 "
                   "(required with --to cnc)")
    p.add_argument("--out", default="results/replay",
                   help="folder for replay.json (default results/replay)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario or plant value, e.g. plant.J_m=6e-4 (repeatable)")
    p.add_argument("--cnc-node", type=lambda s: int(s, 0), default=None, metavar="ID",
                   help="node-ID of the controller's heartbeat (default 0x7F)")
    p.add_argument("--timeout-s", type=float, default=1.0,
                   help="longest wait for the other side's frames on a bus, s (default 1)")
    p.set_defaults(func=run_replay_command)


def run_replay_command(args: argparse.Namespace) -> int:
    """The ``cosim replay`` command: returns 0 identical, 1 mismatches, 2 bad usage/trace.

    Raises
    ------
    cosim.errors.ScenarioError
        If the scenario does not load (``cosim`` maps it to exit code 2).
    """
    import sys

    from cosim.cli import EXIT_CHECK_FAILED, EXIT_OK, EXIT_USAGE

    try:
        result = _run(args)
    except ReplayError as err:
        print(f"cosim replay: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "replay.json").write_text(json.dumps(result.to_json(), indent=2) + "\n")
    print(result.text_summary())
    print(f"summary written to {out / 'replay.json'}")
    return EXIT_OK if result.identical else EXIT_CHECK_FAILED


def _run(args: argparse.Namespace) -> ReplayResult:
    from cosim.scenario import load_scenario

    if args.cnc_node is not None and not 1 <= args.cnc_node <= 127:
        raise ReplayError(f"--cnc-node {args.cnc_node} is outside 1..127")
    if not (math.isfinite(args.timeout_s) and args.timeout_s > 0):
        raise ReplayError(f"--timeout-s {args.timeout_s} must be > 0")
    if args.to == "machine":
        if len(args.inputs) != 2:
            raise ReplayError(f"--to machine takes SCENARIO TRACE, got {args.inputs}")
        scenario = load_scenario(args.inputs[0], args.set)
        return replay_to_machine(scenario, args.inputs[1], bus=args.bus,
                                 cnc_node_id=args.cnc_node, timeout_s=args.timeout_s)
    if len(args.inputs) != 1:
        raise ReplayError(f"--to cnc takes one TRACE, got {args.inputs}")
    if not args.bus:
        raise ReplayError("--to cnc needs --bus SPEC: the bus the CNC under test is on")
    if args.set:
        raise ReplayError(f"--set {args.set} has no scenario to act on with --to cnc")
    return replay_to_cnc(args.inputs[0], args.bus, cnc_node_id=args.cnc_node,
                         timeout_s=args.timeout_s)
