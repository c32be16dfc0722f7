"""The in-process CAN bus of lockstep runs: :class:`FastVirtualBus` (opened by
:func:`drivers.bus.open_bus` for ``virtual`` specs; see there).

It is a :class:`~can.interfaces.virtual.VirtualBus` that shares python-can's channel
registry. Between two fast buses a frame travels as a :data:`~drivers.frame_records.FrameRecord`
(one shared tuple instead of a :class:`can.Message` per receiver, see
:mod:`drivers.frame_records`): the project's nodes send with :meth:`FastVirtualBus.send_record`
and receive with :meth:`FastVirtualBus.recv_record`. python-can's own virtual buses on the
channel, and any caller of :meth:`~FastVirtualBus.recv`, get :class:`can.Message` objects (a
slot-wise copy per receiver instead of python-can's ``copy.deepcopy``). It runs every bus
cycle, so it is one of the modules :mod:`drivers.compiled` compiles.
"""

from __future__ import annotations

import queue
import time
from typing import Any, Final

import can
from can.interfaces.virtual import VirtualBus, channels, channels_lock

from drivers.frame_log import FLAG_RX, FrameLog, frame_flags
from drivers.frame_records import FrameRecord, RecordQueue
from drivers.frames import copy_frame, data_frame

#: The receive queue type that takes records (a module constant: no lookup per frame).
_RECORD_QUEUE: Final = RecordQueue
#: Channel of the embedded default bus ("virtual" without a channel name).
DEFAULT_VIRTUAL_CHANNEL: Final = "cosim"

class FrameTap:
    """A receive queue on a virtual channel that records frames for a trace.

    It stands in the channel's list of receive queues like any peer's queue, so every sender
    on the channel delivers to it: :class:`FastVirtualBus` appends the frame record it
    shares with the other receivers (:meth:`add_record`: one list append, no copy, no
    queue), python-can's own :class:`~can.interfaces.virtual.VirtualBus` puts its copy
    (:meth:`put`), whose fields are captured at once. Nothing is ever received from it: the
    reader :meth:`take` s the frames as a :class:`FrameLog`, in arrival order.

    Every frame is one list append of a whole tuple, so a frame is recorded whole or not at
    all, and senders in other threads (a machine served in real time) need no lock: the
    reader takes the frames recorded so far by slicing them off the front of the list, and a
    frame appended meanwhile stays for the next :meth:`take` (list operations are atomic
    under the GIL).

    Parameters
    ----------
    channel : Hashable, optional
        The channel the tap sits on: the channel of the records :meth:`add_record` takes.
    """

    def __init__(self, channel: Any = None) -> None:
        self.channel = channel
        # The frames as FrameLog.items holds them.
        self._items: list[tuple[Any, ...]] = []
        self._spare: FrameLog | None = FrameLog(channel)

    def add_record(self, record: FrameRecord) -> None:
        """Record a classic data frame of a sender on :attr:`channel`, as a receiver gets
        it (the record is shared, not copied: it cannot change)."""
        self._items.append(record)

    def add(self, msg: can.Message, timestamp_s: float, channel: Any, is_rx: bool) -> None:
        """Record ``msg`` as a receiver on ``channel`` gets it at ``timestamp_s`` (s); its
        fields are read now (the sender may reuse ``msg``)."""
        self._items.append((msg.arbitration_id, bytes(msg.data), timestamp_s,
                            frame_flags(msg, is_rx), channel, msg.dlc))

    def add_data(self, can_id: int, data: bytes, timestamp_s: float, channel: Any,
                 is_rx: bool) -> None:
        """Record a classic data frame as a receiver on ``channel`` gets it at
        ``timestamp_s`` (s)."""
        self._items.append((can_id, bytes(data), timestamp_s, FLAG_RX if is_rx else 0,
                            channel, len(data)))

    def put(self, msg: can.Message, block: bool = True, timeout: float | None = None) -> None:
        """Record a peer's copy of a frame (its timestamp and channel as the peer set them)."""
        self.add(msg, msg.timestamp, msg.channel, True)

    def take(self) -> FrameLog:
        """The frames recorded since the last call, in order; hand the log back with
        :meth:`recycle` once it is read."""
        items = self._items
        n = len(items)
        log = self._spare if self._spare is not None else FrameLog(self.channel)
        self._spare = None
        log.channel = self.channel
        log.items = items[:n]
        del items[:n]  # a frame a sender appended after the slice stays for the next take
        return log

    def pending(self) -> int:
        """Frames recorded and not yet taken."""
        return len(self._items)

    def recycle(self, log: FrameLog) -> None:
        """Give a log :meth:`take` returned back, to be reused (it is emptied)."""
        log.clear()
        self._spare = log

    def get(self, block: bool = True, timeout: float | None = None) -> can.Message:
        """Nothing to receive: always raises :class:`queue.Empty` (read :meth:`take`)."""
        raise queue.Empty

    def get_nowait(self) -> can.Message:
        """Nothing to receive: always raises :class:`queue.Empty` (read :meth:`take`)."""
        raise queue.Empty

    def qsize(self) -> int:
        """0: the frames are taken with :meth:`take`."""
        return 0

    def empty(self) -> bool:
        """True: the frames are taken with :meth:`take`."""
        return True


