"""Per-cycle signals on disk: written block by block as a run goes, read back in one call.

A run's signals (:class:`cosim.observers.SignalRecorder`) go to ``signals.arrow`` in its
output folder: an `Arrow IPC file <https://arrow.apache.org/docs/format/Columnar.html>`_
(Feather v2) with an int64 column ``t_ns`` and one float64 column per signal, one record
batch per recorder block (4096 samples; the file opens with an empty batch, so that its schema
is on disk from the start). Each signal's unit is in its field's metadata
(``unit``) and all of them, as JSON, in the schema metadata (``cosim.units``), next to what
the writer was told of the run (machine, entity prefix, decimation).

Why this format:

* A block goes to the operating system as soon as it is complete, in one
  :meth:`SignalWriter.write` of about 0.15 ms for 4096 x 9 values (a Parquet row group of the
  same block costs about 3 ms, up to 20 ms): the run's memory stays flat and a real-time
  cycle is not stalled.
* A finished file is a standard Arrow IPC file: ``pyarrow.feather.read_table(path)``,
  ``pandas.read_feather(path)`` or ``polars.read_ipc(path)`` open it in one call.
* A run killed on the spot (SIGKILL, a crashed FMU) leaves a file without its footer. An
  unfinished Parquet file cannot be read at all (its metadata is in the footer); an Arrow IPC
  file is the IPC *stream* format between its leading magic and the footer, so
  :func:`read_signals` reads every block that was complete before the kill. (Blocks are
  handed to the OS, not synced to the disk: a power cut may lose what the OS had not yet
  written.)

``read_signals(out_dir)`` reads either layout back as one series, bit for bit.

**Ring buffer** (``[output] ring_buffer_s``, for served machines that run for days): the blocks
go to numbered parts ``signals/part-000000.arrow``, ``part-000001.arrow``, ...; a new part
starts when the current one spans a quarter of ``ring_buffer_s``, and a part that ended more
than ``ring_buffer_s`` before the newest sample is deleted. The folder then holds between
``ring_buffer_s`` and 1.25 x ``ring_buffer_s`` of the latest signals, whatever the run's
length.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np
import pyarrow as pa
from pyarrow import ipc

from cosim.errors import CosimError, OutputWriteError

#: The signals file of a run in its output folder.
SIGNALS_FILE = "signals.arrow"
#: The folder of a ring buffer's parts (``part-000000.arrow``, ...) in the output folder.
PARTS_DIR = "signals"
#: The time column, int64 ns.
TIME_COLUMN = "t_ns"
#: Schema metadata key holding ``{column: unit}`` as JSON.
UNITS_KEY = "cosim.units"

_MAGIC = b"ARROW1\x00\x00"  # an IPC file's leading magic and padding: the stream follows


class SignalFileError(CosimError, OSError):
    """A signals file or folder is missing or cannot be read."""


@dataclass(frozen=True)
class SignalData:
    """A run's signals as read back by :func:`read_signals`.

    Attributes
    ----------
    t_ns : numpy.ndarray
        Time of each sample, int64 ns, increasing.
    signals : dict of str to numpy.ndarray
        float64 values of each signal, each of the length of ``t_ns``, in file order.
    units : dict of str to str
        Unit of each signal (``""`` for none).
    metadata : dict of str to str
        What the writer recorded of the run (e.g. ``machine``, ``entity``, ``decimation``).
    complete : bool
        True when every file was closed by its writer; False when the run was killed and
        only the blocks complete before that were read.
    """

    t_ns: np.ndarray
    signals: dict[str, np.ndarray]
    units: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, str] = field(default_factory=dict)
    complete: bool = True


class SignalWriter:
    """Writes signals block by block to ``signals.arrow`` (or to ring-buffer parts).

    Parameters
    ----------
    out_dir : pathlib.Path
        The run's output folder (created). A signals file or parts folder left there by an
        earlier run is removed, so the folder holds this run's signals only.
    columns : sequence of str
        Column names of the signals, in the order of the values handed to :meth:`write`.
    units : mapping of str to str, optional
        Unit per column.
    metadata : mapping of str to str, optional
        Further schema metadata (machine, entity prefix, ...).
    ring_buffer_s : float
        0 (the default) keeps every block in one file; a positive span keeps only about the
        last ``ring_buffer_s`` of simulated time, in parts (see the module docstring).

    Raises
    ------
    ValueError
        If a column is named ``t_ns`` or twice, or ``ring_buffer_s`` is negative.
    OutputWriteError
        If the file cannot be created.
    """

    def __init__(
        self,
        out_dir: Path,
        columns: Sequence[str],
        units: Mapping[str, str] | None = None,
        *,
        metadata: Mapping[str, str] | None = None,
        ring_buffer_s: float = 0.0,
    ) -> None:
        columns = list(columns)
        if TIME_COLUMN in columns or len(set(columns)) != len(columns):
            raise ValueError(f"signal columns {columns} repeat a name or use {TIME_COLUMN!r}")
        if not ring_buffer_s >= 0.0:
            raise ValueError(f"ring_buffer_s = {ring_buffer_s!r} must be >= 0")
        units = dict(units or {})
        self.columns = columns
        self.out_dir = Path(out_dir)
        self.ring_ns = round(ring_buffer_s * 1e9)
        meta = {str(k): str(v) for k, v in (metadata or {}).items()}
        meta[UNITS_KEY] = json.dumps({c: units.get(c, "") for c in columns})
        self.schema = pa.schema(
            [pa.field(TIME_COLUMN, pa.int64(), metadata={"unit": "ns"})]
            + [pa.field(c, pa.float64(), metadata={"unit": units.get(c, "")}) for c in columns],
            metadata=meta,
        )
        self.blocks = 0  # blocks written (the empty first batch not counted)
        self.rows = 0  # samples written
        self._sink: pa.NativeFile | None = None
        self._writer: ipc.RecordBatchFileWriter | None = None
        self._part = 0  # number of the ring buffer's current part
        self._part_rows = 0
        self._part_t0 = 0
        self._parts: list[tuple[Path, int]] = []  # (file, its last t_ns), oldest first
        self._closed = False
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            _remove_signals(self.out_dir)
            if self.ring_ns:
                (self.out_dir / PARTS_DIR).mkdir()
                self._parts.append((self.path, -1))
            self._open(self.path)
        except OSError as err:
            raise OutputWriteError(f"cannot create the signals file in {self.out_dir}: {err}",
                                   err.errno, str(self.path)) from err

    @property
    def path(self) -> Path:
        """The file being written (the current part of a ring buffer)."""
        if not self.ring_ns:
            return self.out_dir / SIGNALS_FILE
        return self.out_dir / PARTS_DIR / f"part-{self._part:06d}.arrow"

    def _open(self, path: Path) -> None:
        # An OSFile is unbuffered: every message reaches the OS when write_batch returns.
        self._sink = pa.OSFile(str(path), "wb")
        self._writer = ipc.new_file(self._sink, self.schema)
        # An empty first batch puts the schema (and the units) on disk at once, so a run
        # killed before its first block still leaves a readable file.
        self._writer.write_batch(self._batch(np.zeros(0, dtype=np.int64),
                                             np.zeros((0, len(self.columns)))))

    def _batch(self, t_ns: np.ndarray, values: np.ndarray) -> pa.RecordBatch:
        arrays = [_arrow(t_ns, pa.int64())]
        arrays += [_arrow(values[:, j], pa.float64()) for j in range(len(self.columns))]
        return pa.RecordBatch.from_arrays(arrays, schema=self.schema)

    def _close_file(self) -> None:
        if self._writer is not None:
            self._writer.close()  # the footer: a standard IPC file from here on
            self._writer = None
        if self._sink is not None:
            self._sink.close()
            self._sink = None

    def write(self, t_ns: np.ndarray, values: np.ndarray) -> None:
        """Append one block: ``t_ns`` shape ``(n,)``, ``values`` shape ``(n, len(columns))``.

        The arrays are copied into the file before this returns; the caller may reuse them.

        Raises
        ------
        ValueError
            After :meth:`close`, or on a shape mismatch.
        OutputWriteError
            If the write fails (no space left on device, ...): the blocks written before stay
            readable.
        """
        if self._closed:
            raise ValueError(f"the signals writer of {self.out_dir} is closed")
        n = len(t_ns)
        if values.shape != (n, len(self.columns)):
            raise ValueError(
                f"block of shape {values.shape} for {n} samples of {len(self.columns)} signals"
            )
        if n == 0:
            return
        batch = self._batch(t_ns, values)
        try:
            if self.ring_ns:
                self._rotate(int(t_ns[0]), int(t_ns[-1]))
            assert self._writer is not None
            self._writer.write_batch(batch)
        except OSError as err:
            raise OutputWriteError(f"cannot write the signals to {self.path}: {err}",
                                   err.errno, str(self.path)) from err
        self.blocks += 1
        self.rows += n
        if self.ring_ns:
            self._part_rows += n
            self._parts[-1] = (self._parts[-1][0], int(t_ns[-1]))
            self._drop_old(int(t_ns[-1]))

    def _rotate(self, t_first: int, t_last: int) -> None:
        """Before a block: start a new part if the block would make the current one span
        more than a quarter of the ring."""
        if self._part_rows and t_last - self._part_t0 > self.ring_ns // 4:
            self._close_file()
            self._part += 1
            self._part_rows = 0
            self._open(self.path)
            self._parts.append((self.path, -1))
        if not self._part_rows:
            self._part_t0 = t_first

    def _drop_old(self, t_newest: int) -> None:
        """Delete the parts that ended more than the ring before the newest sample."""
        while len(self._parts) > 1 and self._parts[0][1] < t_newest - self.ring_ns:
            path, _ = self._parts.pop(0)
            path.unlink(missing_ok=True)

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    def close(self) -> None:
        """Write the footer and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._close_file()
        except OSError as err:
            raise OutputWriteError(f"cannot close {self.path}: {err}", err.errno,
                                   str(self.path)) from err

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _arrow(x: np.ndarray, kind: pa.DataType) -> pa.Array:
    """A NumPy column as an Arrow array over one contiguous copy of it.

    ``pa.array`` would do, but its first call imports pandas (about 50 MB of resident
    memory and 0.2 s) to check whether the input is a pandas object.
    """
    x = np.ascontiguousarray(x, dtype=kind.to_pandas_dtype())
    return pa.Array.from_buffers(kind, len(x), [None, pa.py_buffer(x)])


