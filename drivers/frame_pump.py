"""Once per bus cycle, the frames of a trace's :class:`~drivers.frame_log.FrameLog` go to
its consumers: :class:`FramePump` (compiled with the hot path, :mod:`drivers.compiled`).

The consumers, in this order: the bus-load meters (:meth:`BusLoadMeter.count_log`), any
other python-can listener (one :class:`can.Message` per frame), the frames kept for the
recording, and the trace file (a :class:`~drivers.frame_log.CandumpWriter`, or a python-can
writer fed one message per frame). :class:`cosim.observers.BusTrace` is its user.
"""

from __future__ import annotations

from typing import Any

from drivers.bus_load_meter import BusLoadMeter
from drivers.frame_log import CandumpWriter, FrameLog


class FramePump:
    """Empties a :class:`FrameLog` into a trace's consumers.

    Parameters
    ----------
    kept : FrameLog or None
        Where the frames are kept for the recording (None: not kept).

    Attributes
    ----------
    count : int
        Frames pumped so far (counted before they are handed on, so a frame whose trace
        write failed is counted too).
    """

    def __init__(self, kept: FrameLog | None) -> None:
        self.kept = kept
        self.count = 0

    def pump(self, log: FrameLog, listeners: list[Any], writer: CandumpWriter | None,
             logger: Any) -> int:
        """Hand every frame of ``log`` on, then empty it; the number of frames.

        Parameters
        ----------
        log : FrameLog
            The frames received since the last call.
        listeners : list
            :class:`BusLoadMeter` objects and other python-can listeners.
        writer : CandumpWriter or None
            The ``.log`` trace.
        logger : can.Listener or None
            A python-can writer for every other trace format (used when ``writer`` is None).

        Raises
        ------
        OSError
            From the trace file; everything else has had the frames, and the log is empty.
        """
        n = len(log)
        if n == 0:
            return 0
        self.count += n
        try:
            others: list[Any] = []
            for lst in listeners:
                if isinstance(lst, BusLoadMeter):
                    lst.count_log(log)
                else:
                    others.append(lst)
            if others:
                for i in range(n):
                    msg = log.message(i)
                    for lst in others:
                        lst(msg)
            if self.kept is not None:
                self.kept.extend(log)
            if writer is not None:
                writer.write_log(log)
            elif logger is not None:
                for i in range(n):
                    logger(log.message(i))
        finally:
            log.clear()
        return n