class RecordPort:
    """The frame-record side of one :class:`FastVirtualBus`: what its senders and receivers
    touch every cycle, in one compiled object.

    A node on the in-process bus sends and receives through its bus's port
    (:attr:`FastVirtualBus.record_port`): a compiled object whose fields are read directly,
    where each attribute of the bus itself (a python-can class) is a dictionary lookup. The
    bus keeps the port's fields current (its receive queue, open state, filters and
    options are properties that live here).

    Parameters
    ----------
    bus : FastVirtualBus
        The bus whose port this is (for the receives it cannot do alone: with a timeout or
        with filters).
    """

    def __init__(self, bus: Any) -> None:
        self.bus = bus
        self.open = False
        self.queue: Any = None
        self.channel: list[Any] = []
        self.channel_id: Any = None
        self.filters: Any = None
        self.preserve_timestamps = False
        self.receive_own_messages = False

    def send(self, can_id: int, data: bytes, timestamp_s: float,
             timeout: float | None = None) -> None:
        """:meth:`FastVirtualBus.send_record` (see there)."""
        if not self.open:
            self.bus._check_if_open()
        timestamp = timestamp_s if self.preserve_timestamps else time.time()
        own = self.queue
        all_sent = True
        record: FrameRecord = (can_id, data, timestamp, FLAG_RX)
        channel = self.channel
        # The recorders first: a frame is in the trace before any receiver can answer it (a
        # drive served in another thread may answer before the loop below has ended).
        for bus_queue in channel:
            if isinstance(bus_queue, FrameTap):
                if bus_queue is not own:
                    bus_queue.add_record(record)
                elif self.receive_own_messages:
                    bus_queue.add_data(can_id, data, timestamp, self.channel_id, False)
        for bus_queue in channel:
            if bus_queue is own:
                if not self.receive_own_messages:
                    continue
                is_rx = False
            else:
                is_rx = True
            item: Any
            if isinstance(bus_queue, _RECORD_QUEUE):
                item = record if is_rx else (can_id, data, timestamp, 0)
            elif isinstance(bus_queue, FrameTap):
                continue  # recorded above
            else:
                item = data_frame(can_id, data, timestamp, self.channel_id, is_rx)
            try:
                bus_queue.put(item, True, timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")

    def poll(self) -> Any:
        """The next item of the receive queue without waiting, or None (queue items are
        never None)."""
        rx = self.queue
        if rx.empty():  # the usual end of a poll: no exception raised and caught
            return None
        try:
            return rx.get_nowait()
        except queue.Empty:
            return None

    def recv(self, timeout: float | None = None) -> FrameRecord | None:
        """:meth:`FastVirtualBus.recv_record` (see there)."""
        item: Any
        if timeout == 0 and self.filters is None and self.open:
            item = self.poll()
        else:
            item = self.bus.recv(timeout)
        if item is None:
            return None
        if isinstance(item, tuple):
            record: FrameRecord = item
            return record
        msg: can.Message = item
        return (msg.arbitration_id, bytes(msg.data), msg.timestamp, frame_flags(msg, msg.is_rx))


class FastVirtualBus(VirtualBus):
    """In-process virtual CAN bus with a slot-wise copy per receiver instead of a deep copy.

    Interoperates with python-can's :class:`~can.interfaces.virtual.VirtualBus`: both register
    their receive queues in the same module-level channel registry, so frames flow both ways.

    Parameters
    ----------
    channel : Hashable
        Channel identifier; buses on the same channel see each other's frames.
    receive_own_messages : bool
        Also deliver sent frames to this bus's own queue.
    rx_queue_size : int
        0 for an unbounded queue (a :class:`~drivers.frame_records.RecordQueue`, which
        takes frame records); otherwise a bounded :class:`queue.Queue` of
        :class:`can.Message` (python-can semantics: a full queue raises on send).
    preserve_timestamps : bool
        Keep the sender's :attr:`can.Message.timestamp` (simulation time in lockstep)
        instead of stamping the wall clock.
    **kwargs
        Passed to :class:`can.BusABC` (e.g. ``can_filters``).
    """

    def __init__(
        self,
        channel: Any = DEFAULT_VIRTUAL_CHANNEL,
        receive_own_messages: bool = False,
        rx_queue_size: int = 0,
        preserve_timestamps: bool = False,
        protocol: can.CanProtocol = can.CanProtocol.CAN_20,
        **kwargs: Any,
    ) -> None:
        # VirtualBus.__init__ is not called: it would register a queue.Queue, and swapping it
        # afterwards could lose a frame a peer sends in between. The attributes set here are
        # exactly those of VirtualBus (python-can 4.6.1), so its shutdown() works unchanged;
        # those a cycle reads live in the record port (properties below), made first since
        # BusABC.__init__ sets the filters.
        self.record_port = RecordPort(self)
        can.BusABC.__init__(
            self, channel=channel, receive_own_messages=receive_own_messages, **kwargs
        )
        self.channel_id = channel
        self._can_protocol = protocol
        self.channel_info = f"Fast virtual bus channel {self.channel_id}"
        self.receive_own_messages = receive_own_messages
        self.preserve_timestamps = preserve_timestamps
        self._open = True
        rx: RecordQueue | queue.Queue[can.Message]
        rx = RecordQueue() if rx_queue_size == 0 else queue.Queue(rx_queue_size)
        with channels_lock:
            self.channel = channels.setdefault(self.channel_id, [])
            self.record_port.channel = self.channel
            self.record_port.channel_id = self.channel_id
            self.queue = rx
            self.channel.append(self.queue)

    # The attributes a cycle reads, kept in the record port (python-can's code sets and reads
    # them as attributes of the bus: BusABC the filters, VirtualBus.shutdown the open state).

    @property
    def queue(self) -> Any:  # type: ignore[override]
        """The receive queue (a :class:`~drivers.frame_records.RecordQueue`, a bounded
        :class:`queue.Queue`, or the :class:`FrameTap` of a recording bus)."""
        return self.record_port.queue

    @queue.setter
    def queue(self, value: Any) -> None:
        self.record_port.queue = value

    @property
    def _open(self) -> bool:  # type: ignore[override]
        return self.record_port.open

    @_open.setter
    def _open(self, value: bool) -> None:
        self.record_port.open = value

    @property
    def _filters(self) -> Any:  # type: ignore[override]
        return self.record_port.filters

    @_filters.setter
    def _filters(self, value: Any) -> None:
        self.record_port.filters = value

    @property
    def preserve_timestamps(self) -> bool:  # type: ignore[override]
        """Keep the sender's timestamps (simulation time in lockstep)."""
        return self.record_port.preserve_timestamps

    @preserve_timestamps.setter
    def preserve_timestamps(self, value: bool) -> None:
        self.record_port.preserve_timestamps = value

    @property
    def receive_own_messages(self) -> bool:  # type: ignore[override]
        """Also deliver sent frames to this bus's own queue."""
        return self.record_port.receive_own_messages

    @receive_own_messages.setter
    def receive_own_messages(self, value: bool) -> None:
        self.record_port.receive_own_messages = value

    def record(self) -> FrameTap:
        """Make this bus a listen-only recorder: every frame on the channel from now on goes
        to the returned :class:`FrameTap` (in place of this bus's receive queue), the frames
        already queued first. :meth:`recv` then returns None."""
        with channels_lock:
            old = self.queue
            tap = FrameTap(self.channel_id)
            try:
                self.channel[self.channel.index(old)] = tap  # type: ignore[call-overload]
            except ValueError:
                pass  # not on the channel (taken off by a benchmark): stays off
            self.queue = tap  # type: ignore[assignment]
        while True:
            try:
                item = old.get_nowait()
            except queue.Empty:
                break
            if isinstance(item, tuple):
                can_id, data, t, flags = item
                tap.add_data(can_id, data, t, self.channel_id, bool(flags & FLAG_RX))
            else:
                tap.add(item, item.timestamp, item.channel, item.is_rx)
        return tap

    def _message(self, item: Any) -> can.Message:
        """A queue item as :class:`can.Message` (a record becomes a new one)."""
        if isinstance(item, tuple):
            can_id, data, t, flags = item
            return data_frame(can_id, data, t, self.channel_id, bool(flags & FLAG_RX))
        msg: can.Message = item
        return msg

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """python-can's receive hook (:meth:`can.BusABC.recv`): one queue item as a
        :class:`can.Message`."""
        self._check_if_open()
        try:
            item = self.queue.get(True, timeout)
        except queue.Empty:
            return None, False
        return self._message(item), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Receive a frame; ``timeout=0`` is the lockstep poll.

        Same contract as :meth:`can.BusABC.recv`. The non-blocking poll of an unfiltered bus
        (every cycle of the lockstep loop ends with one) takes the queue directly instead of
        BusABC's timing loop, filter check and debug log: about 1 µs less per call.
        """
        if timeout == 0 and self._filters is None and self._open:
            item = self.record_port.poll()
            return None if item is None else self._message(item)
        return super().recv(timeout)

    def recv_record(self, timeout: float | None = None) -> FrameRecord | None:
        """Receive a frame as a :data:`~drivers.frame_records.FrameRecord`; ``timeout=0``
        is the lockstep poll.

        The same frames in the same order as :meth:`recv` (filters and timeout alike); a
        frame from python-can's own virtual bus is turned into a record. A node that polls
        every cycle calls :meth:`RecordPort.recv` of :attr:`record_port` directly.
        """
        return self.record_port.recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver ``msg`` to every other bus on the channel (and to this one when
        ``receive_own_messages``).

        A classic data frame (an 11-bit data frame whose DLC is its length) goes as
        :meth:`send_record` sends it: fast buses share a record of it. Any other frame
        reaches every receiver as its own copy of ``msg``. The sender may reuse ``msg``
        afterwards.

        Raises
        ------
        can.CanOperationError
            If the bus is closed or a bounded receive queue is full.
        """
        if not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame
                or msg.is_fd) and msg.dlc == len(msg.data):
            self.send_record(msg.arbitration_id, bytes(msg.data), msg.timestamp, timeout)
            return
        if not self._open:
            self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        own = self.queue
        all_sent = True
        channel = self.channel
        for bus_queue in channel:  # the recorders first (see RecordPort.send): the fields
            if isinstance(bus_queue, FrameTap) and (bus_queue is not own
                                                    or self.receive_own_messages):
                bus_queue.add(msg, timestamp, self.channel_id, bus_queue is not own)
        for bus_queue in channel:
            if bus_queue is own and not self.receive_own_messages:
                continue
            is_rx = bus_queue is not own
            if isinstance(bus_queue, FrameTap):
                continue
            try:
                bus_queue.put(copy_frame(msg, timestamp, self.channel_id, is_rx), True, timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")

    def send_record(self, can_id: int, data: bytes, timestamp_s: float,
                    timeout: float | None = None) -> None:
        """Send a classic data frame: 11-bit ``can_id`` and ``data`` (up to 8 bytes), stamped
        ``timestamp_s`` (s) when the bus preserves timestamps.

        The same frame on the channel as :meth:`send` of the :class:`can.Message` with these
        fields: fast buses share one record of it, python-can's virtual buses each get a
        :class:`can.Message`, a recorder its fields. ``timeout`` (s) bounds the wait for
        room in a bounded receive queue, as in :meth:`send`.

        A node that sends every cycle calls :meth:`RecordPort.send` of :attr:`record_port`
        directly.

        Raises
        ------
        can.CanOperationError
            If the bus is closed or a bounded receive queue is full.
        """
        self.record_port.send(can_id, data, timestamp_s, timeout)
