"""``cosim replay``: a recorded trace played back into a fresh machine or for a CNC under test.

The regression runs are real: a short ballscrew commissioning session (CSV bring-up by SDO,
enable, 300 cycles of a ±50 mm/s velocity program) writes ``bus.log``; its controller side
replayed into a fresh virtual machine must give the drive side back bit-identical, and a
changed plant inertia must be reported at the first TPDO that a second recording with that
inertia shows differing. The CNC direction uses a small controller written with python-can
only, recorded against a served virtual machine and then driven by the recorded drive side.
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from cosim.commissioning.session import CommissioningSession
from cosim.errors import CommissioningError, CosimError
from cosim.machine import VirtualMachine
from cosim.machine_server import MachineServer
from cosim.machines import load_machine
from cosim.observers import BusTrace
from cosim.replay import (
    ReplayError,
    Side,
    TraceFileError,
    TraceFrame,
    default_cnc_node_id,
    frame_side,
    read_trace,
    register,
    replay_to_cnc,
    replay_to_machine,
    split_trace,
)
from cosim.scenario import load_scenario
from drivers.bus import BusSpec, open_bus
from drivers.cia402 import OperationMode

QUIET = ["output.rerun=false", "output.report=false"]
CYCLES = 300
V_CMD_M_S = 0.05
CNC = 0x7F  # DriveConfig.cnc_node_id


def _program(t_ns: int, _actual: object) -> float:
    # +50 mm/s for 100 ms, then -50 mm/s: the axis moves and reverses
    return V_CMD_M_S if (t_ns // 100_000_000) % 2 == 0 else -V_CMD_M_S


def _record_session(out: Path, overrides: tuple[str, ...] = (),
                    nan_after_ns: int | None = None, cycles: int = CYCLES) -> Path:
    """A short commissioning session's bus trace (``bus.log`` unless overridden)."""
    sc = load_scenario("ballscrew", QUIET + list(overrides))
    session = CommissioningSession(sc, out, entity="/ballscrew/x", blueprint_images=[],
                                   total_sim_s=1.0, progress=False)

    def faulty(t_ns: int, actual: object) -> float:
        # a bug in the setpoint program: NaN -> the CNC refuses it and quick-stops the axis
        return math.nan if nan_after_ns is not None and t_ns >= nan_after_ns else 0.03

    with session:
        session.configure(OperationMode.CSV)
        session.enable()
        if nan_after_ns is None:
            session.run(cycles, _program)
        else:
            with pytest.raises(CommissioningError, match="nan"):
                session.run(cycles, faulty)
        session.stop()
    return out / sc.output.trace


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _record_session(tmp_path_factory.mktemp("rec"))


@pytest.fixture(scope="module")
def ballscrew():
    return load_scenario("ballscrew", QUIET)


def _drive_keys(path: Path) -> list[tuple[int, tuple]]:
    """(trace index, compared fields) of every drive-side frame of a trace."""
    frames = read_trace(path)
    return [(f.index, f.key) for f in frames if frame_side(f, CNC, {1}) is Side.DRIVE]


def _cli(argv: list[str]) -> int:
    """``cosim replay ...`` through the subcommand's own parser (as cosim.cli wires it)."""
    parser = argparse.ArgumentParser(prog="cosim")
    register(parser.add_subparsers(dest="command", required=True), load_machine)
    args = parser.parse_args(argv)
    return int(args.func(args))


# ---------------------------------------------------------------------------------- sides


