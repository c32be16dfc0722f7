"""The chunks of a finished recording: compacted as ``rerun rrd optimize`` would, same data.

A short ballscrew commissioning (4 s chirps, ≈ 6 s) is recorded through the project's code;
the recorder's compaction is wrapped so that the file as streamed is kept beside it. Checked:
the compacted file has about the chunks ``rerun rrd optimize`` gives for the streamed file
(and far fewer than streamed); every series, text log, state timeline, image and 3D pose
reads back unchanged, and the blueprint is the final one: the start blueprint's views and the
move tab's, in one blueprint store. And the file is never lost: a failing, interrupted or
impossible compaction leaves the recording as it was streamed (no temporary file left
behind), as do a run that ended with an error and an exception leaving the ``with`` block,
which also keep the start blueprint.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb

from cosim import rerun_compact, rerun_recorder
from cosim.clock import TickClock
from cosim.commissioning.result import CommissioningResult
from cosim.machines import run_commissioning
from cosim.observers import _CHUNK, SignalRecorder
from cosim.rerun_compact import RecordingCompactionWarning, compact_recording, rerun_executable
from cosim.rerun_log import BUS_FRAMES_ENTITY, RerunRecorder
from cosim.rerun_observer import RerunObserver
from cosim.rerun_read import (
    list_entities,
    read_blueprint_tabs,
    read_blueprint_views,
    read_chunk_counts,
    read_images,
    read_recording,
    read_series_names,
    read_states,
    read_text_log,
    read_transform_3d,
)
from cosim.scenario import load_scenario

#: The ballscrew's FRFs shortened to one 4 s chirp each; with its bus log (frames logged).
SHORT_BALLSCREW = ["experiments.mechanics.duration_s=4", "experiments.mechanics.repeats=1",
                   "experiments.velocity_loop.duration_s=4",
                   "experiments.velocity_loop.repeats=1", "output.report=false"]
#: How far the compacted file's chunk count may be from ``rerun rrd optimize``'s.
CHUNK_TOLERANCE = 0.10


def bits(a: np.ndarray) -> np.ndarray:
    """The IEEE-754 bit patterns of a float64 array, for an exact comparison."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.fixture(scope="module")
def ballscrew(tmp_path_factory: pytest.TempPathFactory) -> tuple[CommissioningResult, Path]:
    """The commissioning result and the recording as it was streamed, before compaction."""
    out = tmp_path_factory.mktemp("ballscrew")
    streamed = out.parent / "streamed.rrd"
    real = rerun_recorder.compact_recording

    def keep_then_compact(path: Path, **kw: Any) -> bool:
        shutil.copyfile(path, streamed)
        return real(path, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rerun_recorder, "compact_recording", keep_then_compact)
        result = run_commissioning(load_scenario("ballscrew", SHORT_BALLSCREW), out,
                                   progress=False)
    assert streamed.is_file(), "the complete run's recording was not compacted"
    return result, streamed


def _optimized(src: Path, dst: Path) -> Path:
    exe = rerun_executable()
    assert exe is not None
    subprocess.run([str(exe), "rrd", "optimize", str(src), "-o", str(dst)], check=True,
                   capture_output=True, env={**os.environ, "RUST_LOG": "warn"})
    return dst


def _contents(path: Path) -> dict[str, Any]:
    """Everything the project's reader gives of a recording."""
    entities = list_entities(path)
    out: dict[str, Any] = {
        "entities": entities,
        "series": read_recording(path),
        "names": read_series_names(path),
        "views": read_blueprint_views(path),
    }
    for e, components in entities.items():
        if "TextLog:text" in components:
            log = read_text_log(path, e)
            out[f"text {e}"] = (log.t_ns.tolist(), log.texts, log.levels)
        if "StateChange:state" in components:
            st = read_states(path, e)
            out[f"states {e}"] = (st.t_ns.tolist(), st.states)
        if "EncodedImage:blob" in components:
            out[f"images {e}"] = read_images(path, e)
        if "Transform3D:translation" in components:
            pose = read_transform_3d(path, e)
            out[f"pose {e}"] = (pose.t_ns.tolist(), pose.translation_m.tobytes(),
                                pose.quaternion_xyzw.tobytes())
    return out


