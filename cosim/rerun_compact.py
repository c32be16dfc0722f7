"""Compacting a finished Rerun recording: its chunks merged as ``rerun rrd optimize`` does.

While a run goes, the recorder sends one chunk per entity and block of samples (4096 bus
cycles): a live viewer follows the run block by block, and a flush after each block keeps
all but the last block on a hard crash. The file then holds many small chunks of each entity,
which ``rerun rrd stats`` calls unoptimized (a ``cosim run ballscrew`` recording: 181 chunks
in its recording store, 80 after ``rerun rrd optimize``, whose chunks reach 64 Ki rows or
2 MiB). Sending bigger chunks in the first place would hold whole runs back from the live
view and from the file.

So the recording is compacted once the run is over, by the ``rerun`` executable of the
installed wheel (the ``rerun_cli`` package of rerun-sdk 0.41): ``rerun rrd optimize`` with its
default (``object-store``) profile writes a hidden sibling file, which then replaces the
recording atomically (:func:`os.replace`). The recording as streamed stays in place until
then, and stays as it is if the compaction fails, is interrupted or times out (the temporary
file is removed): the run loses nothing. Compaction runs in a child process, so its memory
(about 2.5 times the file) does not count against the run's, and is skipped above
:data:`COMPACT_MAX_BYTES`. Its cost: about 0.3 s for a 27 MB recording, 1.1 s for 174 MB.

Rerun's Python SDK has an in-process equivalent (``rr.chunk.RrdReader(path).stream()
.collect(optimize=rr.chunk.OptimizationProfile.OBJECT_STORE)``), but it writes one store per
file (the blueprint would have to be sent again) and holds the whole recording in the run's
process.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import subprocess
import sys
import warnings
from pathlib import Path

import rerun as rr

from cosim.errors import CosimError

#: Recordings larger than this are left as they were streamed (the compaction would need
#: about 2.5 times the file in memory).
COMPACT_MAX_BYTES = 1 << 30

#: Time allowed for the compaction: this much plus 1 s per 20 MB of recording.
_TIMEOUT_BASE_S = 60.0
_TIMEOUT_S_PER_BYTE = 1.0 / 20e6


class RecordingCompactionWarning(CosimError, UserWarning):
    """A finished recording could not be compacted; it is kept as it was streamed."""


def rerun_executable() -> Path | None:
    """The ``rerun`` executable of the installed rerun-sdk wheel, or None if not found.

    The wheel ships it in its ``rerun_cli`` package (``rerun_cli/rerun``, ``rerun.exe`` on
    Windows, the ``Rerun.app`` bundle on macOS), which the ``rerun`` entry point of the
    environment runs. Only this environment's executable is used, never one found on
    ``PATH``: another version could write a file this SDK cannot read.

    Returns
    -------
    pathlib.Path or None
        The executable.
    """
    spec = importlib.util.find_spec("rerun_cli")
    if spec is None or spec.origin is None:
        return None
    folder = Path(spec.origin).parent
    exe = ".exe" if sys.platform.startswith("win") else ""
    candidates = [folder / f"rerun{exe}"]
    if sys.platform == "darwin":
        candidates.insert(0, folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun")
    for path in candidates:
        if path.is_file() and os.access(path, os.X_OK):
            return path
    return None


def _same_recording(original: Path, compacted: Path) -> bool:
    """The compacted file reads as the original's recording (same application and
    recording id, a blueprint if the original had one)."""
    try:
        a, b = rr.chunk.RrdReader(original), rr.chunk.RrdReader(compacted)
        ids = {(s.application_id, s.recording_id) for s in a.recordings()}
        return (ids == {(s.application_id, s.recording_id) for s in b.recordings()}
                and len(b.blueprints()) == len(a.blueprints()))
    except Exception:  # noqa: BLE001 - an unreadable output is a failed compaction
        return False


def compact_recording(path: Path) -> bool:
    """Replace a closed ``.rrd`` recording with its compacted copy (``rerun rrd optimize``).

    The copy is written next to the recording (a hidden ``.<name>.<pid>.tmp`` file) and
    replaces it atomically once it reads as the same recording. On any failure the recording
    is left as it was, the copy removed, and a :class:`RecordingCompactionWarning` issued; an
    interruption (``KeyboardInterrupt``) during the compaction also leaves the recording as it
    was, and propagates.

    Parameters
    ----------
    path : pathlib.Path
        The recording; its writer must have closed it (the file has its footer).

    Returns
    -------
    bool
        True if the recording was replaced by its compacted copy; False if it was left as
        it was (no ``rerun`` executable, larger than :data:`COMPACT_MAX_BYTES`, or the
        compaction failed).
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as err:
        warnings.warn(RecordingCompactionWarning(f"recording {path} not compacted: {err}"),
                      stacklevel=2)
        return False
    if size > COMPACT_MAX_BYTES:
        return False
    exe = rerun_executable()
    if exe is None:
        warnings.warn(RecordingCompactionWarning(
            f"recording {path} not compacted: rerun-sdk's rerun executable (package "
            "rerun_cli) was not found"), stacklevel=2)
        return False
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    env = {**os.environ, "RUST_LOG": "warn"}  # its INFO lines are of no use here
    timeout = _TIMEOUT_BASE_S + size * _TIMEOUT_S_PER_BYTE
    problem: str | None = None
    try:
        done = subprocess.run(
            [str(exe), "rrd", "optimize", str(path), "-o", str(tmp)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            env=env, timeout=timeout, check=False,
        )
        if done.returncode != 0:
            lines = done.stderr.decode(errors="replace").strip().splitlines()
            problem = (f"rerun rrd optimize exited with {done.returncode}"
                       + (f": {lines[-1]}" if lines else ""))
        elif not _same_recording(path, tmp):
            problem = "the compacted copy does not read as the same recording"
        else:
            os.replace(tmp, path)
            return True
    except subprocess.TimeoutExpired:
        problem = f"rerun rrd optimize took longer than {timeout:.0f} s"
    except OSError as err:
        problem = str(err)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
    warnings.warn(RecordingCompactionWarning(
        f"recording {path} kept as streamed, not compacted: {problem}"), stacklevel=2)
    return False
