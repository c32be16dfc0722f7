"""CiA 301 network management: NMT states and commands, boot-up, heartbeat.

Heartbeats are paced by simulation time (integer ns), never by the wall clock: the producer
(0x1017, ms) says when a frame is due, the consumer (0x1016) says which peer has been silent
for longer than its time.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Final

import can

from drivers.errors import ProtocolError

#: COB-ID of NMT node control (CiA 301 §7.2.8.3.1).
NMT_COB_ID: Final = 0x000
#: Function code of NMT error control (boot-up and heartbeat), COB-ID = 0x700 + node.
HEARTBEAT_BASE: Final = 0x700
_NS_PER_MS: Final = 1_000_000


class NmtState(enum.IntEnum):
    """NMT states as coded in the heartbeat byte (CiA 301 table 60)."""

    INITIALISING = 0x00  # the boot-up frame carries this value
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


class NmtCommand(enum.IntEnum):
    """NMT node control command specifiers (CiA 301 §7.2.8.3.1)."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


#: Next state of each command (reset commands end in pre-operational after boot-up).
_NEXT_STATE = {
    NmtCommand.START: NmtState.OPERATIONAL,
    NmtCommand.STOP: NmtState.STOPPED,
    NmtCommand.ENTER_PRE_OPERATIONAL: NmtState.PRE_OPERATIONAL,
    NmtCommand.RESET_NODE: NmtState.PRE_OPERATIONAL,
    NmtCommand.RESET_COMMUNICATION: NmtState.PRE_OPERATIONAL,
}


def _check_node(node_id: int, *, broadcast: bool = False) -> None:
    low = 0 if broadcast else 1
    if not low <= node_id <= 127:
        raise ProtocolError(f"node-ID {node_id} is outside {low}..127")


def nmt_frame(command: NmtCommand, node_id: int = 0, *, timestamp_s: float = 0.0) -> can.Message:
    """NMT node control frame: COB-ID 0x000, data ``[command, node]`` (node 0 = all)."""
    _check_node(node_id, broadcast=True)
    return can.Message(
        arbitration_id=NMT_COB_ID,
        is_extended_id=False,
        data=bytes((int(command), node_id)),
        timestamp=timestamp_s,
    )


def bootup_frame(node_id: int, *, timestamp_s: float = 0.0) -> can.Message:
    """Boot-up frame: COB-ID 0x700 + node, one byte 0x00 (CiA 301 §7.2.8.3.2.1)."""
    return heartbeat_frame(node_id, NmtState.INITIALISING, timestamp_s=timestamp_s)


def heartbeat_frame(node_id: int, state: NmtState, *, timestamp_s: float = 0.0) -> can.Message:
    """Heartbeat frame: COB-ID 0x700 + node, one byte with the NMT state."""
    _check_node(node_id)
    return can.Message(
        arbitration_id=HEARTBEAT_BASE + node_id,
        is_extended_id=False,
        data=bytes((int(state),)),
        timestamp=timestamp_s,
    )


def parse_nmt_command(data: bytes | bytearray) -> tuple[NmtCommand, int]:
    """Command and addressed node of an NMT frame.

    Raises
    ------
    drivers.errors.ProtocolError
        If the frame is not 2 bytes or the command specifier is unknown.
    """
    if len(data) != 2:
        raise ProtocolError(f"NMT frame of {len(data)} bytes (needs 2): {bytes(data).hex()}")
    try:
        command = NmtCommand(data[0])
    except ValueError as err:
        raise ProtocolError(f"unknown NMT command specifier 0x{data[0]:02X}") from err
    return command, data[1]


class NmtSlave:
    """NMT state of one node.

    Parameters
    ----------
    node_id : int
        This node, 1..127.
    """

    def __init__(self, node_id: int) -> None:
        _check_node(node_id)
        self.node_id = node_id
        self.state = NmtState.INITIALISING

    def boot(self) -> can.Message:
        """Finish initialisation: enter pre-operational and return the boot-up frame."""
        self.state = NmtState.PRE_OPERATIONAL
        return bootup_frame(self.node_id)

    def on_command(self, data: bytes | bytearray) -> NmtCommand | None:
        """Apply an NMT frame; returns its command when addressed to this node, else None.

        Raises
        ------
        drivers.errors.ProtocolError
            If the frame is malformed (see :func:`parse_nmt_command`).
        """
        command, node = parse_nmt_command(data)
        if node not in (0, self.node_id):
            return None
        self.state = _NEXT_STATE[command]
        return command