def _f(cob: int, data: bytes = b"", **kw: object) -> TraceFrame:
    return TraceFrame(cob_id=cob, data=data, dlc=len(data), **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize(("cob", "side"), [
    (0x000, Side.CONTROLLER),  # NMT
    (0x080, Side.CONTROLLER),  # SYNC
    (0x201, Side.CONTROLLER), (0x301, Side.CONTROLLER), (0x401, Side.CONTROLLER),
    (0x501, Side.CONTROLLER),  # RPDO1..4
    (0x601, Side.CONTROLLER),  # SDO request
    (0x77F, Side.CONTROLLER),  # the CNC's heartbeat (node 0x7F)
    (0x081, Side.DRIVE),  # EMCY
    (0x181, Side.DRIVE), (0x281, Side.DRIVE), (0x381, Side.DRIVE), (0x481, Side.DRIVE),
    (0x581, Side.DRIVE),  # SDO response
    (0x701, Side.DRIVE),  # heartbeat / boot-up
    (0x100, Side.UNATTRIBUTED),  # TIME: neither side in this model
    (0x180, Side.UNATTRIBUTED),  # a per-node function with node 0
    (0x7E5, Side.UNATTRIBUTED),  # LSS
    (0x782, Side.UNATTRIBUTED),
])
def test_frame_side_by_cob_id(cob: int, side: Side) -> None:
    assert frame_side(_f(cob), CNC) is side


def test_frame_side_refuses_to_guess() -> None:
    assert frame_side(_f(0x182), CNC, drive_nodes={1}) is Side.UNATTRIBUTED  # no drive 2
    assert frame_side(_f(0x182), CNC, drive_nodes={1, 2}) is Side.DRIVE
    assert frame_side(_f(0x77F), CNC, drive_nodes={1}) is Side.CONTROLLER
    assert frame_side(_f(0x77F), 0x10) is Side.DRIVE  # another CNC node-ID: a drive 127
    assert frame_side(_f(0x181, is_extended=True), CNC) is Side.UNATTRIBUTED
    assert frame_side(_f(0x181, is_remote=True), CNC) is Side.UNATTRIBUTED
    assert default_cnc_node_id() == 0x7F


def test_split_trace_cuts_segments_at_each_answer() -> None:
    frames = [_f(0x701, b"\x00"),  # boot-up: pre-roll
              _f(0x601, b"\x40\x00\x10\x00\x00\x00\x00\x00"), _f(0x581, bytes(8)),  # SDO
              _f(0x000, b"\x01\x01"), _f(0x100, bytes(6)),  # NMT start; TIME (unattributed)
              _f(0x201, bytes(6)), _f(0x080), _f(0x181, bytes(8)), _f(0x281, bytes(8)),
              _f(0x201, bytes(6)), _f(0x080), _f(0x701, b"\x05"), _f(0x181, bytes(8))]
    frames = [TraceFrame(**{**f.__dict__, "index": i}) for i, f in enumerate(frames)]
    split = split_trace(frames, CNC, {1})
    assert [f.index for f in split.preroll] == [0]
    assert [f.index for f in split.unattributed] == [4]
    assert [([f.index for f in s.controller], [f.index for f in s.drive], s.cycle)
            for s in split.segments] == [([1], [2], 0), ([3, 5, 6], [7, 8], 1),
                                         ([9, 10], [11, 12], 2)]
    assert split.cycles == 2
    assert (split.count(Side.CONTROLLER), split.count(Side.DRIVE)) == (6, 6)


# ---------------------------------------------------------------------------------- machine


def test_replay_into_a_fresh_machine_is_bit_identical(recording: Path, ballscrew) -> None:
    split = split_trace(read_trace(recording), CNC, {1})
    n_sync = sum(f.cob_id == 0x080 for s in split.segments for f in s.controller)
    result = replay_to_machine(ballscrew, recording)
    assert result.identical and result.mismatch_count == 0 and result.first is None
    assert result.cycles == n_sync == split.cycles > CYCLES  # enable cycles + program
    assert result.frames_played == split.count(Side.CONTROLLER)
    assert result.frames_compared == split.count(Side.DRIVE) > 2 * CYCLES  # TPDO1+2 a cycle
    assert not split.unattributed and result.unattributed == []
    print(f"replay: {result.cycles_per_s:.0f} cycles/s, {result.frames_per_s:.0f} frames/s")


def test_changed_inertia_is_reported_at_the_first_differing_tpdo(
    recording: Path, tmp_path: Path
) -> None:
    # The reference: what a machine with J_m = 6e-4 kg m² really sends (its own recording).
    changed = _record_session(tmp_path / "changed", ("plant.J_m=6e-4",))
    ref, new = _drive_keys(recording), _drive_keys(changed)
    first = next(i for i, (a, b) in enumerate(zip(ref, new, strict=False)) if a[1] != b[1])
    index_in_trace, (cob, *_rest) = ref[first]
    assert cob in (0x181, 0x281)  # a TPDO, not a heartbeat or an SDO answer
    sc = load_scenario("ballscrew", QUIET + ["plant.J_m=6e-4"])
    result = replay_to_machine(sc, recording)
    assert not result.identical and result.mismatch_count > 100  # the axis moves differently
    m = result.first
    assert m is not None and m.expected is not None and m.got is not None
    assert m.expected.index == index_in_trace
    assert m.got.key == new[first][1]  # what the changed machine sent in its own run
    assert m.expected.cob_id == cob
    assert f"TPDO{1 if cob == 0x181 else 2} of node 1" in m.meaning
    assert "expected" in m.meaning and "received" in m.meaning  # decoded signal values
    assert m.sim_time_s == pytest.approx((m.cycle - 1) * 1e-3)
    # and through the command line: exit 1 and replay.json with the same first mismatch
    out = tmp_path / "rp"
    assert _cli(["replay", "--to", "machine", "ballscrew", str(recording), "--out", str(out),
                 "--set", "plant.J_m=6e-4"]) == 1
    summary = json.loads((out / "replay.json").read_text())
    assert summary["identical"] is False and summary["mismatches"] == result.mismatch_count
    assert summary["first_mismatch"]["expected"]["trace_line"] == m.expected.line
    assert summary["first_mismatch"]["expected"]["cob_id"] == f"0x{cob:03X}"


def test_cli_replay_identical_exits_0_and_writes_the_summary(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rp"
    assert _cli(["replay", "--to", "machine", "ballscrew", str(recording), "--out", str(out)]
                ) == 0
    summary = json.loads((out / "replay.json").read_text())
    assert summary["identical"] is True and summary["mismatches"] == 0
    assert summary["first_mismatch"] is None
    assert summary["cycles"] == split_trace(read_trace(recording), CNC).cycles
    assert "identical" in capsys.readouterr().out


def test_a_blf_trace_replays_like_the_log(tmp_path: Path, ballscrew) -> None:
    """Other formats go through python-can's reader (here Vector BLF)."""
    trace = _record_session(tmp_path, ('output.trace="bus.blf"',), cycles=50)
    assert trace.read_bytes()[:4] == b"LOGG"
    result = replay_to_machine(ballscrew, trace)
    assert result.identical, result.text_summary()
    assert result.cycles > 50 and result.frames_compared > 100


def test_a_quick_stopped_run_still_replays_bit_identically(tmp_path: Path, ballscrew) -> None:
    trace = _record_session(tmp_path, nan_after_ns=60_000_000)
    frames = read_trace(trace)
    # the recording holds the CNC's quick stop (controlword 0x0002, CiA 402 transition 11)
    # and the drive's statusword in Quick stop active (xxxx xxxx x00x 0111)
    assert any(f.cob_id == 0x301 and f.data[:2] == b"\x02\x00" for f in frames)  # CSV RPDO2
    assert any(f.cob_id == 0x181 and struct.unpack_from("<H", f.data)[0] & 0x6F == 0x07
               for f in frames)
    result = replay_to_machine(ballscrew, trace)
    assert result.identical, result.text_summary()
    # the program ends at the refused target (60 cycles after enable); the stop ramp from
    # 30 mm/s and 20 cycles at standstill follow, all replayed
    assert result.cycles > 80


def test_unattributed_frames_are_reported_not_played(
    recording: Path, tmp_path: Path, ballscrew
) -> None:
    lines = recording.read_text().splitlines(keepends=True)
    lines.insert(200, "(0.000000) cosim 100#000000000000 R\n")  # a TIME frame
    lines.insert(300, "(0.001000) cosim 185#0000000000000000 R\n")  # a TPDO of no drive
    trace = tmp_path / "extra.log"
    trace.write_text("".join(lines))
    result = replay_to_machine(ballscrew, trace)
    assert result.identical  # neither was played nor compared
    assert [(f.cob_id, f.line) for f in result.unattributed] == [(0x100, 201), (0x185, 301)]
    assert "2 unattributed frame(s)" in result.text_summary()


# ---------------------------------------------------------------------------------- bad input


def test_truncated_or_malformed_trace_names_file_and_line(
    recording: Path, tmp_path: Path, ballscrew, capsys: pytest.CaptureFixture[str]
) -> None:
    text = recording.read_text()
    cut = tmp_path / "cut.log"
    cut.write_text(text[: len(text) // 2])  # a writer killed mid-line
    n_lines = text[: len(text) // 2].count("\n") + 1
    with pytest.raises(TraceFileError, match=rf"cut\.log: line {n_lines} is truncated"):
        read_trace(cut)
    bad = tmp_path / "bad.log"
    lines = text.splitlines(keepends=True)
    lines[10] = "(0.000000) cosim 581#4300100 R\n"  # an odd number of hex digits
    bad.write_text("".join(lines))
    with pytest.raises(TraceFileError, match=r"bad\.log: line 11 is not a candump frame"):
        replay_to_machine(ballscrew, bad)
    assert issubclass(TraceFileError, CosimError) and issubclass(TraceFileError, ValueError)
    fd = tmp_path / "fd.log"
    fd.write_text("".join(lines[:3]) + "(0.000000) cosim 181##1AABB R\n")
    with pytest.raises(TraceFileError, match=r"fd\.log: line 4 is a CAN FD frame"):
        read_trace(fd)
    empty = tmp_path / "empty.log"
    empty.write_text("")
    with pytest.raises(TraceFileError, match="holds no frame"):
        read_trace(empty)
    with pytest.raises(TraceFileError, match="does not exist"):
        read_trace(tmp_path / "none.log")
    blf = tmp_path / "cut.blf"
    blf.write_bytes(b"LOGG" + bytes(40))  # a BLF header and nothing readable
    with pytest.raises(TraceFileError, match=r"cut\.blf"):
        read_trace(blf)
    # exit code 2 with the message, and no replay.json
    out = tmp_path / "o"
    assert _cli(["replay", "--to", "machine", "ballscrew", str(cut), "--out", str(out)]) == 2
    assert "line" in capsys.readouterr().err and not (out / "replay.json").exists()


def test_bad_usage_exits_2(recording: Path, tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "o")
    assert _cli(["replay", "--to", "cnc", str(recording), "--out", out]) == 2
    assert "--bus" in capsys.readouterr().err
    assert _cli(["replay", "--to", "machine", str(recording), "--out", out]) == 2
    assert "SCENARIO TRACE" in capsys.readouterr().err
    assert _cli(["replay", "--to", "cnc", str(recording), "--bus", "nosuchbus:0",
                 "--out", out]) == 2
    assert "nosuchbus" in capsys.readouterr().err
    with pytest.raises(ReplayError, match="bus faults"):
        replay_to_machine(load_scenario("ballscrew", QUIET + [
            'bus.faults.rules=[{kind="drop", function="sync", frames=[3]}]']), recording)


# ---------------------------------------------------------------------------------- over a bus


def test_replay_onto_a_bus_served_machine_is_identical(recording: Path, ballscrew) -> None:
    """``--bus``: the machine is served by another thread (as ``cosim machine`` does)."""
    channel = f"replay-{uuid.uuid4().hex[:8]}"
    machine = VirtualMachine(ballscrew, BusSpec.parse(f"virtual:{channel}"))
    try:
        with MachineServer(machine):
            result = replay_to_machine(ballscrew, recording, bus=f"virtual:{channel}",
                                       timeout_s=2.0)
    finally:
        machine.close()
    assert result.identical, result.text_summary()
    assert result.frames_compared == split_trace(read_trace(recording), CNC).count(Side.DRIVE)
    print(f"replay over a bus: {result.cycles_per_s:.0f} cycles/s")


# ---------------------------------------------------------------------------------- CNC


NODE = 1
INC_PER_M = (1 << 20) / 0.020  # ballscrew: 2^20 increments per revolution, 20 mm pitch


class RawCnc:
    """A user's CiA 402 master in python-can only: waits for the drive's boot-up, configures
    it by expedited SDO (CSV, RPDO2, heartbeat 20 ms), starts it, walks the state machine
    from the statusword and closes a P position loop (velocity = kv·(goal − x)) in CSV."""

    def __init__(self, channel: str, kv_per_s: float = 30.0, goal_m: float = 0.002,
                 cycles: int = 120) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        self.kv_per_s, self.goal_m, self.cycles = kv_per_s, goal_m, cycles
        self.sent: list[tuple[int, bytes]] = []
        self.statusword = 0
        self.error: BaseException | None = None

    def _send(self, cob: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
        self.sent.append((cob, data))

    def _wait(self, cob: int, timeout_s: float = 2.0) -> bytes:
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.bus.recv(left)
            if msg is not None and msg.arbitration_id == cob:
                return bytes(msg.data)
        raise TimeoutError(f"no frame 0x{cob:03X}")

    def _sdo_write(self, index: int, sub: int, value: bytes) -> None:
        # CiA 301 expedited download: 0x23 | (4 - n) << 2, then index, sub-index, data
        command = 0x23 | (4 - len(value)) << 2
        self._send(0x600 + NODE, struct.pack("<BHB", command, index, sub) + value.ljust(4, b"\0"))
        answer = self._wait(0x580 + NODE)
        assert answer[0] == 0x60, f"SDO 0x{index:04X} aborted: {answer.hex()}"

    def run(self) -> None:
        try:
            self._wait(0x700 + NODE)  # boot-up
            self._sdo_write(0x6060, 0, b"\x09")  # cyclic synchronous velocity
            self._sdo_write(0x1401, 1, struct.pack("<I", 0x300 + NODE))  # RPDO2 valid
            self._sdo_write(0x1017, 0, struct.pack("<H", 20))  # heartbeat 20 ms
            self._send(0x000, bytes((0x01, NODE)))  # NMT start
            x_m = 0.0
            for _ in range(self.cycles):
                sw = self.statusword
                enabled = sw & 0x6F == 0x27
                cw = {0x21: 0x07, 0x23: 0x0F, 0x27: 0x0F}.get(sw & 0x6F, 0x06)
                v = self.kv_per_s * (self.goal_m - x_m) if enabled else 0.0
                v = max(-0.1, min(0.1, v))
                self._send(0x300 + NODE, struct.pack("<Hi", cw, round(v * INC_PER_M)))
                self._send(0x080, b"")
                tpdo1 = self._wait(0x180 + NODE)
                self.statusword, position_inc, _ = struct.unpack("<Hih", tpdo1)
                x_m = position_inc / INC_PER_M
        except BaseException as err:  # noqa: BLE001 - handed to the test thread
            self.error = err
        finally:
            self.bus.shutdown()


@pytest.fixture(scope="module")
def cnc_recording(tmp_path_factory: pytest.TempPathFactory, ballscrew) -> Path:
    """RawCnc against a served virtual machine; the trace listens before the drive boots."""
    path = tmp_path_factory.mktemp("cnc") / "bus.log"
    spec = BusSpec.parse(f"virtual:rec-{uuid.uuid4().hex[:8]}")
    cnc = RawCnc(str(spec.channel))
    trace = BusTrace(open_bus(spec, preserve_timestamps=True), path, keep_frames=False)
    trace.on_start(None)
    machine = VirtualMachine(ballscrew, spec)
    try:
        with MachineServer(machine):
            cnc.run()
    finally:
        trace.close()
        machine.close()
    assert cnc.error is None and cnc.statusword & 0x6F == 0x27  # Operation enabled
    return path


def _run_cnc_replay(trace: Path, cnc_kwargs: dict, timeout_s: float = 1.0):
    channel = f"cnc-{uuid.uuid4().hex[:8]}"
    cnc = RawCnc(channel, **cnc_kwargs)
    thread = threading.Thread(target=cnc.run, daemon=True)
    thread.start()
    try:
        result = replay_to_cnc(trace, f"virtual:{channel}", timeout_s=timeout_s)
    finally:
        thread.join(5.0)
    assert not thread.is_alive()
    return cnc, result


def test_the_recording_of_a_served_machine_replays_into_a_fresh_one(
    cnc_recording: Path, ballscrew
) -> None:
    """Its heartbeats sit before the CNC's frames (the server polls right after a cycle):
    they are matched by order and cycle, and the boot-up pre-roll position by position."""
    split = split_trace(read_trace(cnc_recording), CNC, {1})
    beats = [f for s in split.segments for f in s.drive if f.cob_id == 0x701]
    assert [f.data for f in split.preroll] == [b"\x00"] and len(beats) >= 4
    result = replay_to_machine(ballscrew, cnc_recording)
    assert result.identical, result.text_summary()
    assert result.cycles == 120


def test_replay_to_the_same_cnc_is_identical(cnc_recording: Path) -> None:
    cnc, result = _run_cnc_replay(cnc_recording, {})
    assert cnc.error is None
    assert result.identical, result.text_summary()
    assert result.cycles == 120
    split = split_trace(read_trace(cnc_recording), CNC)
    assert result.frames_compared == split.count(Side.CONTROLLER) == len(cnc.sent)
    assert result.frames_played == split.count(Side.DRIVE)
    assert cnc.statusword & 0x6F == 0x27  # the recorded drive enabled it again
    print(f"replay to a CNC: {result.cycles_per_s:.0f} cycles/s")


def test_a_changed_cnc_gain_is_reported_at_its_first_different_rpdo(
    cnc_recording: Path, tmp_path: Path
) -> None:
    cnc, result = _run_cnc_replay(cnc_recording, {"kv_per_s": 40.0})
    assert cnc.error is None and not result.identical and not result.stopped
    recorded = [f for f in read_trace(cnc_recording)
                if frame_side(f, CNC) is Side.CONTROLLER]
    first = next(i for i, (f, (cob, data)) in enumerate(zip(recorded, cnc.sent, strict=True))
                 if (f.cob_id, f.data) != (cob, data))
    m = result.first
    assert m is not None and m.expected is not None and m.got is not None
    assert m.expected.index == recorded[first].index and m.expected.cob_id == 0x301
    assert m.got.data == cnc.sent[first][1]
    assert "RPDO2 to node 1" in m.meaning
    enable_cycle = next(i for i, (cob, data) in enumerate(
        (c, d) for c, d in cnc.sent if c == 0x301) if data[:2] == b"\x0f\x00")
    assert m.cycle > enable_cycle  # the loop gain acts only once the axis is enabled


def test_a_cnc_falling_silent_ends_the_replay_with_exit_1(
    cnc_recording: Path, tmp_path: Path
) -> None:
    channel = f"cnc-{uuid.uuid4().hex[:8]}"
    cnc = RawCnc(channel, cycles=50)
    thread = threading.Thread(target=cnc.run, daemon=True)
    thread.start()
    out = tmp_path / "rp"
    try:
        code = _cli(["replay", "--to", "cnc", str(cnc_recording), "--bus",
                     f"virtual:{channel}", "--timeout-s", "0.2", "--out", str(out)])
    finally:
        thread.join(5.0)
    assert code == 1
    summary = json.loads((out / "replay.json").read_text())
    assert summary["cycles"] == 50 and "sent nothing for 0.2 s" in summary["stopped"]
    assert summary["first_mismatch"]["expected"]["cob_id"] == "0x301"  # cycle 51's RPDO
    assert summary["first_mismatch"]["got"] is None


def test_heartbeats_are_checked_by_order_and_state(cnc_recording: Path, tmp_path: Path,
                                                   ballscrew) -> None:
    lines = cnc_recording.read_text().splitlines(keepends=True)
    beats = [i for i, line in enumerate(lines) if " 701#05" in line]
    dropped = tmp_path / "dropped.log"
    dropped.write_text("".join(lines[: beats[1]] + lines[beats[1] + 1:]))
    result = replay_to_machine(ballscrew, dropped)
    assert result.mismatch_count == 1  # only the extra heartbeat of the replay
    m = result.first
    assert m is not None and m.expected is None and m.got is not None
    assert m.got.cob_id == 0x701 and "extra heartbeat/boot-up of node 1" in m.meaning
    stopped = tmp_path / "stopped.log"  # the recorded drive said "stopped" (0x04) once
    stopped.write_text("".join(lines[: beats[2]] + [lines[beats[2]].replace("701#05", "701#04")]
                               + lines[beats[2] + 1:]))
    result = replay_to_machine(ballscrew, stopped)
    assert result.mismatch_count == 1 and result.first is not None
    assert result.first.expected is not None and result.first.expected.line == beats[2] + 1
    assert "NMT state 0x04 expected, 0x05 received" in result.first.meaning
