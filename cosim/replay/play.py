"""Playing one side of a recording: the controller side into a machine (in-process
lockstep or onto a bus), the drive side for a CNC under test on a bus."""

from __future__ import annotations

import math
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

if TYPE_CHECKING:
    from cosim.scenario import Scenario

from cosim.replay.compare import (
    ReplayResult,
    _Comparator,
    _Decoder,
    _is_heartbeat,
)
from cosim.replay.trace import (
    SYNC_COB_ID,
    ReplayError,
    Side,
    SplitTrace,
    TraceFrame,
    default_cnc_node_id,
    frame_side,
    read_trace,
    split_trace,
)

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
    from cosim.machine import VirtualMachine

    cnc = default_cnc_node_id() if cnc_node_id is None else cnc_node_id
    if scenario.bus.faults.rules:
        raise ReplayError(
            f"scenario {scenario.machine.name} injects bus faults ([bus.faults], "
            f"{len(scenario.bus.faults.rules)} rule(s)): a replay would inject them twice; "
            "replay with the rules removed"
        )
    frames = read_trace(trace)
    nodes = [ax.node_id for ax in scenario.axes]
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
        with VirtualMachine(scenario, spec) as machine:
            t0 = time.perf_counter()  # the FMU load is not the replay's speed
            _play_lockstep(machine, ctrl, split, compare)
            result.wall_s = time.perf_counter() - t0
    finally:
        ctrl.shutdown()
    compare.finish(split.cycles)
    return result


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


