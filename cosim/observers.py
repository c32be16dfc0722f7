"""Observers of the master: signal recording, bus trace and load, progress.

Each observer follows :class:`cosim.master.CycleObserver`. They only read the simulation.
The Rerun observer is in :mod:`cosim.rerun_observer`, so nothing here imports rerun.
"""

from __future__ import annotations

import math
import os
from array import array
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Final, Protocol

import can
import can.io.generic
import numpy as np

from cosim.errors import CosimError
from drivers.frame_log import CandumpWriter, FrameLog
from drivers.frame_pump import FramePump
from drivers.virtual_bus import FrameTap

if TYPE_CHECKING:
    from cosim.clock import TickClock


class Clocked(Protocol):
    """What an observer reads of its master: the simulation clock (any
    :class:`cosim.master.CycleLoop`, or a test's stand-in; a protocol, so the compiled
    module checks no class)."""

    clock: TickClock

_CHUNK: Final = 4096


class SignalRecorder:
    """Records named scalar signals once per bus cycle, in fixed-size blocks of samples.

    Every block is handed to the recorder's listeners as soon as it is full
    (:meth:`add_listener`; the signals file :class:`cosim.signals.SignalWriter` and the Rerun
    observer are two), and what the current block holds when the run stops
    (:meth:`on_stop`, :meth:`flush`). With ``keep=True`` (the default) the recorder also
    keeps every block for :attr:`t_ns`, :meth:`values` and :meth:`as_dict` (a commissioning
    experiment analyses its signals in memory); with ``keep=False`` it reuses one block, so
    its memory stays the same however long the run (the CNC job and a served machine, which
    read their signals back from the file).

    Parameters
    ----------
    names : list of str
        Entity paths of the signals (``/ballscrew/x/position``); units go with the names.
    sample : callable
        Returns one value per name, in that order, read after each cycle. One call per
        cycle (rather than a getter per signal) keeps the observer cheap in the hot loop.
    decimate : int
        Record every ``decimate``-th cycle.
    keep : bool
        Keep every sample in memory (see above).
    """

    def __init__(
        self, names: list[str], sample: Callable[[], Sequence[float]], decimate: int = 1,
        *, keep: bool = True,
    ) -> None:
        if decimate < 1:
            raise ValueError(f"decimate = {decimate} must be >= 1")
        self.names = list(names)
        self._width = len(self.names)
        self._sample = sample
        self.decimate = decimate
        self.keep = keep
        # Fixed-size blocks, never copied while recording: growing one array by doubling
        # would copy megabytes in a single cycle (a 1–3 ms stall of a real-time run).
        self._blocks_t: list[np.ndarray] = []
        self._blocks_v: list[np.ndarray] = []
        self._new_block()
        self._n = 0
        self._count = 0
        self._joined: tuple[int, np.ndarray, np.ndarray] | None = None
        self.flushed = 0  # samples already handed to :meth:`take_new`
        self._listeners: list[Callable[[np.ndarray, np.ndarray], None]] = []
        self._k_out = 0  # samples of the current block already handed to the listeners
        self._max_abs = np.full(len(self.names), -np.inf)  # over the handed-out samples

    def _new_block(self) -> None:
        self._bt = np.zeros(_CHUNK, dtype=np.int64)
        self._bv = np.zeros((_CHUNK, len(self.names)))
        self._blocks_t.append(self._bt)
        self._blocks_v.append(self._bv)
        self._k = 0  # samples in the current block
        self._k_settled = 0  # of which written into its arrays
        # The latest samples as they came, their times and their values one after the
        # other, written into the block's arrays together (:meth:`_settle`): one copy per
        # hand-out, not a NumPy call per cycle.
        self._pend_t = array("q")
        self._pend_v = array("d")

    def _settle(self) -> None:
        """Write the samples held as rows into the current block's arrays (only those
        counted: a sample an interruption appended but did not count yet is dropped)."""
        k0, k = self._k_settled, self._k
        m = k - k0
        self._k_settled = k
        if m > 0:
            w = self._width
            self._bt[k0:k] = np.array(self._pend_t[:m], dtype=np.int64)
            self._bv[k0:k] = np.array(self._pend_v[:m * w], dtype=np.float64).reshape(m, w)
        del self._pend_t[:]
        del self._pend_v[:]

    def add_listener(self, listener: Callable[[np.ndarray, np.ndarray], None]) -> None:
        """Call ``listener(t_ns, values)`` with every run of new samples, in order, once.

        ``t_ns`` has shape ``(n,)``, ``values`` ``(n, len(names))`` in the order of
        :attr:`names`; ``n`` is a whole block (4096 samples) during the run, and fewer for
        the last one (or at an explicit :meth:`flush`). They are views of the recorder's
        block, valid during the call only: a listener copies what it keeps.
        """
        self._listeners.append(listener)

    def on_start(self, master: Clocked) -> None:
        """Nothing to prepare."""

    def on_cycle(self, master: Clocked) -> None:
        """Sample every getter."""
        self.record(master.clock.time_ns)

    def record(self, time_ns: int) -> None:
        """Count one cycle ending at ``time_ns`` and sample it (unless decimated away)."""
        self._count += 1
        if self._count % self.decimate:
            return
        values = self._sample()
        w = self._width
        if len(values) != w:
            raise CosimError(f"a signal sample does not fit the recorder: {len(values)} values "
                             f"for {w} signals")
        m = self._k - self._k_settled
        pend_t, pend_v = self._pend_t, self._pend_v
        if len(pend_t) != m or len(pend_v) != m * w:  # an interrupted record: not counted
            del pend_t[m:]
            del pend_v[m * w:]
        try:
            pend_v.extend(values)
        except (TypeError, OverflowError) as err:
            del pend_v[m * w:]  # a value that is no number: the sample is not recorded
            raise CosimError(f"a signal sample does not fit the recorder: {err}") from err
        pend_t.append(time_ns)
        self._k = k = self._k + 1
        self._n += 1
        if k == _CHUNK:
            try:
                self.flush()
            finally:
                if self.keep:
                    self._new_block()
                else:
                    self._k = self._k_settled = 0  # the one block is reused
                    del self._pend_t[:]
                    del self._pend_v[:]
                self._k_out = 0

    def flush(self) -> None:
        """Hand the samples recorded since the last hand-out to the listeners."""
        k0, k = self._k_out, self._k
        if k <= k0:
            return
        self._settle()
        self._k_out = k
        t, v = self._bt[k0:k], self._bv[k0:k]
        with np.errstate(invalid="ignore"):
            block_max = np.where(np.isfinite(v), np.abs(v), -np.inf).max(axis=0)
        np.maximum(self._max_abs, block_max, out=self._max_abs)
        for listener in self._listeners:
            listener(t, v)

    def on_stop(self, master: Clocked, error: BaseException | None) -> None:
        """Hand what the current block holds to the listeners (also after an error); the
        kept data stay available."""
        self.flush()

    @property
    def count(self) -> int:
        """Samples recorded so far."""
        return self._n

    def last(self, name: str) -> float:
        """The latest recorded value of one signal (NaN before the first sample)."""
        j = self.names.index(name)
        if self._n == 0:
            return math.nan
        self._settle()
        if self._k:
            return float(self._bv[self._k - 1, j])
        full = self._blocks_v[-2] if self.keep else self._bv  # the block just completed
        return float(full[-1, j])

    def max_abs(self, name: str) -> float:
        """The largest magnitude of one signal's finite samples so far (NaN if none)."""
        j = self.names.index(name)
        m = float(self._max_abs[j])
        self._settle()
        pending = self._bv[self._k_out:self._k, j]
        pending = pending[np.isfinite(pending)]
        if pending.size:
            m = max(m, float(np.max(np.abs(pending))))
        return m if m >= 0.0 else math.nan

    def _check_kept(self) -> None:
        if not self.keep:
            raise CosimError(
                "this SignalRecorder streams its blocks (keep=False) and keeps no samples: "
                "read them back from its signals file (cosim.signals.read_signals)"
            )

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """All samples as one (t, values) pair (joined once per new sample count)."""
        self._check_kept()
        self._settle()
        n = self._n
        if len(self._blocks_t) == 1:
            return self._bt[:n], self._bv[:n]
        if self._joined is None or self._joined[0] != n:
            t = np.concatenate(self._blocks_t)[:n]
            v = np.concatenate(self._blocks_v)[:n]
            self._joined = (n, t, v)
        return self._joined[1], self._joined[2]

    @property
    def t_ns(self) -> np.ndarray:
        """Sample times, ns (``keep=True`` only)."""
        return self._arrays()[0]

    def values(self, name: str) -> np.ndarray:
        """Recorded values of one signal (``keep=True`` only)."""
        return self._arrays()[1][:, self.names.index(name)]

    def as_dict(self) -> dict[str, np.ndarray]:
        """All signals by name, views (``keep=True`` only)."""
        v = self._arrays()[1]
        return {name: v[:, j] for j, name in enumerate(self.names)}

    def take_new(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The samples recorded since the last call (``keep=True`` only; a streaming
        consumer takes the blocks with :meth:`add_listener` instead)."""
        self._check_kept()
        self._settle()
        a, b = self.flushed, self._n
        self.flushed = b
        i0 = a // _CHUNK
        t = np.concatenate(self._blocks_t[i0:])[a - i0 * _CHUNK:b - i0 * _CHUNK]
        v = np.concatenate(self._blocks_v[i0:])[a - i0 * _CHUNK:b - i0 * _CHUNK]
        return t, {n: v[:, j].copy() for j, n in enumerate(self.names)}


class BusTrace:
    """Captures every frame on the bus through a listen-only sniffer bus.

    The sniffer is one more bus on the same channel (a virtual bus peer, or one more socket
    on a SocketCAN interface), so the capture sees exactly what the nodes see. An in-process
    sniffer records straight into a :class:`~drivers.frame_log.FrameLog`
    (:meth:`drivers.virtual_bus.FastVirtualBus.record`: no copy, no receive queue);
    any other sniffer is drained with non-blocking receives into the same log. Every
    ``drain_every`` cycles (:meth:`drain`; every cycle for a sniffer that is not in-process,
    whose receive queue is the kernel's) the log goes, in this order:

    * to the bus-load meters among ``listeners`` (:meth:`BusLoadMeter.count_log`), and to
      the other listeners as :class:`can.Message` objects;
    * to :attr:`kept` (``keep_frames``), for the Rerun recording, which empties it as it
      writes the frames;
    * to the trace file: a ``.log`` through :class:`~drivers.frame_log.CandumpWriter`
      (the bytes python-can's :class:`~can.io.canutils.CanutilsLogWriter` writes), every
      other format (``.asc``, ``.blf``, ``.csv``, ``.trc``, ...) through python-can's own
      :class:`can.Logger`.

    Parameters
    ----------
    sniffer : can.BusABC
        The bus to read.
    log_path : Path, optional
        Trace file; None records nothing to disk.
    listeners : list of can.Listener
        Additional listeners (e.g. :class:`drivers.busload.BusLoadMeter`).
    keep_frames : bool
        Keep every frame in :attr:`kept` until the recording takes it.
    drain_every : int
        Bus cycles between two drains of an in-process sniffer's log (16: the frames of 16
        cycles formatted and written in one go, which costs less per frame than one cycle's
        four; :meth:`on_stop` drains the rest, so the trace is complete at every stop).

    Attributes
    ----------
    kept : FrameLog or None
        The frames not yet taken by the recording (``keep_frames``), else None.
    """

    def __init__(
        self,
        sniffer: can.BusABC,
        log_path: Path | None = None,
        listeners: list[can.Listener] | None = None,
        keep_frames: bool = True,
        drain_every: int = 16,
    ) -> None:
        self.sniffer = sniffer
        self.log_path = log_path
        self._logger: CandumpWriter | can.Listener | None = None
        self.listeners = list(listeners or [])
        self.kept: FrameLog | None = FrameLog() if keep_frames else None
        self.log = FrameLog()  # filled from the sniffer's receive queue
        self._pump = FramePump(self.kept)
        record = getattr(sniffer, "record", None)
        self._tap: FrameTap | None = record() if callable(record) else None
        if drain_every < 1:
            raise ValueError(f"drain_every = {drain_every} must be >= 1")
        self.drain_every = drain_every if self._tap is not None else 1
        self._cycles = 0

    def on_start(self, master: Clocked | None) -> None:
        """Open the trace file."""
        if self.log_path is not None and self._logger is None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            if self.log_path.suffix.lower() == ".log":
                self._logger = CandumpWriter(self.log_path)
            else:
                self._logger = can.Logger(str(self.log_path))

    def drain(self) -> None:
        """Hand every pending frame to the listeners, the recording and the trace file.

        Raises
        ------
        OutputWriteError
            Once, when the trace file cannot be written (no space left on device): the
            logger is stopped, a text trace is cut back to its last whole line, and the
            frames that follow are still counted and handed to the listeners.
        """
        tap = self._tap
        if tap is None:
            log = self.log
            recv = self.sniffer.recv
            while True:
                msg = recv(0.0)
                if msg is None:
                    break
                log.add_received(msg)
        else:
            log = tap.take()
        logger = self._logger
        try:
            if isinstance(logger, CandumpWriter):
                self._pump.pump(log, self.listeners, logger, None)
            else:
                self._pump.pump(log, self.listeners, None, logger)
        except OSError as err:
            self._log_failed(err)
        finally:
            if tap is not None:
                tap.recycle(log)

    @property
    def count(self) -> int:
        """Frames seen so far (also those not yet drained)."""
        tap = self._tap
        return self._pump.count + (tap.pending() if tap is not None else 0)

    def on_cycle(self, master: Clocked) -> None:
        """Drain the sniffer every :attr:`drain_every` cycles."""
        self._cycles += 1
        if self._cycles >= self.drain_every:
            self._cycles = 0
            self.drain()

    def on_stop(self, master: Clocked | None, error: BaseException | None) -> None:
        """Drain once more and close the trace file (also after an error).

        Raises
        ------
        OutputWriteError
            When the rest of the trace cannot be written (see :meth:`drain`).
        """
        self.drain()
        if self._logger is not None:
            try:
                self._logger.stop()
            except OSError as err:
                self._log_failed(err)
            self._logger = None

    def _log_failed(self, err: OSError) -> None:
        """Stop the logger after a failed write, end a text trace on a whole line, raise."""
        from cosim.errors import OutputWriteError

        logger, self._logger = self._logger, None
        if logger is not None:
            try:
                logger.stop()
            except OSError:
                pass  # its buffer cannot be written either; the file is closed regardless
        path = self.log_path
        if path is not None and isinstance(
                logger, (CandumpWriter, can.io.generic.TextIOMessageWriter)):
            cut_to_last_line(path)
        reason = err.strerror or str(err)
        raise OutputWriteError(
            f"{reason[:1].lower()}{reason[1:]} writing the bus trace {path} (the trace is "
            "kept up to its last whole frame)", err.errno, str(path)) from err

    def close(self) -> None:
        """Stop logging and shut the sniffer down."""
        self.on_stop(None, None)
        self.sniffer.shutdown()


def cut_to_last_line(path: Path, window: int = 1 << 16) -> int:
    """Cut a text file back to the end of its last whole line (after a failed write left a
    part of one); the bytes cut."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            end = size
            while end > 0:
                start = max(0, end - window)
                fh.seek(start)
                i = fh.read(end - start).rfind(b"\n")
                if i >= 0:
                    keep = start + i + 1
                    break
                end = start
            else:
                keep = 0
        if keep < size:
            os.truncate(path, keep)
        return size - keep
    except OSError:
        return 0


class Progress:
    """A tqdm progress bar over simulated time, updated every ``every`` cycles.

    Parameters
    ----------
    total_s : float
        Simulated seconds this run will take (for the bar length).
    desc : str
        Label.
    every : int
        Update period in bus cycles.
    enabled : bool
        False disables the bar (tests, non-interactive use).
    """

    def __init__(self, total_s: float, desc: str, every: int = 200, enabled: bool = True) -> None:
        self.total_s = total_s
        self.desc = desc
        self.every = every
        self.enabled = enabled
        self._bar = None
        self._count = 0
        self._shown_s = 0.0

    def on_start(self, master: Clocked) -> None:
        """Open the bar."""
        if self.enabled and self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(
                total=round(self.total_s, 3), desc=self.desc, unit="sim s", leave=False,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} sim s "
                "[{elapsed}<{remaining}]",
            )

    def on_cycle(self, master: Clocked) -> None:
        """Advance the bar now and then."""
        self._count += 1
        if self._bar is not None and self._count % self.every == 0:
            now = master.clock.time_s
            self._bar.update(now - self._shown_s)
            self._shown_s = now

    def on_stop(self, master: Clocked, error: BaseException | None) -> None:
        """Close the bar."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
