"""Streams a run into a Rerun recording, in chunks, as an observer of the master.

A ``series`` call costs about 0.1 ms whatever its length, so per-cycle logging would cost
more than the simulation. This observer therefore logs the samples of a
:class:`~cosim.observers.SignalRecorder` block by block, as the recorder hands each full
block (4096 samples) to its listeners: the recording's chunks are the blocks of the signals
file. Logging a block (a chunk per signal, 0.3–1 ms each, then the bus frames and a flush)
would hold one cycle up for several ms, so it is spread over the next cycles, one signal a
cycle, and the flush is not waited for. When the run stops, also after an error, everything
pending, the last partial block and the last frames are logged at once and flushed, so the
recording keeps everything up to the fault. When the run completes, the recorder compacts
the file on closing (:mod:`cosim.rerun_compact`).

With a :class:`~cosim.rerun_layouts.RecordingLayout` the observer also logs, block by block,
its display series (SI signals again in µm, mm, bar, kN) and each axis's ``statusword``
decoded to its CiA 402 state (state changes only, ``rr.StateChange``); when the run stops,
its limit lines over the run's time span (a point also at the start and the end of each move
of the layout, so that a plot limited to a move draws them), and, when the run ended without
an error, the layout's final blueprint with its move tabs
(:func:`~cosim.rerun_layouts.final_blueprint` from the steps the recorder noted), which the
recorder writes in place of the start one when it closes. Every EMCY telegram on the bus is
logged to :data:`~cosim.rerun_conventions.EMCY_ENTITY` as an ERROR entry (an error reset as
INFO), and its frame in the bus log at the same level.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import numpy as np

from cosim.observers import BusTrace, SignalRecorder
from cosim.rerun_conventions import EMCY_ENTITY
from cosim.rerun_layouts import final_blueprint, move_spans
from cosim.rerun_log import BUS_FRAMES_ENTITY, RerunRecorder
from drivers.cia402 import decode_statusword
from drivers.emcy import EMCY_BASE, EmcyCode
from drivers.errors import ProtocolError

if TYPE_CHECKING:
    from cosim.master import LockstepMaster
    from cosim.rerun_layouts import RecordingLayout
    from drivers.frame_log import FrameLog

#: Highest node id of an EMCY COB-ID (0x80 + node, CiA 301).
_MAX_NODE = 0x7F


def frame_text(can_id: int, data: bytes) -> str:
    """A frame as candump prints it: ``201#0F00E8030000``."""
    return f"{can_id:03X}#{data.hex().upper()}"


def emcy_text(can_id: int, data: bytes) -> tuple[str, str] | None:
    """An EMCY telegram (COB-ID 0x81..0xFF) as a message and its level: ``ERROR`` for an
    error, ``INFO`` for an error reset (code 0x0000); None for any other frame."""
    node = can_id - EMCY_BASE
    if not 1 <= node <= _MAX_NODE or len(data) < 3:
        return None
    code = int.from_bytes(data[:2], "little")
    try:
        name = EmcyCode(code).name.lower().replace("_", " ")
    except ValueError:
        name = "unknown code"
    if code == EmcyCode.NO_ERROR:
        return f"node {node}: EMCY 0x0000 error reset", "INFO"
    return f"node {node}: EMCY 0x{code:04X} {name}, error register 0x{data[2]:02X}", "ERROR"


def state_name(statusword: float) -> str:
    """The CiA 402 state a statusword codes, e.g. ``"OPERATION_ENABLED"``; ``""`` for 0
    (no statusword received yet: a gap in the state timeline)."""
    if not np.isfinite(statusword) or statusword == 0:
        return ""
    try:
        return decode_statusword(int(statusword)).name
    except ProtocolError:
        return f"statusword 0x{int(statusword):04X}"


