"""Runs of any length: the recorder streams its blocks to disk, the memory stays flat.

* The signals file (``signals.arrow``) and the Rerun recording read back as one series, bit
  for bit equal to what the recorder held in memory (NaN, -0.0 and inf included).
* A ring buffer keeps only the latest span on disk; an unfinished file (no footer) still
  gives every complete block.
* ``cosim cnc --duration 600`` in a subprocess: its resident memory at 10 simulated minutes
  (peak, ``VmHWM``) stays within 10 % of what it was at 2 simulated minutes, with the Rerun
  recording on and off.
* A ``cosim cnc --duration`` run killed with SIGKILL keeps every block written before it.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pyarrow import feather

from cosim.clock import TickClock
from cosim.errors import CosimError
from cosim.observers import _CHUNK, SignalRecorder
from cosim.rerun_log import RerunRecorder
from cosim.rerun_observer import RerunObserver
from cosim.rerun_read import read_recording
from cosim.signals import (
    PARTS_DIR,
    SIGNALS_FILE,
    SignalFileError,
    SignalWriter,
    read_signals,
    signal_files,
)

CYCLE_NS = 1_000_000
#: Allowed growth of the resident memory from 2 to 10 simulated minutes (peak, VmHWM).
RSS_TOLERANCE = 0.10


def bits(a: np.ndarray) -> np.ndarray:
    """The IEEE-754 bit patterns of a float64 array, for an exact comparison."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


class _Master:
    def __init__(self) -> None:
        self.clock = TickClock(tick_ns=125_000, cycle_ns=CYCLE_NS)


