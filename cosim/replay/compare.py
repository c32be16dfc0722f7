"""Replay results and the frame-by-frame comparison with a recording (decoded by the DBC
of the scenario where that is easy)."""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from cosim.errors import CosimError

if TYPE_CHECKING:
    from cosim.scenario import Scenario

from cosim.replay.trace import (
    _FUNCTION_MASK,
    EMCY_BASE,
    HEARTBEAT_BASE,
    MISMATCHES_LISTED,
    SDO_RX_BASE,
    SDO_TX_BASE,
    SYNC_COB_ID,
    TraceFrame,
    describe_cob_id,
)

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


