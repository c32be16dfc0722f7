"""Observers of the master: signal recording, bus trace and load, progress.

Each observer follows :class:`cosim.master.CycleObserver`. They only read the simulation.
The Rerun observer is in :mod:`cosim.rerun_observer`, so nothing here imports rerun.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import can
import numpy as np

if TYPE_CHECKING:
    from cosim.master import LockstepMaster

_CHUNK = 4096


class SignalRecorder:
    """Records named scalar signals once per bus cycle into growing NumPy arrays.

    Parameters
    ----------
    names : list of str
        Entity paths of the signals (``/ballscrew/x/position``); units go with the names.
    sample : callable
        Returns one value per name, in that order, read after each cycle. One call per
        cycle (rather than a getter per signal) keeps the observer cheap in the hot loop.
    decimate : int
        Record every ``decimate``-th cycle.
    """

    def __init__(
        self, names: list[str], sample: Callable[[], tuple[float, ...]], decimate: int = 1
    ) -> None:
        if decimate < 1:
            raise ValueError(f"decimate = {decimate} must be >= 1")
        self.names = list(names)
        self._sample = sample
        self.decimate = decimate
        # Fixed-size blocks, never copied while recording: growing one array by doubling
        # would copy megabytes in a single cycle (a 1–3 ms stall of a real-time run).
        self._blocks_t: list[np.ndarray] = []
        self._blocks_v: list[np.ndarray] = []
        self._new_block()
        self._n = 0
        self._count = 0
        self._joined: tuple[int, np.ndarray, np.ndarray] | None = None
        self.flushed = 0  # samples already handed to :meth:`take_new`

    def _new_block(self) -> None:
        self._bt = np.zeros(_CHUNK, dtype=np.int64)
        self._bv = np.zeros((_CHUNK, len(self.names)))
        self._blocks_t.append(self._bt)
        self._blocks_v.append(self._bv)
        self._k = 0  # samples in the current block

    def on_start(self, master: LockstepMaster) -> None:
        """Nothing to prepare."""

    def on_cycle(self, master: LockstepMaster) -> None:
        """Sample every getter."""
        self._count += 1
        if self._count % self.decimate:
            return
        if self._k == _CHUNK:
            self._new_block()
        k = self._k
        self._bt[k] = master.clock.time_ns
        self._bv[k] = self._sample()
        self._k = k + 1
        self._n += 1

    def on_stop(self, master: LockstepMaster, error: BaseException | None) -> None:
        """Nothing to release; the data stay available."""

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """All samples as one (t, values) pair (joined once per new sample count)."""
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
        """Sample times, ns."""
        return self._arrays()[0]

    def values(self, name: str) -> np.ndarray:
        """Recorded values of one signal."""
        return self._arrays()[1][:, self.names.index(name)]

    def as_dict(self) -> dict[str, np.ndarray]:
        """All signals by name (views)."""
        v = self._arrays()[1]
        return {name: v[:, j] for j, name in enumerate(self.names)}

    def take_new(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The samples recorded since the last call (for chunked streaming)."""
        a, b = self.flushed, self._n
        self.flushed = b
        i0 = a // _CHUNK
        t = np.concatenate(self._blocks_t[i0:])[a - i0 * _CHUNK:b - i0 * _CHUNK]
        v = np.concatenate(self._blocks_v[i0:])[a - i0 * _CHUNK:b - i0 * _CHUNK]
        return t, {n: v[:, j].copy() for j, n in enumerate(self.names)}


class BusTrace:
    """Captures every frame on the bus through a listen-only sniffer bus.

    The sniffer is one more python-can bus on the same channel (a virtual bus peer, or one
    more socket on a SocketCAN interface), so the capture sees exactly what the nodes see.
    Frames go to python-can's own :class:`can.Logger` (``.log`` candump style, ``.asc``,
    ``.blf``, ... by extension) and to any extra listeners (bus load, Rerun).

    Parameters
    ----------
    sniffer : can.BusABC
        The bus to read; it is drained after each cycle with non-blocking receives.
    log_path : Path, optional
        Trace file; None records nothing to disk.
    listeners : list of can.Listener
        Additional listeners (e.g. :class:`drivers.busload.BusLoadMeter`).
    keep_frames : bool
        Keep (timestamp, id, data) of every frame in memory for the recording.
    """

    def __init__(
        self,
        sniffer: can.BusABC,
        log_path: Path | None = None,
        listeners: list[can.Listener] | None = None,
        keep_frames: bool = True,
    ) -> None:
        self.sniffer = sniffer
        self.log_path = log_path
        self._logger: can.Listener | None = None
        self.listeners = list(listeners or [])
        self.keep_frames = keep_frames
        self.frames: list[tuple[float, int, bytes]] = []
        self.count = 0

    def on_start(self, master: LockstepMaster | None) -> None:
        """Open the trace file."""
        if self.log_path is not None and self._logger is None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._logger = can.Logger(str(self.log_path))

    def drain(self) -> None:
        """Hand every pending frame to the logger and listeners."""
        recv = self.sniffer.recv
        while True:
            msg = recv(0.0)
            if msg is None:
                return
            self.count += 1
            if self._logger is not None:
                self._logger(msg)
            for lst in self.listeners:
                lst(msg)
            if self.keep_frames:
                self.frames.append((msg.timestamp, msg.arbitration_id, bytes(msg.data)))

    def on_cycle(self, master: LockstepMaster) -> None:
        """Drain the sniffer."""
        self.drain()

    def on_stop(self, master: LockstepMaster | None, error: BaseException | None) -> None:
        """Drain once more and close the trace file (also after an error)."""
        self.drain()
        if self._logger is not None:
            self._logger.stop()
            self._logger = None

    def close(self) -> None:
        """Stop logging and shut the sniffer down."""
        self.on_stop(None, None)
        self.sniffer.shutdown()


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

    def on_start(self, master: LockstepMaster) -> None:
        """Open the bar."""
        if self.enabled and self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(
                total=round(self.total_s, 3), desc=self.desc, unit="sim s", leave=False,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} sim s "
                "[{elapsed}<{remaining}]",
            )

    def on_cycle(self, master: LockstepMaster) -> None:
        """Advance the bar now and then."""
        self._count += 1
        if self._bar is not None and self._count % self.every == 0:
            now = master.clock.time_s
            self._bar.update(now - self._shown_s)
            self._shown_s = now

    def on_stop(self, master: LockstepMaster, error: BaseException | None) -> None:
        """Close the bar."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
