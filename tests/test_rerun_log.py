"""Tests of cosim.rerun_log: write a recording, read it back exactly, and its failure modes.

Values are compared bit for bit (float64 via their uint64 patterns, so -0.0, NaN and
subnormals count too) and time stamps exactly in int64 ns; 3D poses exactly in float32,
the precision rerun stores them in.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest
import rerun as rr

from cosim.errors import CosimError
from cosim.rerun_log import (
    BUS_FRAMES_ENTITY,
    LOOPBACK_BIND_IP,
    RecordingError,
    RecordingInputError,
    RecordingNotFoundError,
    RerunRecorder,
    default_blueprint,
)
from cosim.rerun_read import (
    BlueprintView,
    list_entities,
    read_blueprint_views,
    read_images,
    read_recording,
    read_text_log,
    read_transform_3d,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
TICK_NS = 125_000  # cosim.clock.DRIVE_TICK_NS


def bits(a: np.ndarray) -> np.ndarray:
    """The IEEE-754 bit patterns of a float64 array, for an exact comparison."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def make_png(path: Path, slope: float) -> Path:
    fig, ax = plt.subplots(figsize=(2, 1.5), dpi=50)
    ax.semilogx([1, 10, 100], [0, -slope, -2 * slope])
    fig.savefig(path, format="png")
    plt.close(fig)
    return path