class RerunObserver:
    """Logs recorded signals and bus frames to Rerun, one chunk per signal and recorder block.

    Parameters
    ----------
    recorder : RerunRecorder
        The open recording.
    signals : SignalRecorder
        Per-cycle signals; its names are entity paths (``/ballscrew/x/position``). The
        observer registers itself as one of its listeners.
    units : dict of str to str
        Unit per entity path, shown in the legend.
    bus : BusTrace, optional
        Source of bus frames for ``/bus/frames`` (and EMCY telegrams for ``/bus/emcy``).
    layout : RecordingLayout, optional
        The machine's recording layout: its unit corrections, display series, decoded
        states, limit lines and move tabs (module docstring).
    names : mapping of str to str, optional
        Legend name of a signal (entity path -> name; default: its last path part), looked
        up when the signal is first logged, i.e. at the end of its first block.
    """

    def __init__(
        self,
        recorder: RerunRecorder,
        signals: SignalRecorder,
        units: dict[str, str],
        bus: BusTrace | None = None,
        *,
        layout: RecordingLayout | None = None,
        names: Mapping[str, str] | None = None,
    ) -> None:
        self.recorder = recorder
        self.signals = signals
        self.units = units if layout is None else {**units, **layout.units}
        self.bus = bus
        self.layout = layout
        self.names = names if names is not None else {}
        self._last_frame_ns = 0
        # Blocks handed over and not yet logged (a copy each: the recorder reuses its
        # block), and the next job of the first one to log.
        self._pending: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self._next = 0
        self._jobs = self._block_jobs()
        self._last_state: dict[str, str] = {}
        self._t_span: tuple[int, int] | None = None
        self._limits_logged = False
        signals.add_listener(self._on_block)

    def _block_jobs(self) -> list[Callable[[np.ndarray, np.ndarray], None]]:
        """What is logged of each block, one job a cycle: every signal, then the display
        series and decoded states of the layout."""
        index = {n: i for i, n in enumerate(self.signals.names)}
        jobs: list[Callable[[np.ndarray, np.ndarray], None]] = []

        def signal(i: int, name: str) -> Callable[[np.ndarray, np.ndarray], None]:
            unit = self.units.get(name)
            return lambda t, v: self.recorder.series(
                name, t, np.ascontiguousarray(v[:, i]), unit=unit, name=self.names.get(name))

        def display(i: int, entity: str, factor: float, unit: str, name: str | None
                    ) -> Callable[[np.ndarray, np.ndarray], None]:
            return lambda t, v: self.recorder.series(entity, t, v[:, i] * factor, unit=unit,
                                                     name=name)

        def states(i: int, entity: str) -> Callable[[np.ndarray, np.ndarray], None]:
            return lambda t, v: self._log_states(entity, t, v[:, i])

        for i, name in enumerate(self.signals.names):
            jobs.append(signal(i, name))
        if self.layout is not None:
            for d in self.layout.display:
                if d.source in index:
                    jobs.append(display(index[d.source], d.entity, d.factor, d.unit, d.name))
            for source, entity in self.layout.states.items():
                if source in index:
                    jobs.append(states(index[source], entity))
        return jobs

    def _log_states(self, entity: str, t: np.ndarray, statuswords: np.ndarray) -> None:
        """Log the changes of the decoded state (the first sample of a run is one)."""
        if t.size == 0:
            return
        codes, inverse = np.unique(statuswords, return_inverse=True)
        names = np.array([state_name(float(c)) for c in codes], dtype=object)[inverse]
        change = np.ones(t.size, dtype=bool)
        change[1:] = names[1:] != names[:-1]
        if self._last_state.get(entity) == names[0]:
            change[0] = False
        if change.any():
            self.recorder.states(entity, t[change], [str(s) for s in names[change]])
            self._last_state[entity] = str(names[-1])

    def on_start(self, master: LockstepMaster) -> None:
        """Nothing to prepare: the recording is already open."""

    def on_cycle(self, master: LockstepMaster) -> None:
        """Log one signal of a pending block (after its last: the frames, a flush)."""
        if self._pending:
            self._log_next(blocking=False)

    def on_stop(self, master: LockstepMaster, error: BaseException | None) -> None:
        """Log what is left: the pending blocks, the recorder's partial block, the last
        frames; then flush (the recorder is closed by its owner). After an error the
        recorder is told so: it keeps the file as streamed, not compacted, with its start
        blueprint; else it is handed the layout's final blueprint, if the run went through
        one of its moves."""
        if error is not None:
            self.recorder.note_run_error(error)
        self.signals.flush()  # a no-op when the recorder's own on_stop came first
        while self._pending:
            self._log_next(blocking=True)
        self._log_limits()
        self.flush()
        if error is None and self.layout is not None:
            final = final_blueprint(self.layout, self.recorder.steps)
            if final is not None:
                self.recorder.set_final_blueprint(final)

    def _on_block(self, t_ns: np.ndarray, values: np.ndarray) -> None:
        if t_ns.size:
            first = int(t_ns[0]) if self._t_span is None else self._t_span[0]
            self._t_span = (first, int(t_ns[-1]))
        self._pending.append((t_ns.copy(), values.copy()))

    def _log_next(self, *, blocking: bool) -> None:
        t, v = self._pending[0]
        self._jobs[self._next](t, v)
        self._next += 1
        if self._next == len(self._jobs):
            self._pending.popleft()
            self._next = 0
            self.flush(blocking=blocking)

    def _log_limits(self) -> None:
        """The layout's limit lines, once, from the first to the last recorded sample, with
        a point also at the start and the end of each move of the layout that ran."""
        if self.layout is None or self._limits_logged or self._t_span is None:
            return
        t0, t1 = self._t_span
        if t1 <= t0:
            return
        self._limits_logged = True
        inside = {b for _, start, end in move_spans(self.layout, self.recorder.steps)
                  for b in (start, end) if t0 < b < t1}
        t = np.array(sorted({t0, t1, *inside}), dtype=np.int64)
        for lim in self.layout.limits:
            values = np.tile(np.asarray(lim.values, dtype=np.float64), (t.size, 1))
            self.recorder.series(lim.entity, t, values[:, 0] if values.shape[1] == 1 else values,
                                 name=list(lim.names), unit=lim.unit, color=lim.color)

    def flush(self, *, blocking: bool = True) -> None:
        """Send the bus frames collected since the last call, then flush the file."""
        kept = self.bus.kept if self.bus is not None else None
        if kept is not None and len(kept):
            self._log_frames(kept)
        self.recorder.flush(blocking=blocking)

    def _log_frames(self, kept: FrameLog) -> None:
        """Log the frames of ``kept`` to the bus log (and its EMCY telegrams), then empty it.

        The texts are :func:`frame_text`'s and the levels :func:`emcy_text`'s, formatted from
        the log's records in one pass (a block holds some 16 000 frames).
        """
        items = kept.items
        n = len(items)
        if n == 0:
            return
        # round(ts * 1e9) per frame, as NumPy does it (both round half to even)
        t = np.rint(np.fromiter((item[2] for item in items), dtype=np.float64, count=n)
                    * 1e9).astype(np.int64)
        # SDO frames sent by canopen between cycles carry no simulation time (timestamp 0);
        # place them at the last cycle's time.
        t = np.maximum.accumulate(np.maximum(t, self._last_frame_ns))
        self._last_frame_ns = int(t[-1])
        heads: dict[int, str] = {}
        texts: list[str] = []
        ids: list[int] = []
        for item in items:
            can_id = item[0]
            head = heads.get(can_id)
            if head is None:
                head = heads[can_id] = f"{can_id:03X}#"
            texts.append(head + item[1].hex().upper())
            ids.append(can_id)
        levels = ["INFO"] * n
        hits: list[int] = []
        emcy: list[str] = []
        id_array = np.asarray(ids)
        candidates = np.flatnonzero((id_array > EMCY_BASE) & (id_array <= EMCY_BASE + _MAX_NODE))
        for k in candidates.tolist():
            e = emcy_text(ids[k], kept.payload(k))
            if e is not None:
                hits.append(k)
                emcy.append(e[0])
                levels[k] = e[1]
        kept.clear()  # taken: the trace keeps no frame twice, however long the run
        self.recorder.text_log(BUS_FRAMES_ENTITY, t, texts, level=levels)
        if hits:
            self.recorder.text_log(EMCY_ENTITY, t[hits], emcy, level=[levels[k] for k in hits])
