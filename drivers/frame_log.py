"""A compact log of the frames on a bus, filled as they are sent and emptied every cycle.

A bus trace used to receive every frame as one more :class:`can.Message` copy in one more
receive queue, and to hand each to python-can's writer and the bus-load meter one by one.
:class:`FrameLog` holds the same fields as parallel lists instead: the in-process bus
writes into it directly (:class:`drivers.virtual_bus.FrameTap`, no copy, no queue), a
kernel or hardware bus's frames are added from :meth:`can.BusABC.recv`
(:meth:`FrameLog.add`), and once per bus cycle its consumers read it whole:

* :class:`CandumpWriter`, the ``.log`` trace (byte for byte what python-can's
  :class:`~can.io.canutils.CanutilsLogWriter` writes for the same frames);
* :meth:`drivers.bus_load_meter.BusLoadMeter.count_log`;
* anything else that wants :class:`can.Message` objects gets them from
  :meth:`FrameLog.message`.

It runs every bus cycle, so :mod:`drivers.compiled` compiles it.
"""

from __future__ import annotations

import locale
from pathlib import Path
from typing import Any

import can
from can.io.canutils import CAN_ERR_BUSERROR, CAN_ERR_FLAG, CANFD_BRS, CANFD_ESI

#: :attr:`FrameLog.flags` bits.
FLAG_EXTENDED = 1
FLAG_REMOTE = 2
FLAG_ERROR = 4
FLAG_FD = 8
FLAG_BRS = 16
FLAG_ESI = 32
FLAG_RX = 64

_new_message = can.Message.__new__
#: The ID column of an error frame (python-can's).
_ERROR_ID = f"{CAN_ERR_FLAG | CAN_ERR_BUSERROR:08X}#"
#: Stands for "no frame yet" where None is a frame's channel.
_NO_CHANNEL = object()


def frame_flags(msg: can.Message, is_rx: bool) -> int:
    """The :attr:`FrameLog.flags` of ``msg`` as a receiver with ``is_rx`` sees it."""
    flags = FLAG_RX if is_rx else 0
    if msg.is_extended_id:
        flags |= FLAG_EXTENDED
    if msg.is_remote_frame:
        flags |= FLAG_REMOTE
    if msg.is_error_frame:
        flags |= FLAG_ERROR
    if msg.is_fd:
        flags |= FLAG_FD
        if msg.bitrate_switch:
            flags |= FLAG_BRS
        if msg.error_state_indicator:
            flags |= FLAG_ESI
    return flags


