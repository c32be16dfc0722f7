"""Bus factory (drivers.bus): spec parsing, FastVirtualBus, and a reusable bus contract.

``BusContract`` holds the behaviour every bus backend must show; tests/vcan/ subclasses it
with ``make_bus`` returning ``open_bus("socketcan:vcan0")``.
"""

from __future__ import annotations

import itertools
import time

import can
import pytest
from can.interfaces.virtual import VirtualBus

from drivers.bus import (
    DEFAULT_BITRATE,
    DEFAULT_VIRTUAL_CHANNEL,
    BusSpec,
    FastVirtualBus,
    open_bus,
)
from drivers.errors import BusConfigError, DriversError
from drivers.frame_log import FLAG_RX
from drivers.frame_records import RecordQueue

_channels = itertools.count()


def _unique_channel(prefix: str) -> str:
    return f"{prefix}-{next(_channels)}-{time.monotonic_ns()}"


class BusContract:
    """Behaviour shared by every bus backend. Subclasses implement :meth:`make_bus`, which
    opens one more endpoint on the same (per-test) channel."""

    #: The backend keeps sender timestamps (in-process buses in lockstep).
    keeps_sender_timestamps = True
    #: Seconds to wait for a frame that must arrive.
    wait_s = 1.0

    def make_bus(self, channel: str, **kw: object) -> can.BusABC:
        raise NotImplementedError

    @pytest.fixture
    def channel(self) -> str:
        return _unique_channel(type(self).__name__)

    @pytest.fixture
    def pair(self, channel: str):
        a = self.make_bus(channel, preserve_timestamps=True)
        b = self.make_bus(channel, preserve_timestamps=True)
        yield a, b
        a.shutdown()
        b.shutdown()

    def test_classic_frame_arrives_unchanged(self, pair) -> None:
        a, b = pair
        a.send(can.Message(arbitration_id=0x203, is_extended_id=False, data=b"\x0f\x00\x01\x02"))
        msg = b.recv(self.wait_s)
        assert msg is not None
        assert (msg.arbitration_id, msg.is_extended_id, msg.dlc) == (0x203, False, 4)
        assert bytes(msg.data) == b"\x0f\x00\x01\x02"
        assert not msg.is_remote_frame and not msg.is_error_frame

    def test_both_directions(self, pair) -> None:
        a, b = pair
        a.send(can.Message(arbitration_id=0x080, is_extended_id=False, data=b""))
        b.send(can.Message(arbitration_id=0x183, is_extended_id=False, data=bytes(range(8))))
        got_b = b.recv(self.wait_s)
        got_a = a.recv(self.wait_s)
        assert got_b is not None and got_b.arbitration_id == 0x080 and got_b.dlc == 0
        assert got_a is not None and bytes(got_a.data) == bytes(range(8))

    def test_extended_and_remote_frames(self, pair) -> None:
        a, b = pair
        a.send(can.Message(arbitration_id=0x1ABCDE0, is_extended_id=True, data=b"\x01"))
        a.send(can.Message(arbitration_id=0x183, is_extended_id=False, is_remote_frame=True, dlc=8))
        ext, rtr = b.recv(self.wait_s), b.recv(self.wait_s)
        assert ext is not None and ext.is_extended_id and ext.arbitration_id == 0x1ABCDE0
        assert rtr is not None and rtr.is_remote_frame and rtr.dlc == 8

    def test_order_is_preserved(self, pair) -> None:
        a, b = pair
        for i in range(50):
            a.send(can.Message(arbitration_id=0x100 + i, is_extended_id=False, data=bytes((i,))))
        received = [b.recv(self.wait_s) for _ in range(50)]
        assert [m.arbitration_id for m in received if m] == [0x100 + i for i in range(50)]

    def test_own_frames_not_received_by_default(self, pair) -> None:
        a, b = pair
        a.send(can.Message(arbitration_id=0x555, is_extended_id=False, data=b"\x01"))
        assert b.recv(self.wait_s) is not None
        assert a.recv(0.05) is None

    def test_receive_own_messages(self, channel: str) -> None:
        a = self.make_bus(channel, receive_own_messages=True)
        try:
            a.send(can.Message(arbitration_id=0x556, is_extended_id=False, data=b"\x02"))
            echo = a.recv(self.wait_s)
            assert echo is not None and echo.arbitration_id == 0x556
        finally:
            a.shutdown()

    def test_recv_zero_timeout_returns_none_at_once(self, pair) -> None:
        _, b = pair
        t0 = time.perf_counter()
        assert b.recv(0.0) is None
        assert time.perf_counter() - t0 < 0.05

    def test_sender_timestamp_preserved(self, pair) -> None:
        if not self.keeps_sender_timestamps:
            pytest.skip("backend stamps frames on reception")
        a, b = pair
        a.send(can.Message(arbitration_id=0x080, is_extended_id=False, timestamp=12.345))
        msg = b.recv(self.wait_s)
        assert msg is not None and msg.timestamp == 12.345


