"""The bus contract of tests/test_bus.py (``BusContract``) on a real SocketCAN vcan0.

The same behaviour the in-process buses must show, with ``drivers.bus.open_bus`` opening
``socketcan:vcan0``: every endpoint is a raw CAN socket on the one kernel interface, which
loops each sent frame back to the other sockets (and to the sender only when it asked for
its own frames: CAN_RAW_RECV_OWN_MSGS).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import can
import pytest
from test_bus import BusContract

from drivers.bus import open_bus


class TestSocketcanVcanContract(BusContract):
    """``BusContract`` on ``socketcan:vcan0``.

    SocketCAN stamps each frame with the kernel's reception time (SO_TIMESTAMPNS), so the
    sender's timestamp cannot survive: ``keeps_sender_timestamps`` is False and that one
    contract test skips, as it does for any kernel or hardware bus.
    """

    keeps_sender_timestamps = False
    # The VM runs under software emulation (QEMU TCG), where a frame's round trip is
    # milliseconds; a frame that must arrive gets a generous wait (no timing is asserted).
    wait_s = 5.0

    @pytest.fixture
    def channel(self, quiet_vcan0: str) -> Iterator[str]:
        # Every test shares vcan0 (there is one kernel interface), instead of the unique
        # in-process channel names of the base class; quiet_vcan0 drains it before and after.
        yield quiet_vcan0

    def make_bus(self, channel: str, **kw: object) -> can.BusABC:
        # preserve_timestamps is accepted and ignored by open_bus for kernel buses.
        # Imported here: the module needs Linux, and elsewhere these tests skip, not error.
        from can.interfaces.socketcan import SocketcanBus

        bus = open_bus(f"socketcan:{channel}", **kw)  # type: ignore[arg-type]
        assert isinstance(bus, SocketcanBus)
        assert bus.channel_info == f"socketcan channel '{channel}'"
        return bus


def test_frames_carry_kernel_reception_timestamps(quiet_vcan0: str) -> None:
    """What replaces the skipped timestamp contract: the receiver's timestamp is the kernel's
    wall-clock reception time, not the 12.345 s the sender wrote into the frame."""
    a = open_bus(f"socketcan:{quiet_vcan0}")
    b = open_bus(f"socketcan:{quiet_vcan0}")
    try:
        before = time.time()
        a.send(can.Message(arbitration_id=0x080, is_extended_id=False, timestamp=12.345))
        msg = b.recv(5.0)
        after = time.time()
    finally:
        a.shutdown()
        b.shutdown()
    assert msg is not None and msg.arbitration_id == 0x080
    assert before - 1.0 <= msg.timestamp <= after + 1.0, (before, msg.timestamp, after)
    assert msg.channel == quiet_vcan0
