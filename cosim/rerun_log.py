"""Rerun recordings of a co-simulation run: the writer an observer uses.

The master loop never imports this module (docs/architecture.md "Observers"); a
Rerun observer owns one :class:`RerunRecorder` and hands it whole bus cycles, or larger
batches, of data. The writer is split by what each part holds; this module re-exports
their names, so ``from cosim.rerun_log import RerunRecorder`` keeps working:

* :mod:`cosim.rerun_conventions`: the ``sim_time`` timeline, entity paths, the errors, the
  strict-mode wrapper of every rerun call, the shared input checks and column names;
* :mod:`cosim.rerun_recorder`: :class:`RerunRecorder`, the ``.rrd`` file (and opt-in
  loopback gRPC stream, also for a whole run: :func:`live_view`), flush and close;
* :mod:`cosim.rerun_loggers`: the typed loggers the recorder inherits, scalar series
  (``send_columns`` with ``rr.Scalars.columns``, styling logged once as static data),
  text logs, PNG images (FRF and Bode plots drawn with matplotlib, since Rerun has no
  log-frequency axis) and the 3D ram box;
* :mod:`cosim.rerun_blueprint`: :func:`default_blueprint` and the generic blueprint.

Reading back is :mod:`cosim.rerun_read` (``rr.chunk.RrdReader(path).stream().collect()``
and the DataFusion view ``store.reader(index="sim_time", contents=...)``, rerun-sdk 0.41).
That view keeps **one row per time stamp and entity**, so the writer refuses repeated time
stamps in a scalar series, and the reader raises rather than return a series shorter than
what was logged. Text logs legitimately repeat time stamps (several CAN frames per bus
cycle), so they are read from the chunks themselves, every row in logging order.
"""

from __future__ import annotations

from cosim.rerun_blueprint import default_blueprint
from cosim.rerun_conventions import (
    BUS_FRAMES_ENTITY,
    LOOPBACK_BIND_IP,
    TEXT_LOG_LEVELS,
    TIMELINE,
    Color,
    RecordingError,
    RecordingInputError,
    RecordingNotFoundError,
)
from cosim.rerun_loggers import TypedLoggers
from cosim.rerun_recorder import LiveView, RerunRecorder, live_view

__all__ = [
    "BUS_FRAMES_ENTITY",
    "LOOPBACK_BIND_IP",
    "TEXT_LOG_LEVELS",
    "TIMELINE",
    "Color",
    "LiveView",
    "RecordingError",
    "RecordingInputError",
    "RecordingNotFoundError",
    "RerunRecorder",
    "TypedLoggers",
    "default_blueprint",
    "live_view",
]
