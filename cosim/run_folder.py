"""The output folder of a run: claimed before the run, owned while it runs, closed with a
status (``cosim run``, ``cnc``, ``machine`` and ``sweep``).

**Claim** (:meth:`RunFolder.open`, called once the arguments and the machine file are
validated, so that a run refused with exit code 2 creates nothing):

* a new or empty folder is used as it is;
* a folder holding an earlier run of this tool (it has a ``summary.json``) is renamed to
  ``<out>.previous`` (a sibling), and the run starts in a fresh, empty ``<out>``: old and new
  results are never mixed. An older ``<out>.previous`` is replaced, but only when it holds
  nothing but files this tool writes (its ``summary.json``, report, plots, recording, the
  trace its summary names, ``points/``...); the move is said on stderr;
* anything else is refused with :class:`~cosim.errors.OutputFolderError` (exit code 2): a
  file, a folder holding files this tool did not write, an ``<out>.previous`` holding such
  files, a folder a still-running ``cosim`` writes into. No user file is ever deleted.

**Running**: ``summary.json`` is written first, with ``"status": "running"``, the command,
its arguments, the start time, host and process id; it is rewritten (atomically, strict
JSON: :mod:`cosim.json_out`) as steps complete (:func:`step_done`). A run killed by SIGKILL,
which no program can handle, so leaves a summary that says ``running`` and what it
completed. A small reserve file (``.cosim-reserve``) holds disk space back for the final
summary: it is deleted before that summary is written, so a run that filled the disk still
records that it failed and why.

**Close** (:meth:`RunFolder.close`): ``summary.json`` gets its final ``status``:
``complete`` (the run went to its end; its checks may still have failed), ``interrupted``
(SIGINT, SIGTERM: :class:`Interrupted`) or ``failed`` (an error, e.g. no space left on
device), with ``completed`` (the steps done), ``error`` and ``error_kind``, ``ended_at`` and
``files`` (what the folder holds). A Rerun recording cut mid-message (a full disk) is cut
back to its last whole message, so it reads back up to that point. A run refused with exit
code 2 or 3 after the claim is rolled back: what it wrote is removed and the earlier run is
moved back.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import signal
import socket
import sys
import threading
from collections.abc import Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, Self

from cosim.errors import OutputFolderError, OutputWriteError, ScenarioError
from cosim.json_out import write_json

TOOL = "feeddrive-cosim"
SUMMARY = "summary.json"
PREVIOUS_SUFFIX = ".previous"
RESERVE = ".cosim-reserve"
_RESERVE_BYTES = 256 * 1024

#: Files and folders this tool writes into an output folder, beside ``*.png`` plots and the
#: bus trace its ``summary.json`` names (``trace``).
TOOL_FILES = frozenset({
    SUMMARY, "report.md", "recording.rrd", "signals.arrow", "signals.npz", "bus.log",
    "table.csv", "table.md",
    "P_identified.uff", "replay.json", "points", "signals", RESERVE,
    "gains.toml", "measurement", "confirmation", "traces.npz", "drives",
})
TOOL_SUFFIXES = (".png", ".nc", ".dcf", ".cdcf", ".dbc")
#: The folder of the drives' device configuration files (:mod:`cosim.cnc.bringup_outputs`).
DRIVES = "drives"

#: The values of ``summary.json``'s ``status``.
STATUSES = ("running", "complete", "interrupted", "failed")


class Interrupted(KeyboardInterrupt):
    """A termination signal (SIGTERM, SIGHUP) handled as Ctrl-C is: raised by the handler
    :func:`signals_as_interrupt` installs, caught wherever KeyboardInterrupt is."""

    def __init__(self, signame: str = "SIGTERM") -> None:
        super().__init__(signame)
        self.signame = signame


def interruption_name(err: BaseException) -> str:
    """``SIGINT`` for a plain KeyboardInterrupt, else the signal an :class:`Interrupted` names."""
    return err.signame if isinstance(err, Interrupted) else "SIGINT"


@contextlib.contextmanager
def signals_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM (and SIGHUP, unless ignored) raise :class:`Interrupted`, as
    SIGINT raises KeyboardInterrupt; the previous handlers are restored after. Outside the
    main thread (where Python cannot set handlers) this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        raise Interrupted(signal.Signals(signum).name)

    wanted = [signal.SIGTERM]
    hup = getattr(signal, "SIGHUP", None)
    if hup is not None and signal.getsignal(hup) is signal.SIG_DFL:
        wanted.append(hup)
    old = {sig: signal.signal(sig, handler) for sig in wanted}
    try:
        yield
    finally:
        for sig, prev in old.items():
            signal.signal(sig, prev if prev is not None else signal.SIG_DFL)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back while the block runs (delivered right after it), so a
    second Ctrl-C does not cut the final summary short."""
    if not hasattr(signal, "pthread_sigmask") \
            or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _read_summary(folder: Path) -> dict[str, Any] | None:
    """The JSON object in ``folder/summary.json``, or None (missing, not JSON, not an object)."""
    import json

    try:
        doc = json.loads((folder / SUMMARY).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    cmdline = Path(f"/proc/{pid}/cmdline")
    if cmdline.exists():  # Linux: a reused pid of another program is no cosim run
        try:
            return b"cosim" in cmdline.read_bytes()
        except OSError:
            return True
    return True


def _running_elsewhere(summary: dict[str, Any]) -> int | None:
    """The pid of the live process on this host that writes the run of ``summary``."""
    pid = summary.get("pid")
    if (summary.get("status") == "running" and isinstance(pid, int) and pid != os.getpid()
            and summary.get("host") == socket.gethostname() and _pid_alive(pid)):
        return pid
    return None


def _is_tool_name(name: str, summary: dict[str, Any]) -> bool:
    listed = {str(f).rstrip("/") for f in summary.get("files") or [] if isinstance(f, str)}
    trace = summary.get("trace")
    return (name in TOOL_FILES or name.endswith(TOOL_SUFFIXES) or name in listed
            or (isinstance(trace, str) and name == trace)
            or (name.startswith(".") and name.endswith(".tmp")))


def foreign_entries(folder: Path, summary: dict[str, Any] | None = None) -> list[str]:
    """Entries of ``folder`` (recursively into ``points/``) this tool does not write."""
    if summary is None:
        summary = _read_summary(folder) or {}
    out: list[str] = []
    for entry in sorted(folder.iterdir()):
        name = entry.name
        if not _is_tool_name(name, summary):
            out.append(name)
        elif name == "points" and entry.is_dir() and not entry.is_symlink():
            for point in sorted(entry.iterdir()):
                if not point.is_dir() or point.is_symlink():
                    out.append(f"points/{point.name}")
                    continue
                out += [f"points/{point.name}/{n}" for n in foreign_entries(point)]
        elif name == DRIVES and entry.is_dir() and not entry.is_symlink():
            out += [f"{DRIVES}/{f.name}" for f in sorted(entry.iterdir())
                    if not (f.is_file() and f.name.endswith((".dcf", ".cdcf")))]
        elif entry.is_dir() and name != "points":
            out.append(name + "/")
    return out


def _some(names: Sequence[str], n: int = 4) -> str:
    shown = ", ".join(names[:n])
    return shown + (f" and {len(names) - n} more" if len(names) > n else "")


def cut_rrd_to_whole_messages(path: Path) -> int:
    """Cut a Rerun ``.rrd`` file whose last message is incomplete (the disk filled up, the
    writer was killed) back to its last whole message; the bytes cut (0: nothing to do).

    The layout is rerun's (0.41): a 12-byte file header (``RRF2``, version, options), then
    messages of a 16-byte header (kind u64, payload length u64, little-endian) and their
    payload, the last (kind 0) carrying the footer. A file that does not look like this is
    left alone.
    """
    import struct

    path = Path(path)
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            if fh.read(4) != b"RRF2":
                return 0
            off = 12
            while off < size:
                fh.seek(off)
                head = fh.read(16)
                if len(head) < 16:
                    break
                kind, length = struct.unpack("<QQ", head)
                if kind > 16:  # not a message header: a format we do not know
                    return 0
                if off + 16 + length > size:
                    break
                if kind == 0:  # end of stream (the footer follows)
                    return 0
                off += 16 + length
            else:
                return 0
        os.truncate(path, off)
        return size - off
    except OSError:
        return 0


class RunFolder:
    """The output folder of one run (see the module docstring).

    Parameters
    ----------
    path : Path
        The folder (``--out``).
    command : str
        The subcommand (``run``, ``cnc``, ``machine``, ``sweep``), for the summary.
    machine : str, optional
        The machine's name, for the summary.
    trace : str, optional
        The bus trace this run writes: a bare file name in the folder, or a path elsewhere.
    argv : sequence of str, optional
        The command line, for the summary (default ``sys.argv[1:]``).
    """

    def __init__(self, path: Path, command: str, *, machine: str | None = None,
                 trace: str | None = None, argv: Sequence[str] | None = None) -> None:
        self.path = Path(path)
        absolute = Path(os.path.abspath(self.path))
        self.previous = absolute.with_name(absolute.name + PREVIOUS_SUFFIX) if absolute.name \
            else absolute  # "/": refused by check()
        self.command = command
        self.machine = machine
        trace_path = Path(trace) if trace else None
        self.trace = trace if trace_path is not None and trace_path.name == trace else None
        self.trace_elsewhere = trace_path if trace and self.trace is None else None
        self.argv = list(argv) if argv is not None else sys.argv[1:]
        self.completed: list[str] = []
        self.status: str | None = None
        self.error: BaseException | None = None
        self.moved_previous = False
        self.summary_error: OSError | None = None
        self.started_at: str | None = None
        self.ended_at: str | None = None
        self._doc: dict[str, Any] = {}
        self._stash: Path | None = None
        self._created: Path | None = None  # the topmost folder this run created
        self._opened = False
        self._started_ns = 0
        self._new_trace_elsewhere = False

    # -- claim --------------------------------------------------------------------------

    def check(self) -> str:
        """What ``open`` will do: ``new`` (no folder yet), ``empty`` or ``earlier`` (an
        earlier run to move aside).

        Raises
        ------
        OutputFolderError
            For a folder this run may not use (see the module docstring).
        """
        p = self.path
        if self.previous == Path(os.path.abspath(p)):
            raise OutputFolderError(f"--out {p} cannot be a run folder (it has no name)")
        if not (p.exists() or p.is_symlink()):
            return "new"
        if not p.is_dir():
            raise OutputFolderError(f"--out {p} exists and is not a folder")
        entries = sorted(e.name for e in p.iterdir())
        if not entries:
            return "empty"
        summary = _read_summary(p)
        if summary is None:
            raise OutputFolderError(
                f"--out {p} holds files cosim did not write ({_some(entries)}); give a new "
                "or empty folder, or one that holds an earlier cosim run (that run is then "
                f"moved to {self.previous.name})")
        pid = _running_elsewhere(summary)
        if pid is not None:
            raise OutputFolderError(f"--out {p} is in use by a cosim run that is still "
                                    f"running (pid {pid}); stop it or give another folder")
        cwd, here = Path.cwd().resolve(), p.resolve()
        if cwd == here or here in cwd.parents:
            raise OutputFolderError(f"--out {p} holds an earlier run but is the working "
                                    "folder (or holds it): it cannot be moved aside; give "
                                    "another --out")
        if self.previous.exists() or self.previous.is_symlink():
            self._check_replaceable(self.previous)
        return "earlier"

    def _check_replaceable(self, prev: Path) -> None:
        if not prev.is_dir() or prev.is_symlink():
            raise OutputFolderError(f"{prev} exists and is not a folder of an earlier run; "
                                    f"move it away to run into {self.path}")
        summary = _read_summary(prev)
        foreign = (foreign_entries(prev, summary) if summary is not None
                   else sorted(e.name for e in prev.iterdir()))
        if summary is None and not foreign:
            return  # an empty folder
        if summary is None or foreign:
            raise OutputFolderError(
                f"{prev} holds files cosim did not write ({_some(foreign or ['no summary.json'])}"
                f"); cosim replaces it with the earlier run of {self.path} only when it holds "
                "nothing else: move those files or the folder away")
        pid = _running_elsewhere(summary)
        if pid is not None:
            raise OutputFolderError(f"{prev} is in use by a cosim run that is still running "
                                    f"(pid {pid})")

    def open(self) -> Self:
        """Claim the folder (see the module docstring) and write the ``running`` summary.

        Raises
        ------
        OutputFolderError
            For a folder this run may not use, or one that cannot be created or written.
        """
        with _signals_held():  # a Ctrl-C now would leave the earlier run half moved
            return self._open()

    def _open(self) -> Self:
        kind = self.check()
        self._clean_stale_stashes()
        p = self.path
        if kind == "earlier":
            if self.previous.exists():
                stash = p.with_name(f".{p.name}{PREVIOUS_SUFFIX}.{os.getpid()}.old")
                try:
                    os.rename(self.previous, stash)  # deleted when the run ends
                except OSError as err:
                    raise OutputFolderError(f"cannot replace {self.previous} "
                                            f"({describe_error(err)})") from err
                self._stash = stash
            try:
                os.rename(p, self.previous)
            except OSError as err:
                self._unstash()
                raise OutputFolderError(
                    f"cannot move the earlier run in {p} to {self.previous} ({err.strerror}); "
                    "move it away yourself or give another --out") from err
            self.moved_previous = True
            older = " (replacing the older one there)" if self._stash else ""
            print(f"cosim: moved the earlier run in {p} to {self.previous}{older}",
                  file=sys.stderr)
        self._started_ns = _now_ns()
        self.started_at = _now()
        self._opened = True
        t = self.trace_elsewhere
        self._new_trace_elsewhere = t is not None and not (t.exists() or t.is_symlink())
        try:
            if kind != "empty":
                top = p
                while not top.parent.exists() and top.parent != top:
                    top = top.parent
                p.mkdir(parents=True)
                self._created = top
            self._reserve()
            self._doc = self._meta("running")
            self._flush()
        except OSError as err:
            self._rollback()
            self._opened = False
            raise OutputFolderError(f"cannot write into {p}: {describe_error(err)}") from err
        _ACTIVE[_key(p)] = self
        return self

    def _clean_stale_stashes(self) -> None:
        """Remove stashed older runs that a killed run left (their process is gone)."""
        for stash in self.path.parent.glob(f".{self.path.name}{PREVIOUS_SUFFIX}.*.old"):
            pid = stash.name.rsplit(".", 2)[-2]
            if pid.isdigit() and not _pid_alive(int(pid)) and stash.is_dir() \
                    and not foreign_entries(stash):
                shutil.rmtree(stash, ignore_errors=True)

    def _unstash(self) -> None:
        if self._stash is not None:
            with contextlib.suppress(OSError):
                os.rename(self._stash, self.previous)
            self._stash = None

    def _reserve(self) -> None:
        try:
            fd = os.open(self.path / RESERVE, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError:
            return
        try:
            if hasattr(os, "posix_fallocate"):
                os.posix_fallocate(fd, 0, _RESERVE_BYTES)
            else:  # pragma: no cover - not Linux
                os.write(fd, b"\0" * _RESERVE_BYTES)
        except OSError:
            pass  # no room for the reserve: the run starts without it
        finally:
            os.close(fd)

    def _release_reserve(self) -> None:
        with contextlib.suppress(OSError):
            (self.path / RESERVE).unlink()

    # -- while running ------------------------------------------------------------------

    def _meta(self, status: str) -> dict[str, Any]:
        from cosim import __version__

        return {
            "status": status, "tool": f"{TOOL} {__version__}", "command": self.command,
            "argv": self.argv, "machine": self.machine, "started_at": self.started_at,
            "ended_at": self.ended_at, "host": socket.gethostname(), "pid": os.getpid(),
            "trace": self.trace, "completed": list(self.completed),
        }

    def _flush(self, *, reserve: bool = True) -> None:
        try:
            write_json(self.path / SUMMARY, self._doc)
        except OSError as err:
            if not reserve or err.errno not in _NO_ROOM or not (self.path / RESERVE).exists():
                raise
            self._release_reserve()  # what the reserve is for: the summary of a full disk
            write_json(self.path / SUMMARY, self._doc)

    def step_done(self, what: str) -> None:
        """Note a completed step (in ``summary.json`` at once; a full disk is no error here)."""
        self.completed.append(what)
        if self._doc:
            self._doc["completed"] = list(self.completed)
            with contextlib.suppress(OSError):
                self._flush(reserve=False)  # the reserve is for the final summary

    def write_summary(self, summary: dict[str, Any], status: str = "complete") -> Path:
        """Write the run's own ``summary.json``: ``summary`` with this run's status, command,
        times and completed steps (``summary``'s own keys win)."""
        if status not in STATUSES:
            raise ValueError(f"status {status!r} is not one of {STATUSES}")
        meta = self._meta(status)
        head = {k: meta.pop(k) for k in ("status", "command")}
        self._doc = {**head, **summary}
        for k, v in meta.items():
            self._doc.setdefault(k, v)
        self._doc["status"] = status
        self._flush()
        return self.path / SUMMARY

    # -- close --------------------------------------------------------------------------

    def close(self, error: BaseException | None = None) -> str | None:
        """End the run: the final ``summary.json`` (or the roll-back of a run refused with
        exit code 2 or 3); returns the status (None when never opened, ``rolled back``).

        A failure to write the summary (the disk is still full) does not raise: it is kept
        in :attr:`summary_error` for the message.
        """
        if not self._opened:
            return None
        with _signals_held():
            return self._close(error)

    def _close(self, error: BaseException | None) -> str:
        global _LAST_CLOSED
        self._opened = False
        _ACTIVE.pop(_key(self.path), None)
        _LAST_CLOSED = self
        self.error = error
        if error is not None and _nothing_simulated(error):
            self._rollback()
            self.status = "rolled back"
            return self.status
        self._release_reserve()
        self.ended_at = _now()
        cut = [f.name for f in sorted(self.path.glob("*.rrd")) if cut_rrd_to_whole_messages(f)]
        doc = self._doc if self._doc.get("status") not in (None, "running") else {
            **self._meta("running"), **{k: v for k, v in self._doc.items() if k == "completed"}}
        if error is not None:
            doc["status"] = "interrupted" if isinstance(error, KeyboardInterrupt) else "failed"
            if doc.get("error") is None:
                doc["error"] = describe_error(error)
                doc["error_kind"] = type(error).__name__
        else:
            if doc["status"] == "running":
                doc["status"] = "complete"
            doc.setdefault("error", None)
        if cut:
            doc["recording_cut"] = cut
            if doc["status"] == "complete":
                doc["status"] = "failed"
                doc["error"] = (f"{', '.join(cut)} ended in an incomplete message (the disk "
                                "filled up?); cut back to its last whole message")
                doc["error_kind"] = "OutputWriteError"
        doc["ended_at"] = self.ended_at
        if self.completed or "completed" not in doc:  # else the job's own list stands
            doc["completed"] = list(self.completed)
        self._doc = doc
        doc["files"] = self.files()
        try:
            self._flush()
        except OSError as err:
            self.summary_error = err
        self._drop_stash()
        self.status = str(doc["status"])
        return self.status

    def _drop_stash(self) -> None:
        if self._stash is not None:
            shutil.rmtree(self._stash, ignore_errors=True)
            self._stash = None

    def _rollback(self) -> None:
        """Remove what this run wrote and put the earlier run back."""
        p = self.path
        if self._created is not None:
            shutil.rmtree(p, ignore_errors=True)
            top, parent = self._created, p.parent
            while parent != top.parent and parent.exists():
                try:
                    parent.rmdir()  # only the empty parents this run created
                except OSError:
                    break
                parent = parent.parent
            self._created = None
        elif p.is_dir():  # it was empty before: empty it again
            for entry in p.iterdir():
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry, ignore_errors=True)
                else:
                    with contextlib.suppress(OSError):
                        entry.unlink()
        t = self.trace_elsewhere
        if t is not None and self._new_trace_elsewhere:
            with contextlib.suppress(OSError):
                t.unlink()  # a trace outside the folder that this run created
        if self.moved_previous and not p.exists():
            with contextlib.suppress(OSError):
                os.rename(self.previous, p)
                self.moved_previous = False
        if not self.moved_previous:
            self._unstash()

    def files(self) -> list[str]:
        """What the folder holds now (folders with a ``/``; summary.json first), and the bus
        trace when it was written outside the folder by this run."""
        out: list[str] = []
        if self.path.is_dir():
            for entry in sorted(self.path.iterdir(), key=lambda e: (e.name != SUMMARY, e.name)):
                if entry.name.startswith("."):
                    continue
                out.append(entry.name + ("/" if entry.is_dir() else ""))
        t = self.trace_elsewhere
        if t is not None and t.is_file() and t.stat().st_mtime_ns >= self._started_ns:
            out.append(str(t))
        return out

    @property
    def final_error(self) -> str | None:
        """The ``error`` of the final summary (None for a run without one)."""
        err = self._doc.get("error")
        return str(err) if err is not None else None

    @property
    def outputs_failed(self) -> bool:
        """The run's outputs could not all be written (a full disk cut the recording or the
        trace), as opposed to a run whose axis a fault stopped."""
        return (self._doc.get("error_kind") == "OutputWriteError"
                or bool(self._doc.get("recording_cut")))

    def describe(self) -> str:
        """``<folder>/ (file, file, ...)`` for the console."""
        return f"{self.path}/ ({', '.join(self.files()) or 'empty'})"

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(exc)


def _now_ns() -> int:
    import time

    return time.time_ns()


def _key(path: Path) -> str:
    return os.path.abspath(path)


def _nothing_simulated(error: BaseException) -> bool:
    """True for the errors the CLI reports with exit code 2 or 3 (bad input, FMU build)."""
    if isinstance(error, (ScenarioError, OutputFolderError)):
        return True
    try:
        from fmus.errors import FmuBuildError
    except ImportError:  # pragma: no cover - fmus is part of this distribution
        return False
    return isinstance(error, FmuBuildError)


def describe_error(error: BaseException) -> str:
    """One line for ``summary.json``'s ``error`` (and the CLI's message)."""
    if isinstance(error, KeyboardInterrupt):
        return f"interrupted by {interruption_name(error)}"
    if isinstance(error, OSError) and not isinstance(error, OutputWriteError) \
            and error.strerror:
        text = error.strerror[:1].lower() + error.strerror[1:]
        return f"{text} writing {error.filename}" if error.filename else text
    return str(error) or type(error).__name__


_NO_ROOM = frozenset(getattr(errno, n) for n in ("ENOSPC", "EDQUOT") if hasattr(errno, n))
_ACTIVE: dict[str, RunFolder] = {}
_LAST_CLOSED: RunFolder | None = None


def active(out_dir: Path) -> RunFolder | None:
    """The open run folder at ``out_dir``, or None (a library call outside the CLI)."""
    return _ACTIVE.get(_key(out_dir))


def step_done(out_dir: Path, what: str) -> None:
    """Note a completed step of the run writing into ``out_dir`` (nothing without one)."""
    folder = active(out_dir)
    if folder is not None:
        folder.step_done(what)


def write_summary(out_dir: Path, summary: dict[str, Any], status: str = "complete") -> Path:
    """Write ``out_dir/summary.json``: through the open run folder there (which adds the
    run's status, command, times and steps), else ``summary`` with its ``status`` (strict,
    atomic JSON either way)."""
    folder = active(out_dir)
    if folder is not None:
        return folder.write_summary(summary, status)
    if status not in STATUSES:
        raise ValueError(f"status {status!r} is not one of {STATUSES}")
    return write_json(Path(out_dir) / SUMMARY, {"status": status, **summary})


def take_last_closed() -> RunFolder | None:
    """The run folder closed last (and forget it): for the CLI's closing message."""
    global _LAST_CLOSED
    folder, _LAST_CLOSED = _LAST_CLOSED, None
    return folder


__all__ = [
    "PREVIOUS_SUFFIX",
    "STATUSES",
    "SUMMARY",
    "TOOL_FILES",
    "Interrupted",
    "RunFolder",
    "active",
    "cut_rrd_to_whole_messages",
    "describe_error",
    "foreign_entries",
    "interruption_name",
    "signals_as_interrupt",
    "step_done",
    "take_last_closed",
    "write_summary",
]