class TestFastVirtualContract(BusContract):
    def make_bus(self, channel: str, **kw: object) -> can.BusABC:
        bus = open_bus(f"virtual:{channel}", **kw)  # type: ignore[arg-type]
        assert type(bus) is FastVirtualBus
        return bus


class TestPlainVirtualContract(BusContract):
    def make_bus(self, channel: str, **kw: object) -> can.BusABC:
        bus = open_bus(f"virtual:{channel}?copy=1", **kw)  # type: ignore[arg-type]
        assert type(bus) is VirtualBus
        return bus


class TestMixedVirtualContract(BusContract):
    """Every other endpoint is python-can's own VirtualBus opened with can.Bus()."""

    _toggle = itertools.cycle((True, False))

    def make_bus(self, channel: str, **kw: object) -> can.BusABC:
        if next(self._toggle):
            return open_bus(f"virtual:{channel}", **kw)  # type: ignore[arg-type]
        return can.Bus(interface="virtual", channel=channel, ignore_config=True, **kw)


# ---------------------------------------------------------------- spec parsing


@pytest.mark.parametrize(
    ("text", "interface", "channel"),
    [
        ("virtual", "virtual", DEFAULT_VIRTUAL_CHANNEL),
        ("virtual:axis-x", "virtual", "axis-x"),
        ("socketcan:vcan0", "socketcan", "vcan0"),
        ("pcan:PCAN_USBBUS1", "pcan", "PCAN_USBBUS1"),
        ("kvaser:0", "kvaser", 0),
        ("  SocketCAN:can1  ", "socketcan", "can1"),
    ],
)
def test_parse_good_specs(text: str, interface: str, channel: object) -> None:
    spec = BusSpec.parse(text)
    assert (spec.interface, spec.channel) == (interface, channel)
    assert spec.bitrate == DEFAULT_BITRATE == 1_000_000
    assert not spec.fd and not spec.use_config and not spec.deep_copy


def test_parse_options() -> None:
    spec = BusSpec.parse("socketcan:can0?bitrate=500000&fd=1&data_bitrate=2000000")
    assert (spec.bitrate, spec.fd, spec.data_bitrate) == (500_000, True, 2_000_000)
    assert BusSpec.parse("virtual:x?copy=1").deep_copy
    assert BusSpec.parse("socketcan:can0?config=1").use_config
    assert BusSpec.parse("virtual", bitrate=250_000, fd=True).bitrate == 250_000
    # a string option wins over the keyword default
    assert BusSpec.parse("virtual?bitrate=125000", bitrate=250_000).bitrate == 125_000
    assert str(BusSpec.parse("socketcan:can0?fd=1")) == "socketcan:can0?bitrate=1000000&fd=1"


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("", "empty"),
        ("nosuchbus:x", "'nosuchbus'"),
        ("socketcan", "needs a channel"),
        ("socketcan:", "empty channel"),
        ("virtual?bitrate=fast", "bitrate='fast'"),
        ("virtual?speed=1", "'speed'"),
        ("socketcan:can0?bitrate=10", "bitrate=10 "),
        ("virtual?data_bitrate=2000000", "data_bitrate=2000000"),
        ("socketcan:can0?copy=1", "copy=1"),
        ("virtual?fd=maybe", "fd='maybe'"),
    ],
)
def test_parse_bad_specs_name_the_offender(text: str, named: str) -> None:
    with pytest.raises(BusConfigError) as info:
        BusSpec.parse(text)
    assert named in str(info.value)
    assert isinstance(info.value, ValueError) and isinstance(info.value, DriversError)


