"""A compact log of the frames on a bus, filled as they are sent and emptied every cycle.

A bus trace used to receive every frame as one more :class:`can.Message` copy in one more
receive queue, and to hand each to python-can's writer and the bus-load meter one by one.
:class:`FrameLog` holds one tuple per frame instead: the in-process bus's recorder keeps the
very record the sender shares with every receiver (:class:`drivers.virtual_bus.FrameTap`,
no copy, no queue), a kernel or hardware bus's frames are added from
:meth:`can.BusABC.recv` (:meth:`FrameLog.add`), and once per drain its consumers read it
whole:

* :class:`CandumpWriter`, the ``.log`` trace (byte for byte what python-can's
  :class:`~can.io.canutils.CanutilsLogWriter` writes for the same frames);
* :meth:`drivers.bus_load_meter.BusLoadMeter.count_log`;
* anything else that wants :class:`can.Message` objects gets them from
  :meth:`FrameLog.message`.

A frame is one tuple appended to a list: it is in the log whole or not at all, also when a
run is interrupted, and senders in other threads need no lock.

It runs every bus cycle, so :mod:`drivers.compiled` compiles it.
"""

from __future__ import annotations

import locale
from pathlib import Path
from typing import Any, Final

import can
from can.io.canutils import CAN_ERR_BUSERROR, CAN_ERR_FLAG, CANFD_BRS, CANFD_ESI

#: :attr:`FrameLog.flags` bits.
FLAG_EXTENDED: Final = 1
FLAG_REMOTE: Final = 2
FLAG_ERROR: Final = 4
FLAG_FD: Final = 8
FLAG_BRS: Final = 16
FLAG_ESI: Final = 32
FLAG_RX: Final = 64