def test_a_complete_run_is_compacted_as_rerun_rrd_optimize_would(
        ballscrew: tuple[CommissioningResult, Path], tmp_path: Path) -> None:
    result, streamed = ballscrew
    path = result.out_dir / "recording.rrd"
    reference = _optimized(streamed, tmp_path / "reference.rrd")
    written, before, optimized = (read_chunk_counts(p) for p in (path, streamed, reference))
    assert abs(written["recording"] - optimized["recording"]) <= (
        CHUNK_TOLERANCE * optimized["recording"]), (written, optimized)
    # the final blueprint (the start one and the move tab), in a store of its own
    assert written["blueprint"] > 0 and len(rr.chunk.RrdReader(path).blueprints()) == 1
    assert written["recording"] < 0.6 * before["recording"], (written, before)
    # Compacting again finds nothing more to merge.
    again = read_chunk_counts(_optimized(path, tmp_path / "again.rrd"))
    assert again["recording"] >= written["recording"] * (1 - CHUNK_TOLERANCE)
    assert not [p.name for p in result.out_dir.iterdir() if p.name.endswith(".tmp")]


def test_the_compacted_recording_reads_back_unchanged(
        ballscrew: tuple[CommissioningResult, Path]) -> None:
    result, streamed = ballscrew
    compacted, original = _contents(result.out_dir / "recording.rrd"), _contents(streamed)
    assert compacted.keys() == original.keys()
    assert BUS_FRAMES_ENTITY in compacted["entities"]
    series_a, series_b = compacted.pop("series"), original.pop("series")
    assert series_a.keys() == series_b.keys() and len(series_a) > 10
    for e, (t, v) in series_b.items():
        assert np.array_equal(series_a[e][0], t), e
        assert np.array_equal(bits(series_a[e][1]), bits(v)), e
    # the final blueprint: the start blueprint's views, and the move tab's limited to the move
    final, start = compacted.pop("views"), original.pop("views")
    assert set(start) < set(final)
    added = set(final) - set(start)
    assert len(added) == 4 and all(v.name.startswith("move: X ") and v.time_range is not None
                                   for v in added), added
    assert compacted == original


# ------------------------------------------------------------------- the file is kept


class _Master:
    def __init__(self) -> None:
        self.clock = TickClock(tick_ns=125_000, cycle_ns=1_000_000)


def _streamed_run(path: Path, *, error: BaseException | None = None) -> RerunRecorder:
    """Three blocks of two signals through a :class:`RerunObserver` (not closed)."""
    master = _Master()
    i = 0

    def sample() -> tuple[float, float]:
        return float(np.sin(i * 1e-3)), float(i)

    signals = SignalRecorder(["/m/x/a", "/m/x/b"], sample)
    rec = RerunRecorder(path)
    observer = RerunObserver(rec, signals, {"/m/x/a": "m"})
    for i in range(3 * _CHUNK):  # sample() reads i
        master.clock.advance_cycle()
        signals.on_cycle(master)  # type: ignore[arg-type]
        observer.on_cycle(master)  # type: ignore[arg-type]
    signals.on_stop(master, error)  # type: ignore[arg-type]
    observer.on_stop(master, error)  # type: ignore[arg-type]
    return rec


def _as_streamed(path: Path) -> int:
    """The recording store's chunk count of a recording that was not compacted."""
    n = read_chunk_counts(path)["recording"]
    assert n >= 2 * 3, "one chunk per signal and block"
    return n


