"""The frame log of a bus trace: what it records, and its .log writer against python-can's."""

from __future__ import annotations

import math
import queue
from pathlib import Path

import can
import pytest
from can.io.canutils import CanutilsLogWriter

from drivers.bus import open_bus
from drivers.bus_load_meter import BusLoadMeter
from drivers.frame_log import CandumpWriter, FrameLog
from drivers.virtual_bus import FastVirtualBus, FrameTap


def _frames() -> list[can.Message]:
    """Every kind of frame a trace meets, with timestamps before, at and after the first."""
    return [
        can.Message(timestamp=0.5, arbitration_id=0x080, data=b"", is_extended_id=False),
        can.Message(timestamp=0.0, arbitration_id=0x601, data=bytes.fromhex("2f60600009"),
                    is_extended_id=False),  # a bring-up SDO: time 0, before the first
        can.Message(timestamp=0.501, arbitration_id=0x181, channel="cosim",
                    data=bytes.fromhex("3712be563d00e0ff"), is_extended_id=False),
        can.Message(timestamp=0.502, arbitration_id=0x18FF50E5, data=b"\x01\x02",
                    is_extended_id=True, is_rx=False),
        can.Message(timestamp=0.503, arbitration_id=0x701, is_remote_frame=True, dlc=1,
                    is_extended_id=False, channel=0),
        can.Message(timestamp=0.504, arbitration_id=0x0, is_error_frame=True, channel="1"),
        can.Message(timestamp=0.505, arbitration_id=0x281, data=bytes(range(12)), is_fd=True,
                    bitrate_switch=True, is_extended_id=False),
        can.Message(timestamp=0.506, arbitration_id=0x282, data=bytes(range(64)), is_fd=True,
                    error_state_indicator=True, is_extended_id=False),
        can.Message(timestamp=1234.5678915, arbitration_id=0x7FF, data=b"\xff" * 8,
                    is_extended_id=False),
    ]


def test_candump_writer_writes_the_bytes_of_pythons_can_writer(tmp_path: Path) -> None:
    msgs = _frames()
    ref = CanutilsLogWriter(tmp_path / "ref.log")
    for m in msgs:
        ref.on_message_received(m)
    ref.stop()
    log = FrameLog()
    writer = CandumpWriter(tmp_path / "ours.log")
    for m in msgs[:4]:
        log.add_received(m)
    writer.write_log(log)  # in two cycles: the first frame's time carries over
    log.clear()
    for m in msgs[4:]:
        log.add_received(m)
    writer.write_log(log)
    writer.stop()
    want = (tmp_path / "ref.log").read_bytes()
    assert (tmp_path / "ours.log").read_bytes() == want
    assert want.count(b"\n") == len(msgs)
    assert b"(0.500000) vcan0 601#2F60600009 R" in want  # time 0 written at the first's
    assert b" 18FF50E5#0102 T" in want and b" can0 701#R R" in want


def test_a_message_from_the_log_equals_the_frame_recorded() -> None:
    log = FrameLog()
    msgs = _frames()
    for m in msgs:
        log.add_received(m)
    assert len(log) == len(msgs)
    for i, m in enumerate(msgs):
        got = log.message(i)
        assert got.equals(m, timestamp_delta=0.0, check_channel=True, check_direction=True)
        assert log.payload(i) == bytes(m.data)
    log.clear()
    assert len(log) == 0 and not log.data


def test_the_in_process_bus_records_into_a_tap_what_a_queue_would_receive() -> None:
    """A recorder peer sees every frame a queue peer sees, the same fields; frames already
    queued when it starts recording come first; python-can's own VirtualBus delivers too."""
    spec = "virtual:taptest"
    sender = open_bus(spec, preserve_timestamps=True)
    queued = open_bus(spec, preserve_timestamps=True)
    recorder = open_bus(spec, preserve_timestamps=True)
    plain = can.Bus(interface="virtual", channel="taptest", ignore_config=True,
                    preserve_timestamps=True)
    try:
        assert isinstance(recorder, FastVirtualBus)
        early = can.Message(timestamp=0.25, arbitration_id=0x080, data=b"",
                            is_extended_id=False)
        sender.send(early)
        tap = recorder.record()
        assert isinstance(recorder.queue, FrameTap) and recorder.queue is tap
        assert recorder.recv(0.0) is None  # the frames are in the log
        frames = [can.Message(timestamp=0.25 + k * 1e-3, arbitration_id=0x181 + k,
                              data=bytes([k] * (k % 9)), is_extended_id=False)
                  for k in range(5)]
        for m in frames:
            sender.send(m)
        plain.send(can.Message(timestamp=0.3, arbitration_id=0x1FFFFFF0, data=b"\x01",
                               is_extended_id=True))
        got_q = [queued.recv(0.0) for _ in range(7)]
        assert queued.recv(0.0) is None
        log = tap.take()
        assert len(log) == 7
        for i, want in enumerate(got_q):
            assert want is not None
            assert log.message(i).equals(want, timestamp_delta=0.0, check_channel=True,
                                         check_direction=True)
        assert plain.recv(0.0) is not None  # plain saw the sender's frames as ever
        tap.recycle(log)  # handed back: emptied, and filled again by the next take
        assert len(log) == 0
        sender.send(early)
        again = tap.take()
        assert again is log and len(again) == 1  # the new frame only
        assert again.message(0).timestamp == 0.25 and again.ids == [0x080]
        tap.recycle(again)
        assert tap.pending() == 0
        third = tap.take()
        assert third is log and len(third) == 0  # nothing sent since
        not_recycled = tap.take()
        assert not_recycled is not log and len(not_recycled) == 0
    finally:
        for b in (sender, queued, recorder, plain):
            b.shutdown()