def _values(i: int) -> tuple[float, float, float]:
    """Sample ``i``: odd values (NaN, -0.0, inf, a subnormal) now and then."""
    special = (np.nan, -0.0, np.inf, 5e-324)
    a = special[i // 1000 % 4] if i % 1000 == 7 else np.sin(i * 1e-3)
    return float(a), -0.5 * i, float(i % 3)


class _Run:
    """A master clock and the sample source of a recorder: :func:`_values` of the cycle."""

    def __init__(self) -> None:
        self.master = _Master()
        self.i = -1

    def sample(self) -> tuple[float, float, float]:
        return _values(self.i)

    def cycles(self, n: int, *observers: object) -> None:
        for _ in range(n):
            self.i += 1
            self.master.clock.advance_cycle()
            for obs in observers:
                obs.on_cycle(self.master)  # type: ignore[attr-defined]

    def stop(self, *observers: object) -> None:
        for obs in observers:
            obs.on_stop(self.master, None)  # type: ignore[attr-defined]


def test_streamed_blocks_read_back_bit_for_bit_from_file_and_recording(tmp_path: Path) -> None:
    names = ["/m/x/a", "/m/x/b", "/m/x/c"]
    units = {"/m/x/a": "m", "/m/x/b": "m/s", "/m/x/c": ""}
    run = _Run()
    kept = SignalRecorder(names, run.sample)  # in memory, as a commissioning session keeps it
    writer = SignalWriter(tmp_path, ["a", "b", "c"], {"a": "m", "b": "m/s"},
                          metadata={"machine": "m"})
    kept.add_listener(writer.write)
    seen: list[int] = []
    kept.add_listener(lambda t, v: seen.append(len(t)))
    n = 2 * _CHUNK + 123  # two whole blocks and a partial one
    with RerunRecorder(tmp_path / "recording.rrd") as rrd:
        observer = RerunObserver(rrd, kept, units)
        run.cycles(n, kept, observer)
        assert seen == [_CHUNK, _CHUNK]  # whole blocks while running
        run.stop(kept, observer)
    writer.close()
    assert seen == [_CHUNK, _CHUNK, 123]

    data = read_signals(tmp_path)
    assert data.complete and data.metadata == {"machine": "m"}
    assert data.units == {"a": "m", "b": "m/s", "c": ""}
    assert np.array_equal(data.t_ns, kept.t_ns)
    assert np.array_equal(data.t_ns, (np.arange(n) + 1) * CYCLE_NS)
    recording = read_recording(tmp_path / "recording.rrd")
    for name, short in zip(names, "abc", strict=True):
        assert np.array_equal(bits(data.signals[short]), bits(kept.values(name))), short
        t_rrd, v_rrd = recording[name]
        assert np.array_equal(t_rrd, kept.t_ns), name
        assert np.array_equal(bits(v_rrd), bits(kept.values(name))), name
    assert np.isnan(data.signals["a"]).sum() == np.isnan(kept.values(names[0])).sum() > 0
    # A finished file is a plain Arrow IPC (Feather v2) file: one call in pyarrow or pandas.
    table = feather.read_table(tmp_path / SIGNALS_FILE)
    assert table.num_rows == n and table.schema.field("a").metadata == {b"unit": b"m"}
    pd = pytest.importorskip("pandas")
    frame = pd.read_feather(tmp_path / SIGNALS_FILE)
    assert list(frame.columns) == ["t_ns", "a", "b", "c"] and len(frame) == n


def test_a_streaming_recorder_reuses_one_block_and_keeps_running_figures(tmp_path: Path) -> None:
    run = _Run()
    rec = SignalRecorder(["/a", "/b", "/c"], run.sample, keep=False)
    writer = SignalWriter(tmp_path, ["a", "b", "c"])
    rec.add_listener(writer.write)
    run.cycles(3 * _CHUNK, rec)
    assert rec.last("/b") == -0.5 * (3 * _CHUNK - 1)  # the block just completed
    run.cycles(5, rec)
    assert rec.last("/b") == -0.5 * (3 * _CHUNK + 4)
    with pytest.raises(CosimError, match="keep=False"):
        rec.values("/a")
    assert len(rec._blocks_v) == 1  # one block, reused
    run.stop(rec)
    writer.close()
    data = read_signals(tmp_path)
    n = 3 * _CHUNK + 5
    assert rec.count == n == data.t_ns.size
    a = np.array([_values(i)[0] for i in range(n)])
    assert np.array_equal(bits(data.signals["a"]), bits(a))
    assert rec.max_abs("/a") == np.max(np.abs(a[np.isfinite(a)]))
    assert rec.max_abs("/b") == 0.5 * (n - 1)
    assert np.isnan(SignalRecorder(["/x"], lambda: (1.0,)).max_abs("/x"))
    assert np.isnan(SignalRecorder(["/x"], lambda: (1.0,)).last("/x"))


def test_ring_buffer_keeps_the_latest_span_only(tmp_path: Path) -> None:
    ring_s = 20.0
    with SignalWriter(tmp_path, ["x"], ring_buffer_s=ring_s) as writer:
        for i in range(60):  # 60 blocks of 1000 cycles at 1 ms: 60 s
            t = (np.arange(i * 1000, (i + 1) * 1000, dtype=np.int64) + 1) * CYCLE_NS
            writer.write(t, t[:, None] * 1e-9)
            data = read_signals(tmp_path)
            assert np.all(np.diff(data.t_ns) == CYCLE_NS)  # one series, nothing missing
            span_s = (data.t_ns[-1] - data.t_ns[0] + CYCLE_NS) * 1e-9
            if i >= ring_s:
                assert ring_s <= span_s <= 1.25 * ring_s + 1.0  # + one block
    files = signal_files(tmp_path)
    assert all(f.parent.name == PARTS_DIR for f in files) and 4 <= len(files) <= 6
    data = read_signals(tmp_path)
    assert data.complete and np.all(np.diff(data.t_ns) == CYCLE_NS)
    assert np.array_equal(data.signals["x"], data.t_ns * 1e-9)
    assert data.t_ns[-1] == 60_000 * CYCLE_NS
    # A new run in the same folder without the ring leaves its own file only.
    with SignalWriter(tmp_path, ["x"]) as writer:
        writer.write(np.array([1], dtype=np.int64), np.array([[1.0]]))
    assert signal_files(tmp_path) == [tmp_path / SIGNALS_FILE]
    assert not (tmp_path / PARTS_DIR).exists()


def test_an_unfinished_file_gives_every_complete_block(tmp_path: Path) -> None:
    out = tmp_path / "run"
    writer = SignalWriter(out, ["x", "y"])
    sizes = [(out / SIGNALS_FILE).stat().st_size]  # the schema is on disk before any block
    for i in range(4):
        t = np.arange(i * _CHUNK, (i + 1) * _CHUNK, dtype=np.int64)
        writer.write(t, np.column_stack([t * 0.5, -t * 1.0]))
        sizes.append((out / SIGNALS_FILE).stat().st_size)
    raw = (out / SIGNALS_FILE).read_bytes()  # as a SIGKILL leaves it: no footer
    writer.close()
    cut = tmp_path / "cut"
    cut.mkdir()
    for n_blocks, size in enumerate(sizes):
        for extra in (0, 100):  # at a block boundary, and 100 bytes into the next block
            (cut / SIGNALS_FILE).write_bytes(raw[:min(size + extra, len(raw))])
            data = read_signals(cut)
            assert not data.complete
            assert data.t_ns.size == n_blocks * _CHUNK
            assert np.array_equal(data.signals["x"], data.t_ns * 0.5)
    (cut / SIGNALS_FILE).write_bytes(raw[:4])
    with pytest.raises(SignalFileError):
        read_signals(cut)
    with pytest.raises(SignalFileError, match="holds no signals"):
        read_signals(tmp_path / "nowhere")


def test_the_machine_file_bounds_a_served_machine_s_signals() -> None:
    from cosim.errors import ScenarioError
    from cosim.machines import load_machine

    sc = load_machine("ballscrew", ["output.signal_decimation=10", "output.ring_buffer_s=3600"],
                      check_fmu=False)
    assert (sc.output.signal_decimation, sc.output.ring_buffer_s) == (10, 3600.0)
    with pytest.raises(ScenarioError, match="output.signal_decimation"):
        load_machine("ballscrew", ["output.signal_decimation=0"], check_fmu=False)
    with pytest.raises(ScenarioError, match="output.ring_buffer_s"):
        load_machine("ballscrew", ["output.ring_buffer_s=-1"], check_fmu=False)


def test_cnc_job_result_reads_the_streamed_file_equal_to_the_recording(tmp_path: Path) -> None:
    """A short ``cosim cnc`` run: the result's signals are the file's, and the .rrd's chunks
    are the same blocks, bit for bit."""
    from cosim.machines import load_machine
    from cosim.machines import run_cnc as run_cnc_job

    sc = load_machine("ballscrew", [f'bus.spec="virtual:long-{time.monotonic_ns()}"',
                                    "output.bus_log=false"])
    result = run_cnc_job(sc, tmp_path, in_process=True, duration_s=10.0)
    assert result.ok, result.summary["error"]
    data = read_signals(tmp_path)
    assert data.complete and data.t_ns.size == result.summary["cycles"] > 2 * _CHUNK
    assert np.array_equal(result.t_ns, data.t_ns)
    fe = data.signals["following_error"]
    assert result.summary["max_following_error_m"] == np.max(np.abs(fe[np.isfinite(fe)]))
    recording = read_recording(tmp_path / "recording.rrd", "/ballscrew/x/**")
    for name, values in result.signals.items():
        t_rrd, v_rrd = recording[f"/ballscrew/x/{name}"]
        assert np.array_equal(t_rrd, data.t_ns), name
        assert np.array_equal(bits(v_rrd), bits(values)), name
    # A later run in the same folder replaces the file: the old result says so.
    later = run_cnc_job(sc, tmp_path, in_process=True, duration_s=1.0)
    assert later.t_ns.size == later.summary["cycles"]
    stale = type(result)(result.summary, tmp_path, result.stamp)
    with pytest.raises(CosimError, match="replaced"):
        stale.signals  # noqa: B018


# ----------------------------------------------------------------- long runs, subprocess


def _status(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM of a process, kB."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(value.split()[0])
    return out


def _cnc(out: Path, duration_s: float, *sets: str) -> subprocess.Popen[bytes]:
    args = ["cnc", "ballscrew", "--in-process", "--duration", str(duration_s), "--no-progress",
            "--out", str(out), "--set", f'bus.spec="virtual:long-{time.monotonic_ns()}"',
            "--set", "output.bus_log=false"]
    for s in sets:
        args += ["--set", s]
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    return subprocess.Popen([sys.executable, "-m", "cosim.cli", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="needs Linux /proc")
@pytest.mark.parametrize("rerun", [True, False], ids=["rerun-on", "rerun-off"])
def test_ten_simulated_minutes_keep_the_memory_flat(rerun: bool, tmp_path: Path) -> None:
    """RSS at 2 simulated minutes vs the peak RSS of the whole 10-minute run (its end
    included). Before the recorder streamed, the whole run stayed in memory and was copied
    for ``signals.npz`` at the end: 69 MB at 2 minutes and a peak of 198 MB with rerun off
    (2.9x), 182 and 314 MB with rerun on (1.7x). Streaming: 94 -> 95 MB and 178 -> 183 MB."""
    duration_s = 600.0
    proc = _cnc(tmp_path, duration_s, f"output.rerun={'true' if rerun else 'false'}")
    samples: list[tuple[int, int, int]] = []  # (file bytes, VmRSS, VmHWM)
    path = tmp_path / SIGNALS_FILE
    try:
        while proc.poll() is None:
            try:
                st = _status(proc.pid)
                size = path.stat().st_size if path.exists() else 0
                sample = (size, st["VmRSS"], st["VmHWM"])
            except (OSError, KeyError):  # the process is ending: a zombie has no VmRSS
                break
            samples.append(sample)
            time.sleep(0.2)
        assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()  # type: ignore[union-attr]
    finally:
        if proc.poll() is None:
            proc.kill()
    data = read_signals(tmp_path, columns=["position"])
    assert data.complete and data.t_ns[-1] >= duration_s * 1e9
    final = path.stat().st_size
    # The file grows with the simulated time (equal blocks): 2 minutes is a fifth of it.
    at_2min = next(rss for size, rss, _ in samples if size >= final * 120 / duration_s)
    peak = max(hwm for _, _, hwm in samples)
    assert samples[-1][0] >= final * 0.95, "the sampling missed the end of the run"
    assert peak <= at_2min * (1 + RSS_TOLERANCE), (
        f"RSS {at_2min / 1024:.0f} MB at 2 min, peak {peak / 1024:.0f} MB at 10 min")


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # as the kill left it
def test_a_killed_cnc_run_keeps_every_block_written(tmp_path: Path) -> None:
    proc = _cnc(tmp_path, 600.0)  # with the Rerun recording
    path = tmp_path / SIGNALS_FILE
    block_bytes = _CHUNK * 9 * 8  # t_ns and 8 signals, 8 bytes each (and a little metadata)
    try:
        deadline = time.monotonic() + 120
        while not (path.exists() and path.stat().st_size > 6 * block_bytes):
            assert proc.poll() is None, proc.stderr.read().decode()  # type: ignore[union-attr]
            assert time.monotonic() < deadline, "no blocks written"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
    kept = tmp_path / "kept"
    shutil.copytree(tmp_path, kept, ignore=shutil.ignore_patterns("kept"))
    data = read_signals(kept)
    assert not data.complete
    n = data.t_ns.size
    assert n >= 6 * _CHUNK and n % _CHUNK == 0  # every whole block, nothing half
    assert np.all(np.diff(data.t_ns) == CYCLE_NS)
    assert data.t_ns[-1] < 600e9  # killed mid-run
    assert np.isfinite(data.signals["position"]).any()
    # The recording, flushed after each block, reads back too: the same blocks (the one
    # being logged at the kill may be missing), bit for bit.
    recording = read_recording(kept / "recording.rrd", "/ballscrew/x/**")
    t_rrd, v_rrd = recording["/ballscrew/x/position"]
    assert n - _CHUNK <= t_rrd.size <= n and t_rrd.size % _CHUNK == 0
    assert np.array_equal(t_rrd, data.t_ns[: t_rrd.size])
    assert np.array_equal(bits(v_rrd), bits(data.signals["position"][: t_rrd.size]))