def test_open_bus_wraps_backend_failures() -> None:
    # A SocketCAN interface that does not exist: the kernel refuses the bind.
    with pytest.raises(BusConfigError, match="no-such-can-if"):
        open_bus("socketcan:no-such-can-if")


def test_open_bus_rejects_non_spec() -> None:
    with pytest.raises(BusConfigError, match="42"):
        open_bus(42)  # type: ignore[arg-type]


# ---------------------------------------------------------------- fast virtual bus


def test_fast_and_plain_virtual_interoperate_with_timestamps() -> None:
    channel = _unique_channel("interop")
    fast = open_bus(f"virtual:{channel}", preserve_timestamps=True)
    plain = can.Bus(
        interface="virtual", channel=channel, ignore_config=True, preserve_timestamps=True
    )
    try:
        fast.send(can.Message(arbitration_id=0x181, is_extended_id=False, data=b"\x01",
                              timestamp=0.25))
        plain.send(can.Message(arbitration_id=0x201, is_extended_id=False, data=b"\x02",
                               timestamp=0.5))
        at_plain, at_fast = plain.recv(1.0), fast.recv(1.0)
        assert at_plain is not None and at_fast is not None
        assert (at_plain.arbitration_id, at_plain.timestamp, bytes(at_plain.data)) == (
            0x181, 0.25, b"\x01",
        )
        assert (at_fast.arbitration_id, at_fast.timestamp, bytes(at_fast.data)) == (
            0x201, 0.5, b"\x02",
        )
        assert at_plain.is_rx and at_fast.is_rx and at_fast.channel == channel
    finally:
        fast.shutdown()
        plain.shutdown()


def test_fast_virtual_receivers_own_their_frames() -> None:
    channel = _unique_channel("isolation")
    sender, r1, r2 = (open_bus(f"virtual:{channel}") for _ in range(3))
    try:
        msg = can.Message(arbitration_id=0x183, is_extended_id=False, data=b"\x01\x02")
        sender.send(msg)
        m1, m2 = r1.recv(1.0), r2.recv(1.0)
        assert m1 is not None and m2 is not None and m1 is not msg
        # Each receiver owns its copy: scribbling on one corrupts no other node's frame, and
        # the sender may reuse its buffer.
        assert m1 is not m2 and m1.data is not m2.data
        m1.data[0] = 0xFF
        msg.data[1] = 0xEE
        assert bytes(m2.data) == b"\x01\x02" and bytes(m1.data) == b"\xff\x02"
        assert m1.timestamp > 0  # wall clock without preserve_timestamps
    finally:
        for bus in (sender, r1, r2):
            bus.shutdown()


def test_fast_virtual_bounded_queue_reports_full() -> None:
    channel = _unique_channel("bounded")
    sender = open_bus(f"virtual:{channel}")
    receiver = FastVirtualBus(channel=channel, rx_queue_size=1)
    try:
        sender.send(can.Message(arbitration_id=1, is_extended_id=False))
        with pytest.raises(can.CanOperationError):
            sender.send(can.Message(arbitration_id=2, is_extended_id=False), timeout=0.01)
    finally:
        sender.shutdown()
        receiver.shutdown()