def _remove_signals(out_dir: Path) -> None:
    (out_dir / SIGNALS_FILE).unlink(missing_ok=True)
    parts = out_dir / PARTS_DIR
    if parts.is_dir():
        for p in parts.glob("part-*.arrow"):
            p.unlink()
        parts.rmdir()


def signal_files(path: Path) -> list[Path]:
    """The signals files of an output folder, oldest first (or ``[path]`` for a file).

    Raises
    ------
    SignalFileError
        If ``path`` is neither a signals file nor a folder holding signals.
    """
    path = Path(path)
    if path.is_file():
        return [path]
    if (path / SIGNALS_FILE).is_file():
        return [path / SIGNALS_FILE]
    parts = sorted((path / PARTS_DIR).glob("part-*.arrow")) if path.is_dir() else []
    if parts:
        return parts
    raise SignalFileError(
        f"{str(path)!r} holds no signals ({SIGNALS_FILE} or {PARTS_DIR}/part-*.arrow)"
    )


def _read_file(path: Path, columns: list[str] | None) -> tuple[pa.Table, bool]:
    """One file as a table, and whether it was complete (had its footer)."""
    try:
        source = pa.OSFile(str(path), "rb")
    except FileNotFoundError:
        raise
    except OSError as err:
        raise SignalFileError(f"cannot open {str(path)!r}: {err}") from err
    with source:
        return _read_source(path, source, columns)


