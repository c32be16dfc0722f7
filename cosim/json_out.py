"""Strict JSON output: every JSON file the tool writes goes through :func:`write_json`.

JSON has no NaN or infinity; Python's ``json`` writes them as the bare words ``NaN`` and
``Infinity`` by default, which strict parsers (JavaScript's ``JSON.parse``, ``jq``, Rust's
serde, ``json.loads(..., parse_constant=...)``) reject. So:

* :func:`to_json_value` turns a result into plain JSON values: NaN and ±inf become ``null``
  (a writer that knows *why* a number is missing puts the reason beside it, e.g.
  ``"final_position_error_m": null, "final_position_error_note": "ended mid-move"``), NumPy
  scalars and arrays become numbers and lists, paths become strings;
* :func:`dumps` serialises with ``allow_nan=False``, so a non-finite number that slipped
  through raises instead of being written;
* :func:`write_json` writes the file atomically: a temporary file in the same folder,
  flushed to disk, then :func:`os.replace`. A reader (or a run killed meanwhile) sees the old
  file or the new one, never half of one;
* :func:`loads_strict` is the matching reader, for tests and for tools that check a file.
"""

from __future__ import annotations

import contextlib
import enum
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path, PurePath
from typing import Any


def to_json_value(value: Any) -> Any:
    """A copy of ``value`` made of JSON values only (NaN and ±inf become None).

    Dict keys become strings; tuples, lists, sets and NumPy arrays become lists; NumPy
    scalars their Python values; paths strings; enum members their names.

    Raises
    ------
    TypeError
        For a value JSON cannot represent (named by its type).
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): to_json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [to_json_value(v) for v in value]
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, enum.Enum):
        return value.name
    if hasattr(value, "tolist") and hasattr(value, "dtype"):  # NumPy array or scalar
        return to_json_value(value.tolist())
    if hasattr(value, "item") and not isinstance(value, (bytes, bytearray)):
        return to_json_value(value.item())
    raise TypeError(f"{type(value).__name__} value {value!r} is not JSON serialisable")


def dumps(obj: Any, *, indent: int | None = 2) -> str:
    """``obj`` as strict JSON text (see the module docstring), ending in a newline."""
    return json.dumps(to_json_value(obj), indent=indent, allow_nan=False) + "\n"


def atomic_write_text(path: Path, text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (temporary file, fsync, :func:`os.replace`).

    On any error the temporary file is removed and the previous ``path`` (if any) is left as
    it was; the error propagates.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding=encoding) as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


def write_json(path: Path, obj: Any, *, indent: int | None = 2) -> Path:
    """Write ``obj`` to ``path`` as strict JSON, atomically; returns ``path``."""
    return atomic_write_text(Path(path), dumps(obj, indent=indent))


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON (strict parsers reject it)")


def loads_strict(text: str) -> Any:
    """Parse JSON text, refusing ``NaN``, ``Infinity`` and ``-Infinity`` (ValueError)."""
    return json.loads(text, parse_constant=_reject_constant)


__all__ = ["atomic_write_text", "dumps", "loads_strict", "to_json_value", "write_json"]
