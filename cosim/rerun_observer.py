"""Streams a run into a Rerun recording, in chunks, as an observer of the master.

A ``series`` call costs about 0.1 ms whatever its length, so per-cycle logging would cost
more than the simulation. This observer therefore logs the samples of a
:class:`~cosim.observers.SignalRecorder` block by block, as the recorder hands each full
block (4096 samples) to its listeners: the recording's chunks are the blocks of the signals
file. Logging a block (a chunk per signal, 0.3–1 ms each, then the bus frames and a flush)
would hold one cycle up for several ms, so it is spread over the next cycles, one signal a
cycle, and the flush is not waited for. When the run stops, also after an error, everything
pending, the last partial block and the last frames are logged at once and flushed, so the
recording keeps everything up to the fault.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from cosim.observers import BusTrace, SignalRecorder
from cosim.rerun_log import BUS_FRAMES_ENTITY, RerunRecorder

if TYPE_CHECKING:
    from cosim.master import LockstepMaster


def frame_text(can_id: int, data: bytes) -> str:
    """A frame as candump prints it: ``201#0F00E8030000``."""
    return f"{can_id:03X}#{data.hex().upper()}"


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
        Source of bus frames for ``/bus/frames``.
    """

    def __init__(
        self,
        recorder: RerunRecorder,
        signals: SignalRecorder,
        units: dict[str, str],
        bus: BusTrace | None = None,
    ) -> None:
        self.recorder = recorder
        self.signals = signals
        self.units = units
        self.bus = bus
        self._frames_sent = 0
        self._last_frame_ns = 0
        # Blocks handed over and not yet logged (a copy each: the recorder reuses its
        # block), and the next signal of the first one to log.
        self._pending: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self._next = 0
        signals.add_listener(self._on_block)

    def on_start(self, master: LockstepMaster) -> None:
        """Nothing to prepare: the recording is already open."""

    def on_cycle(self, master: LockstepMaster) -> None:
        """Log one signal of a pending block (after its last: the frames, a flush)."""
        if self._pending:
            self._log_next(blocking=False)

    def on_stop(self, master: LockstepMaster, error: BaseException | None) -> None:
        """Log what is left: the pending blocks, the recorder's partial block, the last
        frames; then flush (the recorder is closed by its owner)."""
        self.signals.flush()  # a no-op when the recorder's own on_stop came first
        while self._pending:
            self._log_next(blocking=True)
        self.flush()

    def _on_block(self, t_ns: np.ndarray, values: np.ndarray) -> None:
        self._pending.append((t_ns.copy(), values.copy()))

    def _log_next(self, *, blocking: bool) -> None:
        t, v = self._pending[0]
        name = self.signals.names[self._next]
        self.recorder.series(name, t, np.ascontiguousarray(v[:, self._next]),
                             unit=self.units.get(name))
        self._next += 1
        if self._next == len(self.signals.names):
            self._pending.popleft()
            self._next = 0
            self.flush(blocking=blocking)

    def flush(self, *, blocking: bool = True) -> None:
        """Send the bus frames collected since the last call, then flush the file."""
        if self.bus is not None and self.bus.keep_frames:
            new = self.bus.frames[self._frames_sent :]
            self._frames_sent = len(self.bus.frames)
            if new:
                t = np.array([round(ts * 1e9) for ts, _, _ in new], dtype=np.int64)
                # SDO frames sent by canopen between cycles carry no simulation time
                # (timestamp 0); place them at the last cycle's time.
                t = np.maximum.accumulate(np.maximum(t, self._last_frame_ns))
                self._last_frame_ns = int(t[-1])
                self.recorder.text_log(
                    BUS_FRAMES_ENTITY, t, [frame_text(i, d) for _, i, d in new]
                )
        self.recorder.flush(blocking=blocking)