class FrameLog:
    """Frames in arrival order, one entry per frame in each list.

    Attributes
    ----------
    timestamps : list of float
        Frame time, s (simulation time on an in-process lockstep bus).
    ids : list of int
        Arbitration IDs.
    flags : list of int
        ``FLAG_*`` bits: extended ID, remote, error, FD, BRS, ESI, received.
    dlcs : list of int
        Data length codes as the frames carry them.
    channels : list
        The channel each frame was received on (:attr:`can.Message.channel`).
    data : bytearray
        The payloads, one after the other; frame ``i`` is ``data[ends[i-1]:ends[i]]``.
    ends : list of int
        End offset of each payload in :attr:`data`.
    """

    def __init__(self) -> None:
        self.timestamps: list[float] = []
        self.ids: list[int] = []
        self.flags: list[int] = []
        self.dlcs: list[int] = []
        self.channels: list[Any] = []
        self.data = bytearray()
        self.ends: list[int] = []

    def __len__(self) -> int:
        return len(self.ends)  # the field written last: a frame is whole once it is there

    def trim(self) -> None:
        """Drop a frame whose recording was cut short: an interruption (Ctrl-C in the Python
        source) between two of its fields leaves it in some lists only. The frames whose end
        offset was written are whole and stay."""
        n = len(self.ends)
        for lst in (self.timestamps, self.ids, self.flags, self.dlcs, self.channels):
            if len(lst) > n:
                del lst[n:]
        end = self.ends[-1] if n else 0
        if len(self.data) > end:
            del self.data[end:]

    def add(self, msg: can.Message, timestamp_s: float, channel: Any, is_rx: bool) -> None:
        """Append ``msg`` as the receiver on ``channel`` got it at ``timestamp_s`` (s)."""
        self.timestamps.append(timestamp_s)
        self.ids.append(msg.arbitration_id)
        self.flags.append(frame_flags(msg, is_rx))
        self.dlcs.append(msg.dlc)
        self.channels.append(channel)
        self.data += msg.data
        self.ends.append(len(self.data))

    def add_data(self, can_id: int, data: bytes, timestamp_s: float, channel: Any,
                 is_rx: bool) -> None:
        """Append a classic data frame (11-bit ``can_id``, ``data`` of up to 8 bytes) as
        the receiver on ``channel`` got it at ``timestamp_s`` (s): the same entry as
        :meth:`add` makes for the :class:`can.Message` of that frame."""
        self.timestamps.append(timestamp_s)
        self.ids.append(can_id)
        self.flags.append(FLAG_RX if is_rx else 0)
        self.dlcs.append(len(data))
        self.channels.append(channel)
        self.data += data
        self.ends.append(len(self.data))

    def add_fields(self, can_id: int, data: bytes, timestamp_s: float, flags: int,
                   channel: Any, dlc: int) -> None:
        """Append a frame given by its fields: ``flags`` as :attr:`flags` (with
        :data:`FLAG_RX` for a received frame), ``dlc`` as :attr:`dlcs`."""
        self.timestamps.append(timestamp_s)
        self.ids.append(can_id)
        self.flags.append(flags)
        self.dlcs.append(dlc)
        self.channels.append(channel)
        self.data += data
        self.ends.append(len(self.data))

    def add_received(self, msg: can.Message) -> None:
        """Append a frame as :meth:`can.BusABC.recv` returned it."""
        self.add(msg, msg.timestamp, msg.channel, msg.is_rx)

    def extend(self, other: FrameLog) -> None:
        """Append every (whole) frame of ``other``, in order."""
        other.trim()
        self.trim()
        base = len(self.data)
        self.timestamps.extend(other.timestamps)
        self.ids.extend(other.ids)
        self.flags.extend(other.flags)
        self.dlcs.extend(other.dlcs)
        self.channels.extend(other.channels)
        self.data += other.data
        if base:
            self.ends.extend([base + e for e in other.ends])
        else:
            self.ends.extend(other.ends)

    def payloads(self) -> list[bytes]:
        """The data bytes of every (whole) frame, in order."""
        self.trim()
        out: list[bytes] = []
        start = 0
        data = self.data
        for end in self.ends:
            out.append(bytes(data[start:end]))
            start = end
        return out

    def payload(self, i: int) -> bytes:
        """The data bytes of frame ``i``."""
        start = self.ends[i - 1] if i else 0
        return bytes(self.data[start:self.ends[i]])

    def message(self, i: int) -> can.Message:
        """Frame ``i`` as the :class:`can.Message` the receiver got (its own object)."""
        flags = self.flags[i]
        start = self.ends[i - 1] if i else 0
        msg = _new_message(can.Message)
        msg.timestamp = self.timestamps[i]
        msg.arbitration_id = self.ids[i]
        msg.is_extended_id = bool(flags & FLAG_EXTENDED)
        msg.is_remote_frame = bool(flags & FLAG_REMOTE)
        msg.is_error_frame = bool(flags & FLAG_ERROR)
        msg.channel = self.channels[i]
        msg.dlc = self.dlcs[i]
        msg.data = self.data[start:self.ends[i]]
        msg.is_fd = bool(flags & FLAG_FD)
        msg.is_rx = bool(flags & FLAG_RX)
        msg.bitrate_switch = bool(flags & FLAG_BRS)
        msg.error_state_indicator = bool(flags & FLAG_ESI)
        return msg

    def clear(self) -> None:
        """Forget every frame (the lists are emptied in place)."""
        self.timestamps.clear()
        self.ids.clear()
        self.flags.clear()
        self.dlcs.clear()
        self.channels.clear()
        self.data.clear()
        self.ends.clear()