def awkward_values(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Random float64 with the values a lossy path would change: -0.0, subnormals, NaN, huge."""
    v = rng.standard_normal(shape) * 10.0 ** rng.integers(-300, 300, size=shape)
    flat = v.reshape(-1)
    flat[:4] = [-0.0, 5e-324, np.nan, -1.7976931348623157e308]
    return v


# ---------------------------------------------------------------------------------------
# Round trip
# ---------------------------------------------------------------------------------------


def test_round_trip_series_text_image_and_3d(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    path = tmp_path / "run.rrd"
    # A start beyond 2**53 ns: float64 cannot hold t0 + 1, so any float path on the time
    # axis would show up as a changed stamp.
    t0 = 2**53 + 1
    pos_t = [t0 + np.arange(0, 700) * TICK_NS, t0 + np.arange(700, 1000) * TICK_NS + 3]
    pos_v = [awkward_values(rng, (700,)), awkward_values(rng, (300,))]
    # Irregular steps (1 ns to 1 ms) and a second entity with 3 series per sample.
    cur_t_all = np.cumsum(rng.integers(1, 1_000_000, size=1284)).astype(np.int64)
    cur_t = [cur_t_all[:50], cur_t_all[50:]]
    cur_v = [awkward_values(rng, (50, 3)), awkward_values(rng, (1234, 3))]

    frames_t = [np.array([0, 0, 0, 1_000_000, 1_000_000]), np.array([1_000_000, 2_000_000])]
    frames = [["080#", "181#0F00", "182#0F00", "080#", "181#2700"], ["182#2700", "080#"]]
    png_static = make_png(tmp_path / "frf.png", 20.0)
    png_timed = make_png(tmp_path / "bode.png", 40.0)
    ram_t = [np.arange(5) * 1_000_000, np.arange(5, 9) * 1_000_000]
    ram_tr = [rng.standard_normal((5, 3)), rng.standard_normal((4, 3))]
    angle = np.linspace(0.0, 0.3, 9)
    ram_q = np.c_[np.sin(angle / 2), np.zeros(9), np.zeros(9), np.cos(angle / 2)]

    with RerunRecorder(path, recording_id="round-trip") as rec:
        for i in range(2):
            rec.series("/mill/x/position", pos_t[i], pos_v[i], name="position", unit="m")
            rec.series(
                "/mill/x/phase_current",
                cur_t[i],
                cur_v[i],
                name=["u", "v", "w"],
                unit="A",
                color=[(255, 0, 0), (0, 255, 0), (0, 0, 255)],
            )
            rec.text_log(BUS_FRAMES_ENTITY, frames_t[i], frames[i], level="DEBUG")
            rec.ram_3d(
                "/press/ram",
                ram_t[i],
                ram_tr[i],
                quaternion_xyzw=ram_q[:5] if i == 0 else ram_q[5:],
                half_size_m=(1.5, 0.1, 0.25) if i == 0 else None,
            )
        rec.text_log("/mill/events", [2_000_000, 5_000_000], ["fault 0x2310", "reset"],
                     level=["ERROR", "INFO"])
        rec.image("/mill/frf/velocity_loop", png_static)
        rec.image("/mill/frf/velocity_loop", png_timed, t_ns=4_000_000)
    assert rec.closed

    series = read_recording(path)
    assert set(series) == {"/mill/x/position", "/mill/x/phase_current"}
    t, v = series["/mill/x/position"]
    assert t.dtype == np.int64 and v.dtype == np.float64
    np.testing.assert_array_equal(t, np.concatenate(pos_t))
    np.testing.assert_array_equal(bits(v), bits(np.concatenate(pos_v)))
    t, v = series["/mill/x/phase_current"]
    assert v.shape == (1284, 3)
    np.testing.assert_array_equal(t, cur_t_all)
    np.testing.assert_array_equal(bits(v), bits(np.concatenate(cur_v)))

    # The filter narrows the read.
    assert set(read_recording(path, contents="/mill/x/position")) == {"/mill/x/position"}

    log = read_text_log(path, BUS_FRAMES_ENTITY)
    np.testing.assert_array_equal(log.t_ns, np.concatenate(frames_t))
    assert log.texts == frames[0] + frames[1]  # repeated stamps kept, in logging order
    assert log.levels == ["DEBUG"] * 7
    events = read_text_log(path, "/mill/events")
    assert events.texts == ["fault 0x2310", "reset"]
    assert events.levels == ["ERROR", "INFO"]
    np.testing.assert_array_equal(events.t_ns, [2_000_000, 5_000_000])

    images = read_images(path, "/mill/frf/velocity_loop")
    assert images == [(None, png_static.read_bytes()), (4_000_000, png_timed.read_bytes())]

    ram = read_transform_3d(path, "/press/ram")
    np.testing.assert_array_equal(ram.t_ns, np.arange(9) * 1_000_000)
    np.testing.assert_array_equal(ram.translation_m, np.concatenate(ram_tr).astype(np.float32))
    np.testing.assert_array_equal(ram.quaternion_xyzw, ram_q.astype(np.float32))
    np.testing.assert_array_equal(ram.half_size_m, np.float32([1.5, 0.1, 0.25]))
    np.testing.assert_array_equal(ram.center_m, np.zeros(3, np.float32))

    entities = list_entities(path)
    assert entities["/mill/x/position"] == ["Scalars:scalars", "SeriesLines:names"]
    assert "SeriesLines:colors" in entities["/mill/x/phase_current"]
    assert entities["/mill/frf/velocity_loop"] == ["EncodedImage:blob", "EncodedImage:media_type"]
    assert {"Boxes3D:half_sizes", "Transform3D:translation", "Transform3D:quaternion"} <= set(
        entities["/press/ram"]
    )

    # Styling is static, logged once, with the unit in the legend name.
    store = rr.chunk.RrdReader(path).stream().collect()
    static = store.reader(index=None, contents="/mill/x/**").to_arrow_table()
    assert static.column("/mill/x/position:SeriesLines:names").to_pylist() == [["position [m]"]]
    assert static.column("/mill/x/phase_current:SeriesLines:names").to_pylist() == [
        ["u [A]", "v [A]", "w [A]"]
    ]
    # One timeline only: sim_time (no log_time / log_tick from rr.log defaults).
    assert [c.name for c in store.schema().index_columns()] == ["sim_time"]
    summary = store.summary().splitlines()
    styling = [ln for ln in summary if "SeriesLines" in ln]
    assert len(styling) == 2 and all("static=True" in ln for ln in styling)


# ---------------------------------------------------------------------------------------
# Blueprint
# ---------------------------------------------------------------------------------------


def test_default_blueprint_is_stored_in_the_file(tmp_path: Path) -> None:
    bp = default_blueprint(
        "rack",
        ["master", "slave"],
        {"velocity": ["velocity_cmd", "velocity"], "torque": ["torque"]},
        images=["/rack/frf/velocity_loop", "/rack/frf/position_loop"],
        has_bus=True,
        has_3d=True,
    )
    path = tmp_path / "bp.rrd"
    with RerunRecorder(path, blueprint=bp) as rec:
        rec.series("/rack/master/velocity", [0, TICK_NS], [0.0, 1.0])
    views = read_blueprint_views(path)
    q_vel = ("$origin/velocity_cmd", "$origin/velocity")
    q_all = ("$origin/**",)
    expected = {
        BlueprintView("TimeSeries", "/rack/master", "master: velocity", q_vel),
        BlueprintView("TimeSeries", "/rack/master", "master: torque", ("$origin/torque",)),
        BlueprintView("TimeSeries", "/rack/slave", "slave: velocity", q_vel),
        BlueprintView("TimeSeries", "/rack/slave", "slave: torque", ("$origin/torque",)),
        BlueprintView("TextLog", "/bus/frames", "bus frames", q_all),
        BlueprintView("TextLog", "/rack/events", "rack events", q_all),
        BlueprintView("2D", "/rack/frf/velocity_loop", "velocity_loop", q_all),
        BlueprintView("2D", "/rack/frf/position_loop", "position_loop", q_all),
        BlueprintView("3D", "/rack", "rack 3D", q_all),
    }
    assert set(views) == expected and len(views) == len(expected)

    # The time panel is set to the sim_time timeline.
    reader = rr.chunk.RrdReader(path)
    (entry,) = reader.blueprints()
    timeline = "TimePanelBlueprint:timeline"
    (panel,) = reader.stream(store=entry).filter(components=timeline).to_chunks()
    assert panel.to_record_batch().column(timeline).to_pylist() == [["sim_time"]]


def test_generic_blueprint_stored_when_none_given(tmp_path: Path) -> None:
    path = tmp_path / "generic.rrd"
    with RerunRecorder(path):
        pass
    kinds = {(v.kind, v.origin) for v in read_blueprint_views(path)}
    assert kinds == {("TimeSeries", "/"), ("TextLog", BUS_FRAMES_ENTITY)}


def test_the_steps_of_a_run_have_their_spans(tmp_path: Path) -> None:
    """A step's span starts at the first event noted since the previous step (the one that
    starts its segment, even at the previous step's end: the order of noting decides), else
    where the previous step ended; noting steps logs nothing."""
    with RerunRecorder(tmp_path / "steps.rrd") as rec:
        events: list[int] = [0, 40]  # bring-up messages
        rec.note_step("bring-up", 40, events)
        rec.note_step("settle", 90, events)  # no event in it
        events.append(90)  # "bending cycle started", at the end of the previous step
        events.append(300)  # "bending cycle done"
        rec.note_step("bending cycle", 310, events)
        events.append(320)
        rec.note_step("analysis", 320, events)
        with pytest.raises(RecordingInputError, match="integer ns"):
            rec.note_step("late", 1.5, events)  # type: ignore[arg-type]
    assert rec.steps == {"bring-up": (0, 40), "settle": (40, 90), "bending cycle": (90, 310),
                         "analysis": (320, 320)}
    rec.note_step("report", 320, events)  # after close: bookkeeping only
    assert list_entities(tmp_path / "steps.rrd") == {}


def test_blueprint_rejects_bad_names() -> None:
    with pytest.raises(RecordingInputError, match="x y"):
        default_blueprint("mill", ["x y"], {"pos": ["position"]}, images=[], has_bus=False)
    with pytest.raises(RecordingInputError, match="'pos' lists no signals"):
        default_blueprint("mill", ["x"], {"pos": []}, images=[], has_bus=False)


# ---------------------------------------------------------------------------------------
# Failure safety
# ---------------------------------------------------------------------------------------


def test_exception_inside_with_keeps_what_was_logged(tmp_path: Path) -> None:
    path = tmp_path / "crash.rrd"
    t = np.arange(100, dtype=np.int64) * TICK_NS
    v = np.sin(np.arange(100) * 0.1)

    class Boom(RuntimeError):
        pass

    with pytest.raises(Boom, match="FMU fault"), RerunRecorder(path) as rec:
        rec.series("/mill/x/velocity", t, v, unit="m/s")
        rec.text_log("/mill/events", [t[-1]], ["drive fault"], level="ERROR")
        raise Boom("FMU fault at tick 800")
    assert rec.closed
    with pytest.raises(RecordingError, match="closed"):
        rec.series("/mill/x/velocity", t + 10**9, v)

    got_t, got_v = read_recording(path)["/mill/x/velocity"]
    np.testing.assert_array_equal(got_t, t)
    np.testing.assert_array_equal(bits(got_v), bits(v))
    assert read_text_log(path, "/mill/events").texts == ["drive fault"]
    # The file was finalized (footer written): the manifest-based LazyStore opens it.
    assert len(rr.chunk.RrdReader(path).store()) >= 3


def test_hard_kill_after_flush_keeps_flushed_data(tmp_path: Path) -> None:
    """A run killed outright (an FMU segfault) loses only what came after the last flush."""
    path = tmp_path / "killed.rrd"
    script = textwrap.dedent(
        f"""
        import os, signal, numpy as np
        from cosim.rerun_log import RerunRecorder
        rec = RerunRecorder({str(path)!r})
        rec.series("/mill/x/torque", np.arange(500) * {TICK_NS}, np.arange(500) * 0.5)
        rec.flush()
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    proc = subprocess.run([sys.executable, "-c", script], env=env, cwd=REPO_ROOT, timeout=60,
                          check=False)  # it is killed: the return code is the point
    assert proc.returncode == -signal.SIGKILL
    with pytest.warns(Warning, match="no footer"):
        got = read_recording(path)
    t, v = got["/mill/x/torque"]
    np.testing.assert_array_equal(t, np.arange(500) * TICK_NS)
    np.testing.assert_array_equal(v, np.arange(500) * 0.5)


# ---------------------------------------------------------------------------------------
# Bad input is refused with a message naming it
# ---------------------------------------------------------------------------------------


@pytest.fixture
def recorder(tmp_path: Path) -> Iterator[RerunRecorder]:
    rec = RerunRecorder(tmp_path / "bad.rrd")
    yield rec
    rec.close()


def test_series_time_axis_is_checked(recorder: RerunRecorder) -> None:
    with pytest.raises(RecordingInputError, match=r"increasing; t_ns\[1\]=5 then t_ns\[2\]=5"):
        recorder.series("/m/x/p", [0, 5, 5], [1.0, 2.0, 3.0])
    with pytest.raises(RecordingInputError, match="integer ns, got dtype float64"):
        recorder.series("/m/x/p", np.array([0.0, 1e-3]), [1.0, 2.0])
    recorder.series("/m/x/p", [0, 10], [1.0, 2.0])
    with pytest.raises(RecordingInputError, match=r"t_ns\[0\]=10 does not follow .* 10 ns"):
        recorder.series("/m/x/p", [10, 20], [1.0, 2.0])
    recorder.series("/m/x/p", [11, 20], [1.0, 2.0])  # a proper continuation is accepted


def test_series_shapes_and_styling_are_checked(recorder: RerunRecorder) -> None:
    with pytest.raises(RecordingInputError, match=r"shape \(3,\) must be \(2,\)"):
        recorder.series("/m/x/p", [0, 1], [1.0, 2.0, 3.0])
    with pytest.raises(RecordingInputError, match="not numeric"):
        recorder.series("/m/x/p", [0, 1], ["a", "b"])
    with pytest.raises(RecordingInputError, match="2 names for 3 series"):
        recorder.series("/m/x/i", [0], [[1.0, 2.0, 3.0]], name=["u", "v"])
    with pytest.raises(RecordingInputError, match="outside 0..255"):
        recorder.series("/m/x/p", [0], [1.0], color=(300, 0, 0))
    recorder.series("/m/x/i", [0], [[1.0, 2.0, 3.0]])
    with pytest.raises(RecordingInputError, match="2 series per sample, but earlier chunks had 3"):
        recorder.series("/m/x/i", [1], [[1.0, 2.0]])
    recorder.series("/m/x/q", [0], [1.0], name="q", unit="m")
    with pytest.raises(RecordingInputError, match="differs from the first call"):
        recorder.series("/m/x/q", [1], [1.0], name="q", unit="mm")
    with pytest.raises(RecordingInputError, match="/m/x/q: the entity already holds series"):
        recorder.text_log("/m/x/q", [5], ["x"])
    with pytest.raises(RecordingInputError, match="entity path 'm/x/p'"):
        recorder.series("m/x/p", [0], [1.0])


def test_text_image_and_3d_inputs_are_checked(recorder: RerunRecorder, tmp_path: Path) -> None:
    with pytest.raises(RecordingInputError, match="level 'VERBOSE'"):
        recorder.text_log("/bus/frames", [0], ["x"], level="VERBOSE")
    with pytest.raises(RecordingInputError, match="2 texts for 1 time stamps"):
        recorder.text_log("/bus/frames", [0], ["x", "y"])
    recorder.text_log("/bus/frames", [5, 5], ["x", "y"])
    with pytest.raises(RecordingInputError, match=r"t_ns\[0\]=4 is before .* 5 ns"):
        recorder.text_log("/bus/frames", [4], ["z"])
    not_png = tmp_path / "plot.png"
    not_png.write_bytes(b"GIF89a")
    with pytest.raises(RecordingInputError, match="is not a PNG"):
        recorder.image("/m/frf", not_png)
    with pytest.raises(RecordingNotFoundError, match="missing.png"):
        recorder.image("/m/frf", tmp_path / "missing.png")
    with pytest.raises(RecordingInputError, match="first call needs half_size_m"):
        recorder.ram_3d("/p/ram", [0], [[0.0, 0.0, 0.0]])
    with pytest.raises(RecordingInputError, match="not of unit norm"):
        recorder.ram_3d("/p/ram", [0], [[0.0, 0.0, 0.0]], quaternion_xyzw=[[0, 0, 0, 2.0]],
                        half_size_m=(1, 1, 1))


def test_rerun_misuse_raises_instead_of_warning() -> None:
    """rerun only warns on misuse outside strict mode; the recorder's calls must raise."""
    from cosim.rerun_conventions import _strict_rerun

    with pytest.raises(RecordingError, match="rerun failed in probe"), _strict_rerun("probe"):
        rr.Scalars.columns(scalars=["not", "a", "number"])
    # Strict mode was scoped to the block: the process-wide setting is back afterwards.
    from rerun.error_utils import strict_mode

    if not strict_mode():  # RERUN_STRICT unset, rerun's default
        with pytest.warns(Warning):
            rr.Scalars.columns(scalars=["not", "a", "number"])


def test_errors_share_the_package_root_and_builtins(tmp_path: Path) -> None:
    with pytest.raises(RecordingInputError, match=r"'.*run\.txt' must end in \.rrd") as bad:
        RerunRecorder(tmp_path / "run.txt")
    assert isinstance(bad.value, CosimError) and isinstance(bad.value, ValueError)
    with pytest.raises(RecordingNotFoundError, match="nowhere") as missing:
        RerunRecorder(tmp_path / "nowhere" / "run.rrd")
    assert isinstance(missing.value, FileNotFoundError)
    with pytest.raises(FileNotFoundError, match="absent.rrd"):
        read_recording(tmp_path / "absent.rrd")
    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(b"not an rrd file at all")
    with pytest.raises(RecordingError, match="garbage.rrd"):
        read_recording(garbage)


def test_rerun_disabled_by_environment_is_an_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(RecordingError, match="RERUN='off'"):
        RerunRecorder(tmp_path / "off.rrd")


def test_repeated_time_stamps_written_elsewhere_are_not_read_silently(tmp_path: Path) -> None:
    """A foreign file with two samples at one stamp: the reader must not drop one quietly."""
    path = tmp_path / "dup.rrd"
    rec = rr.RecordingStream("foreign", recording_id="dup")
    rec.save(path)
    rec.send_columns(
        "/m/x/p",
        indexes=[rr.TimeColumn("sim_time", duration=np.array([0, 0, 5]).astype("timedelta64[ns]"))],
        columns=rr.Scalars.columns(scalars=[1.0, 2.0, 3.0]),
    )
    rec.disconnect()
    with pytest.raises(RecordingError, match="3 samples logged but only 2 distinct"):
        read_recording(path)


# ---------------------------------------------------------------------------------------
# Opt-in live viewing: loopback only
# ---------------------------------------------------------------------------------------


def _listeners(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) listening on ``port``."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        with open(table) as fh:
            next(fh)
            for line in fh:
                cols = line.split()
                addr, port_hex = cols[1].rsplit(":", 1)
                if int(port_hex, 16) == port and cols[3] == "0A":  # 0A = TCP_LISTEN
                    found.append(addr)
    return found


def test_serve_grpc_binds_loopback_only(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind((LOOPBACK_BIND_IP, 0))
        port = s.getsockname()[1]
    path = tmp_path / "served.rrd"
    with RerunRecorder(path, serve_grpc_port=port) as rec:
        assert rec.grpc_uri == f"rerun+http://127.0.0.1:{port}/proxy"
        rec.series("/m/x/p", [0, 1], [1.0, 2.0])
        deadline = time.monotonic() + 5.0
        while not _listeners(port) and time.monotonic() < deadline:
            time.sleep(0.05)
        listeners = _listeners(port)
        assert listeners == ["0100007F"], listeners  # 127.0.0.1 only, no wildcard address
    np.testing.assert_array_equal(read_recording(path)["/m/x/p"][1], [1.0, 2.0])
    assert read_blueprint_views(path)  # the blueprint reaches the file through set_sinks too


# ---------------------------------------------------------------------------------------
# Throughput
# ---------------------------------------------------------------------------------------


def test_series_throughput_one_million_samples(tmp_path: Path) -> None:
    n = 1_000_000
    t = np.arange(n, dtype=np.int64) * TICK_NS
    v = np.random.default_rng(1).standard_normal(n)
    path = tmp_path / "big.rrd"
    with RerunRecorder(path) as rec:
        start = time.perf_counter()
        # As an observer would: 1 s of 8 kHz data per call.
        for i in range(0, n, 8000):
            rec.series("/mill/x/velocity", t[i : i + 8000], v[i : i + 8000])
        sent = time.perf_counter()
        rec.flush()
        flushed = time.perf_counter()
    start_read = time.perf_counter()
    got_t, got_v = read_recording(path)["/mill/x/velocity"]
    read_s = time.perf_counter() - start_read
    rate_send = n / (sent - start)
    rate_flush = n / (flushed - start)
    print(
        f"\nseries(): {rate_send / 1e6:.2f} M samples/s to send, {rate_flush / 1e6:.2f} M/s incl. "
        f"flush to disk; read_recording: {n / read_s / 1e6:.2f} M samples/s; "
        f"file {path.stat().st_size / 1e6:.1f} MB"
    )
    np.testing.assert_array_equal(got_t, t)
    np.testing.assert_array_equal(bits(got_v), bits(v))
    # Per-sample rr.log runs at about 23 k samples/s (measured); bulk must be far above.
    assert rate_flush > 2e5