def test_a_streamed_run_is_compacted_and_reads_back(tmp_path: Path) -> None:
    path, kept = tmp_path / "recording.rrd", tmp_path / "kept.rrd"
    _streamed_run(path).close()
    _streamed_run(kept).close(compact=False)
    assert read_chunk_counts(path)["recording"] < _as_streamed(kept)
    a, b = read_recording(path), read_recording(kept)
    assert a.keys() == b.keys() == {"/m/x/a", "/m/x/b"}
    for e in a:
        assert np.array_equal(a[e][0], b[e][0]) and a[e][0].size == 3 * _CHUNK
        assert np.array_equal(bits(a[e][1]), bits(b[e][1]))


def test_a_run_that_ended_with_an_error_is_kept_as_streamed(tmp_path: Path) -> None:
    path = tmp_path / "recording.rrd"
    _streamed_run(path, error=KeyboardInterrupt()).close()
    n = _as_streamed(path)
    assert n == read_chunk_counts(path)["recording"]
    with pytest.raises(ZeroDivisionError), RerunRecorder(tmp_path / "exc.rrd") as rec:
        for k in range(3):
            rec.series("/m/x/a", np.arange(k * 10, k * 10 + 10), np.zeros(10))
        raise ZeroDivisionError
    assert read_chunk_counts(tmp_path / "exc.rrd")["recording"] >= 3


