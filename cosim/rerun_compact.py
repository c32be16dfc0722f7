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

**The final blueprint.** The compaction can also replace the file's blueprint with another
(``blueprint``: a complete run's final layout, :func:`cosim.rerun_layouts.final_blueprint`).
The recording stores are then written, without the blueprint store, to a hidden sibling file
(``RrdReader.stream(store=...).write_rrd``, in a child process: it holds about the file in
memory), the blueprint is saved beside it (``Blueprint.save``, an ``.rbl`` of its own store),
and ``rerun rrd optimize`` merges the two into the compacted copy, the new blueprint made the
default and active one: the file holds exactly one blueprint, the new one (a second
``send_blueprint`` to the recording stream would leave two blueprint stores, whose views a
reader would take together). The extra pass costs about 0.1 s for a 27 MB recording, 1 s for
145 MB.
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
import rerun.blueprint as rrb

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


def _same_recording(original: Path, compacted: Path, *, new_blueprint: bool = False) -> bool:
    """The compacted file reads as the original's recording (same application and
    recording id, as many blueprints as the original had; with ``new_blueprint``, exactly
    one)."""
    try:
        a, b = rr.chunk.RrdReader(original), rr.chunk.RrdReader(compacted)
        ids = {(s.application_id, s.recording_id) for s in a.recordings()}
        blueprints = 1 if new_blueprint else len(a.blueprints())
        return (ids == {(s.application_id, s.recording_id) for s in b.recordings()}
                and len(b.blueprints()) == blueprints)
    except Exception:  # noqa: BLE001 - an unreadable output is a failed compaction
        return False


#: The child process that writes the recording stores of a file without its blueprint
#: stores (argv: the file, the stem of the outputs; prints one output path a line). It
#: imports rerun's native module only (0.01 s, where ``import rerun`` takes 0.5 s); the
#: writer holds about the file in memory, which so stays out of the run's process.
_STRIP = """
import sys
from rerun_bindings import RrdReaderInternal
reader = RrdReaderInternal(sys.argv[1])
entries = [s for s in reader.store_entries() if s.kind == "recording"]
if not entries:
    sys.exit("the file holds no recording store")
for i, entry in enumerate(entries):
    part = f"{sys.argv[2]}.rec{i}"
    reader.stream(store=entry).write_rrd(part, entry.application_id, entry.recording_id)
    print(part)
"""


def _without_blueprints(path: Path, blueprint: rrb.Blueprint, stem: Path, env: dict[str, str],
                        timeout: float) -> list[Path]:
    """The recording stores of ``path`` written to files of their own by a child process
    (:data:`_STRIP`), and ``blueprint`` saved beside them for their application (``stem`` +
    ``.rec<i>``, ``.rbl``): the inputs of a compaction that replaces the file's blueprint.

    Raises
    ------
    OSError
        If the child fails, or the blueprint cannot be saved.
    subprocess.TimeoutExpired
        If the child takes longer than ``timeout``, s.
    """
    done = subprocess.run(
        [sys.executable, "-c", _STRIP, str(path), str(stem)],
        stdin=subprocess.DEVNULL, capture_output=True, env=env, timeout=timeout, check=False,
    )
    parts = [Path(line) for line in done.stdout.decode(errors="replace").splitlines() if line]
    if done.returncode != 0 or not parts:
        lines = done.stderr.decode(errors="replace").strip().splitlines()
        raise OSError(f"the recording stores could not be copied (exit {done.returncode}"
                      + (f": {lines[-1]})" if lines else ")"))
    applications = {e.application_id for e in rr.chunk.RrdReader(path).recordings()}
    rbl = stem.with_name(f"{stem.name}.rbl")
    try:
        blueprint.save(min(applications), rbl)
    except Exception as err:  # rerun raises its own errors; a failed save is a failed step
        raise OSError(f"the new blueprint could not be written: {err}") from err
    return [*parts, rbl]


def compact_recording(path: Path, *, blueprint: rrb.Blueprint | None = None) -> bool:
    """Replace a closed ``.rrd`` recording with its compacted copy (``rerun rrd optimize``).

    The copy is written next to the recording (a hidden ``.<name>.<pid>.tmp`` file) and
    replaces it atomically once it reads as the same recording. On any failure the recording
    is left as it was, the copy removed, and a :class:`RecordingCompactionWarning` issued; an
    interruption (``KeyboardInterrupt``) during the compaction also leaves the recording as it
    was, and propagates. With ``blueprint`` the copy holds that blueprint in place of the
    file's (module docstring); the hidden inputs it is merged from are removed alike.

    Parameters
    ----------
    path : pathlib.Path
        The recording; its writer must have closed it (the file has its footer).
    blueprint : rerun.blueprint.Blueprint or None
        The blueprint the copy holds instead of the file's own (None: the file's own).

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
        sources = [path]
        if blueprint is not None:
            sources = _without_blueprints(path, blueprint, tmp, env, timeout)
        done = subprocess.run(
            [str(exe), "rrd", "optimize", *map(str, sources), "-o", str(tmp)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            env=env, timeout=timeout, check=False,
        )
        if done.returncode != 0:
            lines = done.stderr.decode(errors="replace").strip().splitlines()
            problem = (f"rerun rrd optimize exited with {done.returncode}"
                       + (f": {lines[-1]}" if lines else ""))
        elif not _same_recording(path, tmp, new_blueprint=blueprint is not None):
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
        if blueprint is not None:  # the copy's inputs, ``<tmp>.rec<i>`` and ``<tmp>.rbl``
            with contextlib.suppress(OSError):
                for leftover in tmp.parent.iterdir():
                    if leftover.name.startswith(f"{tmp.name}."):
                        leftover.unlink(missing_ok=True)
    warnings.warn(RecordingCompactionWarning(
        f"recording {path} kept as streamed, not compacted: {problem}"), stacklevel=2)
    return False