def test_the_load_meter_counts_a_log_as_it_counts_messages() -> None:
    msgs = [can.Message(timestamp=1.0 + k * 5e-4, arbitration_id=0x080 if k % 10 == 0 else
                        0x181, data=bytes(k % 9), is_extended_id=False) for k in range(3000)]
    msgs.insert(0, can.Message(timestamp=0.0, arbitration_id=0x601, data=bytes(8),
                               is_extended_id=False))  # bring-up
    msgs.append(can.Message(timestamp=2.31, arbitration_id=0x282, data=bytes(20),
                            is_fd=True, bitrate_switch=True, is_extended_id=False))
    one = BusLoadMeter(500_000, 2_000_000, window_s=0.01)
    for m in msgs:
        one.on_message_received(m)
    one.stop()
    block = BusLoadMeter(500_000, 2_000_000, window_s=0.01)
    log = FrameLog()
    for k, m in enumerate(msgs):
        log.add_received(m)
        if k % 7 == 6:
            block.count_log(log)
            log.clear()
    block.count_log(log)
    block.stop()
    assert block.setup_frames == one.setup_frames == 1
    assert block.total_frames == one.total_frames == len(msgs) - 1
    assert block.total_time_s == one.total_time_s  # same order, same sums
    assert [(w.frames, w.load_percent) for w in block.windows] == [
        (w.frames, w.load_percent) for w in one.windows]
    assert block.peak_percent == one.peak_percent > 0.0
    assert math.isclose(block.mean_percent(), one.mean_percent())


def test_a_tap_is_never_received_from() -> None:
    tap = FrameTap()
    with pytest.raises(queue.Empty):
        tap.get_nowait()
    with pytest.raises(queue.Empty):
        tap.get(timeout=1.0)  # at once, not after the timeout
    assert tap.qsize() == 0 and tap.empty()


def test_a_tap_keeps_every_frame_whole_with_senders_in_other_threads() -> None:
    """A machine served in real time sends from its own thread while the trace takes the
    log: every frame arrives once and whole."""
    import threading

    tap = FrameTap()
    n_threads, n_frames = 3, 2000
    msg = can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False)

    def send(k: int) -> None:
        for i in range(n_frames):
            tap.add(msg, k + i * 1e-6, "cosim", True)

    threads = [threading.Thread(target=send, args=(k,)) for k in range(n_threads)]
    for t in threads:
        t.start()
    seen = 0
    while any(t.is_alive() for t in threads) or seen < n_threads * n_frames:
        log = tap.take()
        assert len(log.timestamps) == len(log.ids) == len(log.ends) == len(log)
        assert len(log.data) == 8 * len(log)
        seen += len(log)
        tap.recycle(log)
        if seen > n_threads * n_frames:
            break
    for t in threads:
        t.join(10)
    assert seen == n_threads * n_frames


def test_records_and_full_entries_read_back_alike_across_channels() -> None:
    """A tap's log holds the senders' bare records (its channel implied) beside full entries
    of other frames; merged into a log of another channel, every frame keeps its own
    channel, and every reader sees the same frames in the same order."""
    bus = FastVirtualBus("records-test", preserve_timestamps=True)
    sender = FastVirtualBus("records-test", preserve_timestamps=True)
    try:
        tap = bus.record()
        sender.send_record(0x181, b"\x01\x02", 0.001)  # a bare record
        sender.send(can.Message(timestamp=0.002, arbitration_id=0x18FF50E5, data=b"\x03",
                                is_extended_id=True))  # a full entry
        sender.send_record(0x080, b"", 0.003)
        log = tap.take()
        assert [len(item) for item in log.items] == [4, 6, 4]
        assert log.channels == ["records-test"] * 3
        assert log.ids == [0x181, 0x18FF50E5, 0x080]
        assert log.dlcs == [2, 1, 0] and log.payloads() == [b"\x01\x02", b"\x03", b""]
        assert log.data == b"\x01\x02\x03" and log.ends == [2, 3, 3]
        assert log.message(1).is_extended_id and log.message(0).channel == "records-test"
        kept = FrameLog("elsewhere")
        kept.add_data(0x701, b"\x05", 0.0, "elsewhere", True)
        kept.extend(log)
        assert kept.channels == ["elsewhere", *(["records-test"] * 3)]
        assert kept.timestamps == [0.0, 0.001, 0.002, 0.003]
        meter = BusLoadMeter(1_000_000)
        meter.count_log(kept)
        assert meter.setup_frames == 3 and meter.total_frames == 1  # the SYNC starts it
        tap.recycle(log)
    finally:
        bus.shutdown()
        sender.shutdown()