def _read_source(path: Path, source: pa.NativeFile, columns: list[str] | None
                 ) -> tuple[pa.Table, bool]:
    try:
        table = ipc.open_file(source).read_all()
        complete = True
    except pa.ArrowInvalid:
        # No footer: the run was killed. Read the stream after the magic, block by block,
        # up to the first one that was not written completely.
        source.seek(0)
        if source.read(len(_MAGIC)) != _MAGIC:
            raise SignalFileError(f"{str(path)!r} is not an Arrow IPC signals file") from None
        try:
            reader = ipc.open_stream(source)
        except (pa.ArrowInvalid, OSError) as err:
            raise SignalFileError(
                f"{str(path)!r} ends before its schema (killed at its start?): {err}"
            ) from err
        batches = []
        while True:
            try:
                batches.append(reader.read_next_batch())
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError):  # the block being written at the kill
                break
        table = pa.Table.from_batches(batches, schema=reader.schema)
        complete = False
    if columns is not None:
        missing = [c for c in columns if c not in table.schema.names]
        if missing:
            raise SignalFileError(f"{str(path)!r} has no signal {missing}")
        table = table.select([TIME_COLUMN, *columns])
    return table, complete


def _numpy(column: pa.ChunkedArray, kind: pa.DataType) -> np.ndarray:
    """A column as one writable NumPy array, bit for bit (not through ``to_numpy``, whose
    first call imports pandas, about 50 MB)."""
    dtype = np.dtype(kind.to_pandas_dtype())
    parts = []
    for chunk in column.chunks:
        if chunk.type != kind:
            chunk = chunk.cast(kind)
        if chunk.null_count:
            parts.append(np.asarray(chunk.to_numpy(zero_copy_only=False), dtype=dtype))
        else:
            parts.append(np.frombuffer(chunk.buffers()[1], dtype=dtype, count=len(chunk),
                                       offset=chunk.offset * dtype.itemsize))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)