def _channel_text(channel: Any, default: str) -> str:
    """The channel column of a candump line, as python-can's writer derives it."""
    if channel is None:
        channel = default
    if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
        return f"can{channel}"
    return str(channel)


class CandumpWriter:
    """Writes a :class:`FrameLog` as a candump ``-L`` style ``.log`` trace.

    The lines are those python-can's :class:`~can.io.canutils.CanutilsLogWriter` writes for
    the same frames, byte for byte (the tests compare the two files), including its
    timestamp rule: a frame stamped earlier than the trace's first frame (the SDO frames of
    a bring-up carry time 0) is written at the first frame's time. python-can's reader
    (:class:`can.LogReader`) reads it back. Formatting a cycle's frames in one compiled
    loop and writing them with one call is what makes it cheaper than the listener.

    Parameters
    ----------
    path : Path or str
        The trace file (truncated).
    channel : str
        Channel written for frames without one (python-can's default, ``vcan0``).

    Attributes
    ----------
    file
        The open text file (one :meth:`write` per :meth:`write_log`).
    """

    def __init__(self, path: Path | str, channel: str = "vcan0") -> None:
        self.file: Any = open(path, "w", encoding=locale.getpreferredencoding(False))  # noqa: SIM115
        self.channel = channel
        self._first_s = 0.0
        self._started = False
        self._channel_of: Any = _NO_CHANNEL  # the last frame's channel, and its text
        self._channel_str = ""
        self._head_s = 0.0
        self._head = ""
        self._id_text: dict[int, str] = {}  # the ID column by ID (and extended flag)

    def write_log(self, log: FrameLog) -> None:
        """Append every frame of ``log`` to the file.

        Raises
        ------
        OSError
            When the file cannot be written (e.g. no space left on device).
        """
        log.trim()
        n = len(log.ids)
        if n == 0:
            return
        if not self._started:
            self._started = True
            self._first_s = log.timestamps[0]
        first = self._first_s
        parts: list[str] = []
        hex_all = log.data.hex().upper()  # one conversion per call; sliced per frame
        ids = log.ids
        start = 0
        for i in range(n):
            t = log.timestamps[i]
            t = max(t, first)
            ch = log.channels[i]
            if ch is not self._channel_of or t != self._head_s:
                # frames of one cycle share their time: the line head is formatted once
                if ch is not self._channel_of:
                    self._channel_of = ch
                    self._channel_str = _channel_text(ch, self.channel)
                self._head_s = t
                self._head = f"({t:f}) {self._channel_str} "
            parts.append(self._head)
            flags = log.flags[i]
            end = log.ends[i]
            if flags & FLAG_ERROR:
                parts.append(_ERROR_ID)
                eol = "\n"
            else:
                key = ids[i] | ((flags & FLAG_EXTENDED) << 32)
                id_text = self._id_text.get(key)
                if id_text is None:
                    id_text = (f"{ids[i]:08X}#" if flags & FLAG_EXTENDED
                               else f"{ids[i]:03X}#")
                    self._id_text[key] = id_text
                parts.append(id_text)
                eol = " R\n" if flags & FLAG_RX else " T\n"
            if flags & FLAG_REMOTE:
                parts.append("R")
            else:
                if flags & FLAG_FD:
                    fd_flags = (CANFD_BRS if flags & FLAG_BRS else 0) | (
                        CANFD_ESI if flags & FLAG_ESI else 0)
                    parts.append(f"#{fd_flags:X}")
                parts.append(hex_all[2 * start:2 * end])
            parts.append(eol)
            start = end
        self.file.write("".join(parts))

    def stop(self) -> None:
        """Close the file."""
        self.file.close()