class HeartbeatProducer:
    """Heartbeat timing of one node in simulation time.

    Parameters
    ----------
    period_ms : int
        0x1017 producer heartbeat time, ms; 0 disables.
    start_ns : int
        Time the period is counted from (first heartbeat at ``start_ns + period``).
    """

    def __init__(self, period_ms: int = 0, start_ns: int = 0) -> None:
        self.configure(period_ms, start_ns)

    def configure(self, period_ms: int, now_ns: int) -> None:
        """Set a new period (a 0x1017 write) counted from ``now_ns``."""
        if not 0 <= period_ms <= 0xFFFF:
            raise ProtocolError(f"heartbeat period {period_ms} ms is outside 0..65535")
        self.period_ns = period_ms * _NS_PER_MS
        self.next_ns = now_ns + self.period_ns

    def due(self, time_ns: int) -> int | None:
        """If a heartbeat is due at or before ``time_ns``, its scheduled time (ns), and the
        schedule advances past ``time_ns``; otherwise None."""
        if self.period_ns == 0 or time_ns < self.next_ns:
            return None
        scheduled = self.next_ns
        # Periods missed while the node was not polled are skipped, not sent in a burst.
        missed = (time_ns - self.next_ns) // self.period_ns
        self.next_ns += (missed + 1) * self.period_ns
        return scheduled


@dataclass
class _Consumed:
    node_id: int
    timeout_ns: int
    last_ns: int | None = None  # monitoring starts with the first heartbeat (CiA 301)
    timed_out: bool = False


def parse_consumer_entry(raw: int) -> tuple[int, int]:
    """(node-ID, time ms) of a 0x1016 sub-index: bits 16..23 node, bits 0..15 time."""
    return (raw >> 16) & 0xFF, raw & 0xFFFF


def consumer_entry(node_id: int, time_ms: int) -> int:
    """0x1016 sub-index value for monitoring ``node_id`` with ``time_ms``."""
    return ((node_id & 0xFF) << 16) | (time_ms & 0xFFFF)


class HeartbeatConsumer:
    """Heartbeat consumer (0x1016): reports peers silent for longer than their time.

    Monitoring of a peer starts with its first heartbeat (CiA 301 §7.2.8.2.2.3); an entry
    with node-ID 0 or time 0 is unused.
    """

    def __init__(self) -> None:
        self._peers: dict[int, _Consumed] = {}

    def configure(self, entries: list[int]) -> None:
        """Load the 0x1016 sub-index values; monitoring restarts."""
        self._peers = {}
        for raw in entries:
            node, time_ms = parse_consumer_entry(raw)
            if node and time_ms:
                self._peers[node] = _Consumed(node, time_ms * _NS_PER_MS)

    @property
    def monitored(self) -> tuple[int, ...]:
        """Node-IDs being monitored."""
        return tuple(self._peers)

    def on_heartbeat(self, node_id: int, time_ns: int) -> None:
        """Record a heartbeat (or boot-up) of ``node_id`` at ``time_ns``."""
        peer = self._peers.get(node_id)
        if peer is not None:
            peer.last_ns = time_ns
            peer.timed_out = False

    def restart(self) -> None:
        """Forget the last heartbeats (monitoring waits for the next one)."""
        for peer in self._peers.values():
            peer.last_ns = None
            peer.timed_out = False

    def check(self, time_ns: int) -> list[int]:
        """Peers that went silent for longer than their time since the last check (each
        silence is reported once)."""
        silent = []
        for peer in self._peers.values():
            if peer.last_ns is None or peer.timed_out:
                continue
            if time_ns - peer.last_ns > peer.timeout_ns:
                peer.timed_out = True
                silent.append(peer.node_id)
        return silent
