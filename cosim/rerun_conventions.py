"""Conventions shared by the Rerun writer, its blueprints and the reader.

docs/architecture.md "Rerun":

* One timeline, ``sim_time`` (:data:`TIMELINE`), a *duration* built from integer ns
  (``tick * tick_ns``, see :mod:`cosim.clock`); floats are never used for time.
* Entity paths follow ``/{machine}/{axis}/{signal}``, ``/{machine}/events`` and
  ``/bus/...`` (bus traffic on :data:`BUS_FRAMES_ENTITY`, EMCY telegrams on
  :data:`EMCY_ENTITY`); :func:`_check_entity` refuses anything rerun would have to escape.
  A series in a display unit is named by it (``following_error_um``, :data:`DISPLAY_UNITS`),
  the decoded CiA 402 state of an axis is ``/{machine}/{axis}/cia402_state``
  (:data:`STATE_SIGNAL`), limit lines are under ``/{machine}/limits/``.
* Rerun's own API only logs a warning on misuse unless "strict mode" is on; every rerun
  call of the writer runs inside :func:`_strict_rerun`, so a misuse raises
  :class:`RecordingError` instead of being swallowed.

This module also holds the errors of the writer and the reader, the input checks the
loggers share (times, colours), and the rerun 0.41 column names the reader reads back.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import rerun as rr
from rerun.error_utils import catch_and_log_exceptions

from cosim.errors import CosimError

#: The one timeline of every recording: simulation time as a duration, ns.
TIMELINE = "sim_time"
#: Entity of the CAN bus traffic text log.
BUS_FRAMES_ENTITY = "/bus/frames"
#: Address an opt-in gRPC server binds to: loopback only (rerun's default is every interface).
LOOPBACK_BIND_IP = "127.0.0.1"
#: Entity of the decoded EMCY telegrams (CiA 301), one ERROR text entry per error.
EMCY_ENTITY = "/bus/emcy"
#: Rerun's text log levels (``rr.TextLogLevel``), most to least severe.
TEXT_LOG_LEVELS = ("CRITICAL", "ERROR", "WARN", "INFO", "DEBUG", "TRACE")
#: Display units: an entity whose last part ends in ``_{suffix}`` holds its quantity in
#: ``unit``, i.e. the SI value times ``factor`` (``following_error_um``: µm = m × 1e6). The
#: SI series beside it (and ``summary.json``, the signals file) stay in SI units.
DISPLAY_UNITS: dict[str, tuple[str, float]] = {
    "um": ("µm", 1e6),
    "mm": ("mm", 1e3),
    "mm_s": ("mm/s", 1e3),
    "bar": ("bar", 1e-5),
    "kN": ("kN", 1e-3),
    "deg": ("°", 180.0 / math.pi),
}
#: Last path part of the decoded CiA 402 state beside an axis's ``statusword``.
STATE_SIGNAL = "cia402_state"

# Column names of the rerun 0.41 archetype components :mod:`cosim.rerun_read` reads back.
_SCALARS = "Scalars:scalars"
_TEXT = "TextLog:text"
_STATE = "StateChange:state"
_SERIES_NAMES = "SeriesLines:names"
_LEVEL = "TextLog:level"
_IMAGE_BLOB = "EncodedImage:blob"
_BOX_HALF_SIZES = "Boxes3D:half_sizes"
_BOX_CENTERS = "Boxes3D:centers"
_TRANSLATION = "Transform3D:translation"
_QUATERNION = "Transform3D:quaternion"
_ROW_ID = "rerun.controls.RowId"
_VIEW_CLASS = "ViewBlueprint:class_identifier"
_VIEW_ORIGIN = "ViewBlueprint:space_origin"
_VIEW_NAME = "ViewBlueprint:display_name"
_VIEW_QUERY = "ViewContents:query"
_VIEW_CONTENTS_SUFFIX = "/ViewContents"
_VIEW_RANGES = "VisibleTimeRanges:ranges"
_VIEW_RANGES_SUFFIX = "/VisibleTimeRanges"
_PROPERTIES_PREFIX = "/__properties"

# One path part: letters, digits and ``_ - .``; rerun would escape anything else, and a
# path that needs escaping is a typo in an observer, not a name we want in a recording.
_ENTITY_RE = re.compile(r"^(/[A-Za-z0-9_.\-]+)+$")

#: An sRGB colour as ``(r, g, b)`` or ``(r, g, b, a)``, each 0..255.
Color = tuple[int, int, int] | tuple[int, int, int, int]


class RecordingError(CosimError, RuntimeError):
    """A recording cannot be written or read (rerun disabled, closed recorder, bad file)."""


class RecordingInputError(CosimError, ValueError):
    """An argument to the recorder or reader is malformed; the message names it."""


class RecordingNotFoundError(CosimError, FileNotFoundError):
    """The ``.rrd`` file, its folder, or an image to log does not exist."""


@contextmanager
def _strict_rerun(what: str) -> Iterator[None]:
    """Run rerun calls so that misuse raises instead of becoming a warning.

    rerun wraps its API in ``catch_and_log_exceptions``, which turns errors into warnings
    unless strict mode is on; ``strict=True`` here sets it for this thread only, for the
    duration of the block, so other rerun users in the process are unaffected.
    """
    try:
        with catch_and_log_exceptions(context=what, strict=True):
            yield
    except (RecordingError, RecordingInputError):
        raise
    except Exception as err:
        raise RecordingError(f"rerun failed in {what}: {err}") from err


def _check_entity(entity: str) -> str:
    if not isinstance(entity, str) or not _ENTITY_RE.match(entity):
        raise RecordingInputError(
            f"entity path {entity!r} must look like /machine/axis/signal "
            "(parts of letters, digits, '_', '-', '.')"
        )
    return entity


def _check_times(t_ns: Any, what: str, *, strict: bool) -> np.ndarray:
    """Validate a 1-D integer ns array; ``strict`` asks for strictly increasing values."""
    t = np.asarray(t_ns)
    if t.ndim != 1:
        raise RecordingInputError(f"{what}: t_ns must be 1-D, got shape {t.shape}")
    if t.size and not np.issubdtype(t.dtype, np.integer):
        # Time is an integer tick count, never a float sum (docs/architecture.md "Time").
        raise RecordingInputError(f"{what}: t_ns must be integer ns, got dtype {t.dtype}")
    if t.size and t.dtype == np.uint64 and int(t.max()) > np.iinfo(np.int64).max:
        raise RecordingInputError(f"{what}: t_ns value {int(t.max())} overflows int64 ns")
    t = t.astype(np.int64, copy=False)
    if t.size > 1:
        steps = np.diff(t)
        bad = np.flatnonzero(steps <= 0) if strict else np.flatnonzero(steps < 0)
        if bad.size:
            i = int(bad[0])
            order = "strictly increasing" if strict else "non-decreasing"
            raise RecordingInputError(
                f"{what}: t_ns must be {order}; t_ns[{i}]={t[i]} then t_ns[{i + 1}]={t[i + 1]}"
            )
    return t


def display_entity(entity: str, suffix: str) -> str:
    """The display series of ``entity`` in the unit of ``suffix`` (a key of
    :data:`DISPLAY_UNITS`): ``/m/x/following_error`` and ``"um"`` give
    ``/m/x/following_error_um``.

    Raises
    ------
    RecordingInputError
        For an unknown suffix or a bad entity path.
    """
    if suffix not in DISPLAY_UNITS:
        raise RecordingInputError(f"display unit suffix {suffix!r} is not one of "
                                  f"{', '.join(DISPLAY_UNITS)}")
    return _check_entity(f"{entity}_{suffix}")


def _check_color(color: Any, what: str) -> list[int]:
    c = list(color)
    if len(c) not in (3, 4) or not all(isinstance(v, (int, np.integer)) for v in c):
        raise RecordingInputError(f"{what}: colour {color!r} must be 3 or 4 integers")
    if not all(0 <= int(v) <= 255 for v in c):
        raise RecordingInputError(f"{what}: colour {color!r} has a channel outside 0..255")
    return [int(v) for v in c]


def _time_column(t: np.ndarray) -> list[rr.TimeColumn]:
    # A zero-copy view: int64 ns reinterpreted as timedelta64[ns] makes a duration timeline.
    return [rr.TimeColumn(TIMELINE, duration=t.view("timedelta64[ns]"))]