def test_the_record_port_follows_its_bus() -> None:
    """A node sends and receives through its bus's record port: the bus's filters, options
    and shutdown reach the port, and a record is the frame a message would be."""
    channel = _unique_channel("port")
    a = FastVirtualBus(channel=channel, preserve_timestamps=True)
    b = FastVirtualBus(channel=channel, preserve_timestamps=True)
    plain = can.Bus(interface="virtual", channel=channel, ignore_config=True,
                    preserve_timestamps=True)
    try:
        pa, pb = a.record_port, b.record_port
        pa.send(0x181, b"\x01", 0.5)
        assert pb.recv(0.0) == (0x181, b"\x01", 0.5, FLAG_RX) and pb.recv(0.0) is None
        got = plain.recv(1.0)  # python-can's own bus gets a message of the same frame
        assert got is not None and (got.arbitration_id, bytes(got.data), got.timestamp) == (
            0x181, b"\x01", 0.5)
        plain.send(can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=False,
                               timestamp=0.55))
        assert pb.recv(0.0) == (0x701, b"\x05", 0.55, FLAG_RX)  # and back as a record
        assert pa.recv(0.0) == (0x701, b"\x05", 0.55, FLAG_RX)
        b.set_filters([{"can_id": 0x200, "can_mask": 0x7FF, "extended": False}])
        pa.send(0x181, b"\x02", 0.6)
        pa.send(0x200, b"\x03", 0.7)
        assert pb.recv(0.5) == (0x200, b"\x03", 0.7, FLAG_RX)  # the 0x181 is filtered out
        assert pb.recv(0.0) is None
        b.set_filters(None)
        assert pa.recv(0.0) is None  # its own frames: not by default
        a.receive_own_messages = True
        pa.send(0x182, b"", 0.8)
        assert pa.recv(0.0) == (0x182, b"", 0.8, 0)  # sent, not received
        assert pb.recv(0.0) == (0x182, b"", 0.8, FLAG_RX)
        a.preserve_timestamps = False
        before = time.time()
        pa.send(0x183, b"", 0.0)
        record = pb.recv(0.0)
        assert record is not None and record[2] >= before  # stamped with the wall clock
        a.shutdown()
        with pytest.raises(can.CanOperationError):
            pa.send(0x184, b"", 1.0)
        assert b.record_port.queue is b.queue and a.queue not in a.channel
    finally:
        for bus in (a, b, plain):
            bus.shutdown()


class _YieldingQueue(RecordQueue):
    """A receive queue that lets the receiver's thread run right after each delivery, as
    a scheduler may at any time."""

    def put(self, item: object, block: bool = True, timeout: float | None = None) -> None:
        super().put(item, block, timeout)
        time.sleep(0.002)


def test_the_trace_has_a_frame_before_the_answer_it_caused() -> None:
    """A drive served in another thread answers a request while the sender is still
    delivering it: the recorders get every frame before any receiver does, so a trace
    never shows an answer before its request."""
    import threading

    from can.interfaces.virtual import channels_lock

    channel = _unique_channel("causal")
    responder = FastVirtualBus(channel=channel, preserve_timestamps=True)  # first on the channel
    yielding = _YieldingQueue()
    with channels_lock:
        responder.channel[responder.channel.index(responder.queue)] = yielding
        responder.queue = yielding
    recorder = FastVirtualBus(channel=channel, preserve_timestamps=True)
    tap = recorder.record()
    sender = FastVirtualBus(channel=channel, preserve_timestamps=True)
    n = 60

    def serve() -> None:
        port = responder.record_port
        for _ in range(n):
            request = port.recv(2.0)
            if request is None:
                return
            port.send(0x581, request[1], request[2])

    thread = threading.Thread(target=serve)
    thread.start()
    try:
        for k in range(n):
            sender.record_port.send(0x601, k.to_bytes(2, "little"), k * 1e-3)
            answer = sender.record_port.recv(2.0)
            assert answer is not None and answer[0] == 0x581
    finally:
        thread.join(5.0)
        log = tap.take()
        for bus in (sender, recorder, responder):
            bus.shutdown()
    assert log.ids == [0x601, 0x581] * n
    assert log.payloads()[::2] == log.payloads()[1::2]