_new_message = can.Message.__new__
#: The ID column of an error frame (python-can's).
_ERROR_ID: Final = f"{CAN_ERR_FLAG | CAN_ERR_BUSERROR:08X}#"
#: The flags whose frames :meth:`CandumpWriter._special` formats.
_SPECIAL: Final = FLAG_EXTENDED | FLAG_REMOTE | FLAG_ERROR | FLAG_FD
#: Stands for "no frame yet" where None is a frame's channel.
_NO_CHANNEL: Final = object()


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
    """Frames in arrival order, one tuple per frame.

    Parameters
    ----------
    channel : Hashable, optional
        The channel of the frames given as bare records.

    Attributes
    ----------
    items : list of tuple
        The frames: a :data:`~drivers.frame_records.FrameRecord` ``(can_id, data,
        timestamp_s, flags)`` of a classic data frame on :attr:`channel` (its DLC is its
        length), or ``(can_id, data, timestamp_s, flags, channel, dlc)`` for any frame.
        ``flags`` are the ``FLAG_*`` bits: extended ID, remote, error, FD, BRS, ESI,
        received.
    channel : Hashable
        See above.
    """

    def __init__(self, channel: Any = None) -> None:
        self.items: list[tuple[Any, ...]] = []
        self.channel = channel

    def __len__(self) -> int:
        return len(self.items)

    def add(self, msg: can.Message, timestamp_s: float, channel: Any, is_rx: bool) -> None:
        """Append ``msg`` as the receiver on ``channel`` got it at ``timestamp_s`` (s)."""
        self.items.append((msg.arbitration_id, bytes(msg.data), timestamp_s,
                           frame_flags(msg, is_rx), channel, msg.dlc))

    def add_data(self, can_id: int, data: bytes, timestamp_s: float, channel: Any,
                 is_rx: bool) -> None:
        """Append a classic data frame (11-bit ``can_id``, ``data`` of up to 8 bytes) as
        the receiver on ``channel`` got it at ``timestamp_s`` (s): the same entry as
        :meth:`add` makes for the :class:`can.Message` of that frame."""
        self.items.append((can_id, bytes(data), timestamp_s, FLAG_RX if is_rx else 0,
                           channel, len(data)))

    def add_fields(self, can_id: int, data: bytes, timestamp_s: float, flags: int,
                   channel: Any, dlc: int) -> None:
        """Append a frame given by its fields: ``flags`` as in :attr:`items` (with
        :data:`FLAG_RX` for a received frame)."""
        self.items.append((can_id, bytes(data), timestamp_s, flags, channel, dlc))

    def add_received(self, msg: can.Message) -> None:
        """Append a frame as :meth:`can.BusABC.recv` returned it."""
        self.add(msg, msg.timestamp, msg.channel, msg.is_rx)

    def extend(self, other: FrameLog) -> None:
        """Append every frame of ``other``, in order."""
        if other.channel == self.channel:
            self.items.extend(other.items)
            return
        channel = other.channel
        for item in other.items:
            if len(item) == 4:
                data = item[1]
                self.items.append((item[0], data, item[2], item[3], channel, len(data)))
            else:
                self.items.append(item)

    def field(self, i: int) -> tuple[int, bytes, float, int, Any, int]:
        """Frame ``i`` as ``(can_id, data, timestamp_s, flags, channel, dlc)``."""
        item = self.items[i]
        if len(item) == 4:
            data = item[1]
            return item[0], data, item[2], item[3], self.channel, len(data)
        return item[0], item[1], item[2], item[3], item[4], item[5]

    @property
    def ids(self) -> list[int]:
        """The arbitration ID of every frame."""
        return [item[0] for item in self.items]

    @property
    def timestamps(self) -> list[float]:
        """The time of every frame, s (simulation time on an in-process lockstep bus)."""
        return [item[2] for item in self.items]

    @property
    def flags(self) -> list[int]:
        """The ``FLAG_*`` bits of every frame."""
        return [item[3] for item in self.items]

    @property
    def dlcs(self) -> list[int]:
        """The data length code of every frame, as the frames carry it."""
        return [self.field(i)[5] for i in range(len(self.items))]

    @property
    def channels(self) -> list[Any]:
        """The channel every frame was received on (:attr:`can.Message.channel`)."""
        return [self.field(i)[4] for i in range(len(self.items))]

    @property
    def data(self) -> bytes:
        """The payloads, one after the other; frame ``i`` is ``data[ends[i-1]:ends[i]]``."""
        return b"".join([item[1] for item in self.items])

    @property
    def ends(self) -> list[int]:
        """End offset of each payload in :attr:`data`."""
        out: list[int] = []
        end = 0
        for item in self.items:
            end += len(item[1])
            out.append(end)
        return out

    def payloads(self) -> list[bytes]:
        """The data bytes of every frame, in order."""
        return [bytes(item[1]) for item in self.items]

    def payload(self, i: int) -> bytes:
        """The data bytes of frame ``i``."""
        return bytes(self.items[i][1])

    def message(self, i: int) -> can.Message:
        """Frame ``i`` as the :class:`can.Message` the receiver got (its own object)."""
        can_id, data, timestamp, flags, channel, dlc = self.field(i)
        msg = _new_message(can.Message)
        msg.timestamp = timestamp
        msg.arbitration_id = can_id
        msg.is_extended_id = bool(flags & FLAG_EXTENDED)
        msg.is_remote_frame = bool(flags & FLAG_REMOTE)
        msg.is_error_frame = bool(flags & FLAG_ERROR)
        msg.channel = channel
        msg.dlc = dlc
        msg.data = bytearray(data)
        msg.is_fd = bool(flags & FLAG_FD)
        msg.is_rx = bool(flags & FLAG_RX)
        msg.bitrate_switch = bool(flags & FLAG_BRS)
        msg.error_state_indicator = bool(flags & FLAG_ESI)
        return msg

    def clear(self) -> None:
        """Forget every frame (the list is emptied in place)."""
        self.items.clear()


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
        self._id_text: dict[int, str] = {}  # the ID column of a classic frame, by ID

    def write_log(self, log: FrameLog) -> None:
        """Append every frame of ``log`` to the file.

        Raises
        ------
        OSError
            When the file cannot be written (e.g. no space left on device).
        """
        items = log.items
        n = len(items)
        if n == 0:
            return
        if not self._started:
            self._started = True
            self._first_s = float(items[0][2])
        first = self._first_s
        log_channel = log.channel
        parts: list[str] = []
        for k in range(n):
            item = items[k]
            can_id: int = item[0]
            data: bytes = item[1]
            t: float = item[2]
            flags: int = item[3]
            ch = log_channel if len(item) == 4 else item[4]
            t = max(t, first)
            if ch is not self._channel_of or t != self._head_s:
                # frames of one cycle share their time: the line head is formatted once
                if ch is not self._channel_of:
                    self._channel_of = ch
                    self._channel_str = _channel_text(ch, self.channel)
                self._head_s = t
                self._head = f"({t:f}) {self._channel_str} "
            parts.append(self._head)
            if flags & _SPECIAL:
                parts.append(self._special(can_id, data, flags))
                continue
            id_text = self._id_text.get(can_id)
            if id_text is None:
                id_text = f"{can_id:03X}#"
                self._id_text[can_id] = id_text
            parts.append(id_text)
            parts.append(data.hex().upper())
            parts.append(" R\n" if flags & FLAG_RX else " T\n")
        self.file.write("".join(parts))

    def _special(self, can_id: int, data: bytes, flags: int) -> str:
        """The line of an extended, remote, error or FD frame, after its head."""
        if flags & FLAG_ERROR:
            text = _ERROR_ID
            eol = "\n"
        else:
            text = f"{can_id:08X}#" if flags & FLAG_EXTENDED else f"{can_id:03X}#"
            eol = " R\n" if flags & FLAG_RX else " T\n"
        if flags & FLAG_REMOTE:
            return text + "R" + eol
        if flags & FLAG_FD:
            fd_flags = (CANFD_BRS if flags & FLAG_BRS else 0) | (
                CANFD_ESI if flags & FLAG_ESI else 0)
            text += f"#{fd_flags:X}"
        return text + data.hex().upper() + eol

    def stop(self) -> None:
        """Close the file."""
        self.file.close()
