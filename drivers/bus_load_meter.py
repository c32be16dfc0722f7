"""A python-can listener that measures the bus load over simulation time, window by window.

Each frame counts with its worst-case wire time (:func:`drivers.can_frame_bits.message_bits`)
at the meter's bit rates; a window over :data:`~drivers.periodic_load.LOAD_WARNING_PERCENT`
issues a :class:`~drivers.periodic_load.BusLoadWarning` (once per meter).

The windows start at the first SYNC. What comes before it is the bring-up (SDO
configuration, NMT): it has no simulation time of its own (every frame carries the time at
which the simulation waits), so binning it would show a burst of hundreds of percent that
the real bus spreads over the bring-up's wall time. It is counted apart
(:attr:`BusLoadMeter.setup_frames`, :attr:`BusLoadMeter.setup_time_s`).

Memory stays flat over runs of any length: :attr:`BusLoadMeter.windows` holds the latest
``keep_windows`` windows; the peak, the count over the limit and the mean cover all of them.
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from dataclasses import dataclass
from typing import Final

import can

from drivers.can_frame_bits import message_bits
from drivers.frame_log import (
    FLAG_BRS,
    FLAG_ERROR,
    FLAG_EXTENDED,
    FLAG_FD,
    FLAG_REMOTE,
    FrameLog,
    frame_flags,
)
from drivers.periodic_load import LOAD_WARNING_PERCENT, BusLoadWarning

#: The flags that set a frame's wire time (with its data length).
_FORMAT_FLAGS: Final = FLAG_EXTENDED | FLAG_REMOTE | FLAG_ERROR | FLAG_FD | FLAG_BRS


@dataclass
class LoadWindow:
    """Load measured over one window of simulation time.

    Attributes
    ----------
    start_s, end_s : float
        Window bounds, s of simulation time.
    frames : int
        Frames seen in the window.
    bits : float
        Worst-case bits of those frames (nominal-rate equivalent at the meter's rates).
    load_percent : float
        Bus time used, %.
    """

    start_s: float
    end_s: float
    frames: int
    bits: float
    load_percent: float


class BusLoadMeter(can.Listener):
    """A python-can listener that measures bus load over simulation time.

    Frames are binned by their timestamp (simulation time in lockstep) into windows of
    ``window_s``; a window whose load exceeds :data:`LOAD_WARNING_PERCENT` issues a
    :class:`BusLoadWarning` when it closes.

    Parameters
    ----------
    bitrate : int
        Nominal bit rate, bit/s.
    data_bitrate : int, optional
        CAN FD data bit rate, bit/s.
    window_s : float
        Window length, s of simulation time.
    sync_cob_id : int
        CAN-ID of SYNC (0x1005): the cyclic exchange, and the windows, start with it.
    keep_windows : int
        How many of the latest windows :attr:`windows` keeps (default 36 000: one simulated
        hour of 0.1 s windows).

    Attributes
    ----------
    windows : collections.deque of LoadWindow
        The latest closed windows (at most ``keep_windows``).
    setup_frames : int
        Frames before the first SYNC (the bring-up), not in the windows or the mean.
    setup_time_s : float
        Their wire time, s.
    """

    def __init__(
        self, bitrate: int, data_bitrate: int | None = None, *, window_s: float = 0.1,
        sync_cob_id: int = 0x080, keep_windows: int = 36_000,
    ) -> None:
        if bitrate <= 0 or (data_bitrate is not None and data_bitrate <= 0):
            raise ValueError(f"bit rates must be > 0, got {bitrate} / {data_bitrate}")
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f"window_s={window_s!r} must be finite and > 0")
        self.bitrate = bitrate
        self.data_bitrate = data_bitrate
        self.window_s = window_s
        if keep_windows < 1:
            raise ValueError(f"keep_windows={keep_windows!r} must be >= 1")
        self.windows: deque[LoadWindow] = deque(maxlen=keep_windows)
        self._peak_percent = 0.0
        self.total_frames = 0
        self.total_time_s = 0.0  # wire time of all frames, s
        self._first_s: float | None = None
        self._last_s = 0.0
        self._win_index = 0
        self._win_frames = 0
        self._win_time_s = 0.0
        # Worst-case stuffing depends on the frame format and length only: wire time, s, by
        # the format flags and data length.
        self._wire_s: dict[int, float] = {}
        self.windows_over_limit = 0
        self.sync_cob_id = sync_cob_id
        self.setup_frames = 0
        self.setup_time_s = 0.0

    def on_message_received(self, msg: can.Message) -> None:
        """Count one frame (called by a :class:`can.Notifier` or directly)."""
        self._count(msg.timestamp, msg.arbitration_id, frame_flags(msg, True),
                    len(msg.data), msg)

    def count_log(self, log: FrameLog) -> None:
        """Count every frame of ``log``, in order (the same as one
        :meth:`on_message_received` per frame)."""
        items = log.items
        for i in range(len(items)):
            item = items[i]
            self._count(item[2], item[0], item[3], len(item[1]), None, log, i)

    def _count(self, t: float, can_id: int, flags: int, n_data: int,
               msg: can.Message | None, log: FrameLog | None = None, i: int = 0) -> None:
        """Count one frame: ``flags`` as :attr:`FrameLog.flags`, ``n_data`` data bytes;
        ``msg`` (or frame ``i`` of ``log``) is only built into a message for the first
        frame of its format."""
        key = (flags & _FORMAT_FLAGS) | (n_data << 8)
        wire_s = self._wire_s.get(key, -1.0)
        if wire_s < 0.0:
            if msg is None:
                assert log is not None
                msg = log.message(i)
            wire_s = message_bits(msg).duration_s(self.bitrate, self.data_bitrate)
            self._wire_s[key] = wire_s
        if self._first_s is None:
            if can_id != self.sync_cob_id or flags & FLAG_EXTENDED:
                self.setup_frames += 1
                self.setup_time_s += wire_s
                return
            self._first_s = t
        index = int((t - self._first_s) // self.window_s)
        while index > self._win_index:
            self._close_window()
        self.total_frames += 1
        self.total_time_s += wire_s
        self._win_frames += 1
        self._win_time_s += wire_s
        self._last_s = max(self._last_s, t)

    def _close_window(self) -> None:
        assert self._first_s is not None
        start = self._first_s + self._win_index * self.window_s
        load = 100.0 * self._win_time_s / self.window_s
        window = LoadWindow(
            start_s=start,
            end_s=start + self.window_s,
            frames=self._win_frames,
            bits=self._win_time_s * self.bitrate,
            load_percent=load,
        )
        self.windows.append(window)
        self._peak_percent = max(self._peak_percent, load)
        if load > LOAD_WARNING_PERCENT:
            self.windows_over_limit += 1
        if load > LOAD_WARNING_PERCENT and self.windows_over_limit == 1:
            # Once per meter: every later window over the limit is counted, not repeated.
            warnings.warn(
                BusLoadWarning(
                    f"bus load {load:.1f} % at {self.bitrate} bit/s in sim time "
                    f"{start:.3f}..{start + self.window_s:.3f} s exceeds "
                    f"{LOAD_WARNING_PERCENT:.0f} %"
                ),
                stacklevel=3,
            )
        self._win_index += 1
        self._win_frames = 0
        self._win_time_s = 0.0

    def stop(self) -> None:
        """Close the current window (python-can Listener protocol)."""
        if self._first_s is not None and self._win_frames:
            self._close_window()

    @property
    def peak_percent(self) -> float:
        """Highest closed-window load, % (0 before the first window closes)."""
        return self._peak_percent

    def mean_percent(self, duration_s: float | None = None) -> float:
        """Mean load over ``duration_s`` of simulation time (default: first to last frame
        timestamp), %."""
        if self._first_s is None:
            return 0.0
        span = duration_s if duration_s is not None else self._last_s - self._first_s
        if span <= 0.0:
            span = self.window_s
        return 100.0 * self.total_time_s / span