def read_signals(path: Path, columns: Sequence[str] | None = None) -> SignalData:
    """Read a run's signals back as one series, bit for bit as recorded.

    Parameters
    ----------
    path : pathlib.Path
        The run's output folder (``signals.arrow``, or a ring buffer's ``signals/`` parts),
        or one signals file.
    columns : sequence of str, optional
        Read only these signals (``t_ns`` always comes).

    Returns
    -------
    SignalData
        ``t_ns``, ``signals`` by name, ``units``, the run's ``metadata`` and whether every
        file was ``complete`` (False for a killed run: every block written before the kill).

    Raises
    ------
    SignalFileError
        If there are no signals at ``path``, a file is not a signals file, or a requested
        signal is missing.

    Examples
    --------
    >>> data = read_signals(Path("results/ballscrew-cnc"))  # doctest: +SKIP
    >>> data.t_ns, data.signals["following_error"], data.units["following_error"]
    """
    cols = None if columns is None else list(columns)
    tables: list[pa.Table] = []
    complete = True
    for f in signal_files(Path(path)):
        try:
            table, done = _read_file(f, cols)
        except FileNotFoundError:  # a ring-buffer part deleted while we listed the folder
            continue
        tables.append(table)
        complete = complete and done
    if not tables:
        raise SignalFileError(f"{str(path)!r} holds no readable signals")
    schema = tables[0].schema
    table = pa.concat_tables(tables)
    meta = {k.decode(): v.decode() for k, v in (schema.metadata or {}).items()}
    units = json.loads(meta.pop(UNITS_KEY, "{}"))
    t = _numpy(table.column(TIME_COLUMN), pa.int64())
    names = [n for n in table.schema.names if n != TIME_COLUMN]
    signals = {n: _numpy(table.column(n), pa.float64()) for n in names}
    return SignalData(t, signals, {n: units.get(n, "") for n in names}, meta, complete)


__all__ = [
    "PARTS_DIR",
    "SIGNALS_FILE",
    "SignalData",
    "SignalFileError",
    "SignalWriter",
    "read_signals",
    "signal_files",
]