@pytest.mark.filterwarnings("error::cosim.rerun_compact.RecordingCompactionWarning")
def test_a_failing_compaction_keeps_the_file(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "recording.rrd"
    rec = _streamed_run(path)
    rec.close(compact=False)
    original = path.read_bytes()
    failing = tmp_path / "rerun"
    failing.write_text(f"#!{sys.executable}\nimport sys\nsys.stderr.write('boom')\n"
                       "open(sys.argv[-1], 'wb').write(b'half')\nsys.exit(3)\n")
    failing.chmod(0o755)
    monkeypatch.setattr(rerun_compact, "rerun_executable", lambda: failing)
    with pytest.raises(RecordingCompactionWarning, match="exited with 3: boom"):
        compact_recording(path)
    # An output that does not read as the same recording is not taken either.
    failing.write_text(f"#!{sys.executable}\nimport sys\n"
                       "open(sys.argv[-1], 'wb').write(b'RRF2 not a recording')\n")
    with pytest.raises(RecordingCompactionWarning, match="does not read as the same"):
        compact_recording(path)
    monkeypatch.setattr(rerun_compact, "rerun_executable", lambda: None)
    with pytest.raises(RecordingCompactionWarning, match="rerun_cli"):
        compact_recording(path)
    assert path.read_bytes() == original
    assert sorted(p.name for p in tmp_path.iterdir()) == ["recording.rrd", "rerun"]


def test_an_interrupted_compaction_keeps_the_file(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "recording.rrd"
    _streamed_run(path).close(compact=False)
    original = path.read_bytes()
    real_run = subprocess.run

    def interrupted(args: list[str], **kw: Any) -> subprocess.CompletedProcess[bytes]:
        real_run(args, **kw)  # the copy is written, then Ctrl-C before it replaces the file
        raise KeyboardInterrupt

    monkeypatch.setattr(rerun_compact.subprocess, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        compact_recording(path)
    assert path.read_bytes() == original
    assert [p.name for p in tmp_path.iterdir()] == ["recording.rrd"]


def test_a_recording_with_nothing_to_merge_is_left_alone(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[Path] = []
    monkeypatch.setattr(rerun_recorder, "compact_recording",
                        lambda path, blueprint=None: calls.append(path))
    with RerunRecorder(tmp_path / "one.rrd") as rec:
        rec.series("/m/x/a", np.arange(10), np.zeros(10))
        rec.series("/m/x/b", np.arange(10), np.zeros(10))
    assert calls == []
    with RerunRecorder(tmp_path / "two.rrd") as rec:
        rec.series("/m/x/a", np.arange(10), np.zeros(10))
        rec.series("/m/x/a", np.arange(10, 20), np.zeros(10))
    assert calls == [tmp_path / "two.rrd"]


# ------------------------------------------------------------------- the final blueprint


def _start_and_final() -> tuple[rrb.Blueprint, rrb.Blueprint]:
    start = rrb.Blueprint(rrb.Tabs(rrb.TimeSeriesView(origin="/m", name="start view"),
                                   name="start"))
    final = rrb.Blueprint(rrb.Tabs(rrb.TimeSeriesView(origin="/m", name="start view"),
                                   rrb.TimeSeriesView(origin="/m/x", name="final view"),
                                   active_tab=1))
    return start, final


def _blueprints(path: Path) -> tuple[int, list[str | None], str | None]:
    """The blueprint stores of a file, its view names and its active root tab."""
    return (len(rr.chunk.RrdReader(path).blueprints()),
            sorted(v.name or "" for v in read_blueprint_views(path)),
            read_blueprint_tabs(path).active)


@pytest.mark.parametrize("blocks", [1, 3])
def test_a_complete_run_holds_its_final_blueprint_only(tmp_path: Path, blocks: int) -> None:
    """Compacted or with nothing to merge, the file of a complete run holds one blueprint, the
    final one; the data reads back unchanged (a final blueprint in place of the start one in
    the same file: ``rerun rrd verify`` accepts it)."""
    start, final = _start_and_final()
    path, kept = tmp_path / "recording.rrd", tmp_path / "kept.rrd"
    for p, close in ((path, True), (kept, False)):
        with RerunRecorder(p, blueprint=start) as rec:
            for k in range(blocks):
                rec.series("/m/x/a", np.arange(k * 10, k * 10 + 10), np.sin(np.arange(10.0)))
            rec.set_final_blueprint(final)
            if not close:
                rec.close(compact=False)
    assert _blueprints(path) == (1, ["final view", "start view"], "final view")
    assert _blueprints(kept) == (1, ["start view"], None)  # not compacted: the start one
    a, b = read_recording(path), read_recording(kept)
    assert np.array_equal(a["/m/x/a"][0], b["/m/x/a"][0])
    assert np.array_equal(bits(a["/m/x/a"][1]), bits(b["/m/x/a"][1]))
    done = subprocess.run([str(rerun_executable()), "rrd", "verify", str(path)],
                          check=False, capture_output=True,
                          env={**os.environ, "RUST_LOG": "warn"})
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.rrd", "recording.rrd"]


def test_an_interrupted_or_failed_run_keeps_its_start_blueprint(tmp_path: Path) -> None:
    start, final = _start_and_final()
    path = tmp_path / "recording.rrd"
    rec = _streamed_run(path, error=KeyboardInterrupt())
    rec.set_final_blueprint(final)
    rec.close()
    assert _blueprints(path)[0] == 1 and "final view" not in _blueprints(path)[1]
    with pytest.raises(ZeroDivisionError), RerunRecorder(tmp_path / "exc.rrd",
                                                         blueprint=start) as r:
        r.series("/m/x/a", np.arange(10), np.zeros(10))
        r.set_final_blueprint(final)
        raise ZeroDivisionError
    assert _blueprints(tmp_path / "exc.rrd") == (1, ["start view"], None)


@pytest.mark.filterwarnings("error::cosim.rerun_compact.RecordingCompactionWarning")
def test_a_final_blueprint_that_cannot_be_written_keeps_the_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    start, final = _start_and_final()
    path = tmp_path / "recording.rrd"
    with RerunRecorder(path, blueprint=start) as rec:
        rec.series("/m/x/a", np.arange(10), np.zeros(10))
        rec.close(compact=False)
    original = path.read_bytes()

    def broken(self: rrb.Blueprint, application_id: str, path: object = None) -> None:
        raise RuntimeError("no blueprint today")

    monkeypatch.setattr(rrb.Blueprint, "save", broken)
    with pytest.raises(RecordingCompactionWarning, match="no blueprint today"):
        compact_recording(path, blueprint=final)
    assert path.read_bytes() == original
    assert [p.name for p in tmp_path.iterdir()] == ["recording.rrd"]
