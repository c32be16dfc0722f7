"""A run owns its output folder: old and new results are never mixed, an interruption (SIGINT,
SIGTERM) or a full disk is recorded in ``summary.json`` with a readable recording and a trace
ending on a whole line, sweep workers die with their parent (:mod:`cosim.run_folder`).

The CLI cases run ``python -m cosim`` in a process of its own; every wait is bounded.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import pytest

from cosim.cli import main
from cosim.errors import OutputWriteError
from cosim.json_out import loads_strict
from cosim.observers import BusTrace
from cosim.rerun_log import RerunRecorder
from cosim.rerun_read import read_recording
from cosim.run_folder import PREVIOUS_SUFFIX, RunFolder, cut_rrd_to_whole_messages

ENV = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}


def _cosim(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "cosim", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)


def _wait_for(what: str, cond: Callable[[], bool], proc: subprocess.Popen[str] | None = None,
              timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the process ended (rc {proc.returncode}) before {what}: "
                                 f"{proc.stderr.read() if proc.stderr else ''}")
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} within {timeout_s} s")
        time.sleep(0.05)


def _summary(folder: Path) -> dict:
    return loads_strict((folder / "summary.json").read_text(encoding="utf-8"))


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


def _finish(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    return proc.returncode, out, err


def _fake_earlier_run(folder: Path, **summary: object) -> None:
    """What an earlier ``cosim run`` left: its summary (Kp 700), report and a plot."""
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"machine": "ballscrew", **summary}))
    (folder / "report.md").write_text("# Kp 700\n")
    (folder / "frf_mechanics.png").write_bytes(b"\x89PNG old")


def _children(pid: int) -> list[int]:
    out: list[int] = []
    for children in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            out += [int(c) for c in children.read_text().split()]
        except OSError:
            pass
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


# ------------------------------------------------------------------------ interruptions


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_run_keeps_its_own_files_only_and_says_so(tmp_path: Path,
                                                                  sig: signal.Signals) -> None:
    out = tmp_path / "out"
    _fake_earlier_run(out, drive={"gains": {"Kp": 700}})
    # the full-length experiments: the signal comes while the first FRF is measured
    proc = _cosim("run", "ballscrew", "--out", str(out), "--no-progress",
                  "--set", "drive.gains.Kp=600")
    _wait_for("running bus trace", lambda: _size(out / "bus.log") > 200_000, proc)
    proc.send_signal(sig)
    rc, _, err = _finish(proc)
    assert rc == 4, err
    assert "Traceback" not in err
    assert f"moved the earlier run in {out} to {out}{PREVIOUS_SUFFIX}" in err
    line = [x for x in err.splitlines() if x.startswith("cosim: interrupted")]
    assert line == [(f"cosim: interrupted ({sig.name}); partial results kept in {out}/ "
                     "(status interrupted): summary.json, bus.dbc, bus.log, drives/, "
                     "recording.rrd")], err
    # the earlier run moved away whole; nothing of it beside the new files
    previous = out.with_name(out.name + PREVIOUS_SUFFIX)
    assert sorted(p.name for p in previous.iterdir()) == [
        "frf_mechanics.png", "report.md", "summary.json"]
    assert sorted(p.name for p in out.iterdir()) == [
        "bus.dbc", "bus.log", "drives", "recording.rrd", "summary.json"]
    s = _summary(out)
    assert s["status"] == "interrupted" and s["error"] == f"interrupted by {sig.name}"
    assert s["command"] == "run" and "drive.gains.Kp=600" in s["argv"]
    assert s["files"] == ["summary.json", "bus.dbc", "bus.log", "drives/", "recording.rrd"]
    assert s["started_at"] < s["ended_at"]
    assert "move x" not in s["completed"]  # it stopped before the move
    # the recording reads back with the project's reader; the trace ends on a whole line
    series = read_recording(out / "recording.rrd")
    assert len(series["/ballscrew/x/position"][0]) > 100
    trace = (out / "bus.log").read_bytes()
    assert trace.endswith(b"\n")
    assert len(list(can.LogReader(str(out / "bus.log")))) == trace.count(b"\n")


def test_a_folder_of_someone_else_is_refused_and_left_alone(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]
                                                            ) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("my notes")
    assert main(["cnc", "ballscrew", "--in-process", "--out", str(mine)]) == 2
    err = capsys.readouterr().err
    assert "holds files cosim did not write (notes.txt)" in err
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    assert not mine.with_name("mine" + PREVIOUS_SUFFIX).exists()
    # an older .previous holding a file of the user is not replaced either
    out = tmp_path / "out"
    _fake_earlier_run(out)
    previous = out.with_name(out.name + PREVIOUS_SUFFIX)
    _fake_earlier_run(previous)
    (previous / "keep.xlsx").write_bytes(b"user data")
    assert main(["cnc", "ballscrew", "--in-process", "--out", str(out)]) == 2
    assert "keep.xlsx" in capsys.readouterr().err
    assert (previous / "keep.xlsx").read_bytes() == b"user data"
    assert sorted(p.name for p in out.iterdir()) == [
        "frf_mechanics.png", "report.md", "summary.json"]


def test_exit_2_after_the_claim_leaves_nothing_and_puts_the_earlier_run_back(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The FMU refuses J_m < 0 when the machine is built, after the trace started: the run
    exits with 2 and what it wrote (bus.log) is gone."""
    new = tmp_path / "a" / "b"
    assert main(["machine", "ballscrew", "--bus", "virtual:rollback", "--out", str(new),
                 "--set", "plant.J_m=-1e-3"]) == 2
    assert "J_m" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
    out = tmp_path / "out"
    _fake_earlier_run(out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["machine", "ballscrew", "--bus", "virtual:rollback", "--out", str(out),
                 "--set", "plant.J_m=-1e-3"]) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not out.with_name(out.name + PREVIOUS_SUFFIX).exists()
    # a pressbrake target the cnc refuses after the folder was claimed
    assert main(["cnc", "pressbrake", "--in-process", "--out", str(tmp_path / "pb"),
                 "--set", "pressbrake.depth_Y1_m=9"]) == 2
    assert not (tmp_path / "pb").exists()


def test_the_cnc_ending_mid_move_writes_null_with_the_reason_and_names_its_files(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "c"
    assert main(["cnc", "ballscrew", "--in-process", "--duration", "0.3", "--no-progress",
                 "--out", str(out), "--set", "output.bus_log=false",
                 "--set", "output.rerun=false"]) == 0
    stdout = capsys.readouterr().out
    s = _summary(out)  # strict: no NaN
    assert s["status"] == "complete" and s["error"] is None
    assert s["final_position_error_m"] is None
    assert s["final_position_error_note"] == "ended mid-move"
    assert "end error n/a (ended mid-move)" in stdout
    listed = stdout.split(f"results written to {out}/ (", 1)[1].split(")", 1)[0].split(", ")
    assert listed == s["files"] == [p.name + ("/" if p.is_dir() else "") for p in sorted(
        out.iterdir(), key=lambda p: (p.name != "summary.json", p.name))]
    assert "bus.log" not in stdout and "bus.dbc" not in stdout  # no trace, no DBC
    assert "drives/" in listed  # the drive's DCF is written all the same


# ------------------------------------------------------------------------ sweeps


def _sweep_workers(pid: int, n: int, proc: subprocess.Popen[str]) -> list[int]:
    found: list[int] = []

    def enough() -> bool:
        found[:] = [c for c in _children(pid) if "spawn_main" in _cmdline(c)]
        return len(found) >= n

    _wait_for(f"{n} sweep workers", enough, proc)
    return found


def _gone(pids: list[int], timeout_s: float = 10.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive = [p for p in pids if _alive(p)]
        if not alive:
            return []
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_sweep_workers_die_with_a_killed_parent(tmp_path: Path) -> None:
    out = tmp_path / "sw"
    proc = _cosim("sweep", "rackpinion", "--param", "Kp=0.5,1", "--jobs", "2", "--no-lft",
                  "--out", str(out))
    workers: list[int] = []
    try:
        workers = _sweep_workers(proc.pid, 2, proc)
        assert all(_alive(w) for w in workers)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        assert _gone(workers) == []
    finally:
        for w in workers:  # the test's own grandchildren, by PID, if they outlived it
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
        _finish(proc, 10)
    s = _summary(out)  # SIGKILL cannot be handled: the summary says what was true
    assert s["status"] == "running" and s["pid"] == proc.pid and s["command"] == "sweep"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_an_interrupted_sweep_leaves_no_table_beside_its_points(tmp_path: Path) -> None:
    out = tmp_path / "sw"
    out.mkdir()
    (out / "summary.json").write_text('{"command": "sweep"}')
    (out / "table.csv").write_text("Kp,f_Hz\n9,99\n")
    (out / "points" / "Kp9").mkdir(parents=True)
    (out / "points" / "Kp9" / "summary.json").write_text("{}")
    proc = _cosim("sweep", "rackpinion", "--param", "Kp=0.5,1", "--jobs", "2", "--no-lft",
                  "--out", str(out))
    workers: list[int] = []
    try:
        workers = _sweep_workers(proc.pid, 2, proc)
        proc.send_signal(signal.SIGINT)
        rc, _, err = _finish(proc, 30)
        assert _gone(workers) == []
    finally:
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
    assert rc == 4, err
    assert "Traceback" not in err and "Fork detected" not in err
    assert f"interrupted (SIGINT); partial results kept in {out}/ (status interrupted)" in err
    assert not (out / "table.csv").exists() and not (out / "points" / "Kp9").exists()
    previous = out.with_name(out.name + PREVIOUS_SUFFIX)
    assert (previous / "table.csv").read_text() == "Kp,f_Hz\n9,99\n"
    s = _summary(out)
    assert s["status"] == "interrupted" and s["completed"] == []


# ------------------------------------------------------------------------ full disk


def _mount_tmpfs(where: Path, size: str) -> bool:
    if not hasattr(os, "geteuid") or os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                       capture_output=True, timeout=10, check=False)
    return r.returncode == 0


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
@pytest.mark.parametrize(("rerun", "size"), [(True, "2M"), (False, "700k")],
                         ids=["recording", "trace-only"])
def test_a_full_disk_is_one_clear_error_and_the_files_stay_readable(tmp_path: Path,
                                                                    rerun: bool,
                                                                    size: str) -> None:
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, size):
        pytest.skip("needs root and mount(8) for a small tmpfs (the unit tests below "
                    "simulate ENOSPC instead)")
    try:
        out = disk / "r"
        proc = _cosim("run", "ballscrew", "--out", str(out), "--no-progress",
                      "--set", f"output.rerun={str(rerun).lower()}")
        rc, _, err = _finish(proc, 120)
        assert rc == 4, err
        assert "Traceback" not in err and "re_log_encoding" not in err, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"cosim: error in {out}: no space left"), err
        assert f"partial results kept in {out}/ (status failed)" in lines[0]
        s = _summary(out)
        assert s["status"] == "failed" and "no space left" in s["error"]
        assert s["completed"]  # the bring-up at least
        trace = (out / "bus.log").read_bytes()
        assert trace.endswith(b"\n")
        assert len(list(can.LogReader(str(out / "bus.log")))) == trace.count(b"\n")
        if rerun:  # reads back up to where the disk filled (what rerun had written)
            series = read_recording(out / "recording.rrd")
            assert series and all(len(t) == len(v) > 0 for t, v in series.values())
        assert not (out / ".cosim-reserve").exists()
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True, timeout=10, check=False)
        if os.path.ismount(disk):
            subprocess.run(["umount", "-l", str(disk)], capture_output=True, timeout=10, check=False)


class _FillingFile:
    """The file object of a python-can text writer on a disk that fills after ``room`` bytes."""

    def __init__(self, raw: object, room: int) -> None:
        self.raw, self.room, self.n = raw, room, 0

    def write(self, text: str) -> int:
        take = max(0, min(len(text), self.room - self.n))
        self.raw.write(text[:take])  # type: ignore[attr-defined]
        self.n += take
        if take < len(text):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return take

    def __getattr__(self, name: str) -> object:
        return getattr(self.raw, name)


def test_a_trace_that_hits_enospc_ends_on_a_whole_line_with_one_error(tmp_path: Path) -> None:
    """ENOSPC simulated by a file object (also where no tmpfs can be mounted)."""
    path = tmp_path / "bus.log"
    bus = can.Bus(interface="virtual", channel="enospc", ignore_config=True)
    trace = BusTrace(can.Bus(interface="virtual", channel="enospc", ignore_config=True), path)
    trace.on_start(None)
    logger = trace._logger
    logger.file = _FillingFile(logger.file, room=1000)  # type: ignore[union-attr]
    try:
        for i in range(100):
            bus.send(can.Message(arbitration_id=0x181, data=bytes([i] * 8),
                                 is_extended_id=False))
        with pytest.raises(OutputWriteError, match="no space left on device writing the bus "
                                                   f"trace {path}") as info:
            trace.drain()
        assert info.value.errno == errno.ENOSPC
        trace.on_stop(None, info.value)  # no second error
        trace.drain()
        assert trace.count == 100  # counted on, for the bus load, without the file
    finally:
        trace.close()
        bus.shutdown()
    text = path.read_bytes()
    assert 0 < len(text) <= 1000 and text.endswith(b"\n")
    assert len(list(can.LogReader(str(path)))) == text.count(b"\n")


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_a_cut_recording_is_cut_back_to_its_last_whole_message(tmp_path: Path) -> None:
    path = tmp_path / "recording.rrd"
    rec = RerunRecorder(path)
    t = np.arange(1000, dtype=np.int64) * 1_000_000
    for k in range(5):
        rec.series(f"/m/x/s{k}", t, np.sin(t * 1e-9 + k), unit="m")
        rec.flush()
    rec.close()
    whole = path.read_bytes()
    assert cut_rrd_to_whole_messages(path) == 0  # a closed file is left as it is
    os.truncate(path, len(whole) - 30_000)  # footer and part of the last message gone
    with pytest.raises(Exception, match="decode|exceeds|read"):
        read_recording(path)
    assert cut_rrd_to_whole_messages(path) > 0
    series = read_recording(path)  # without a footer: rerun scans the messages
    assert "/m/x/s0" in series and np.array_equal(series["/m/x/s0"][0], t)


# ------------------------------------------------------------------------ the folder itself


def test_the_run_folder_reserve_lets_the_final_summary_through_a_full_disk(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from cosim import json_out

    folder = RunFolder(tmp_path / "r", "cnc", machine="ballscrew", argv=["cnc"]).open()
    assert (tmp_path / "r" / ".cosim-reserve").stat().st_size > 0
    assert _summary(tmp_path / "r")["status"] == "running"
    real = json_out.atomic_write_text

    def full(path: Path, text: str, **kw: object) -> Path:
        if (tmp_path / "r" / ".cosim-reserve").exists():
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(path, text)

    monkeypatch.setattr(json_out, "atomic_write_text", full)
    folder.step_done("bring-up")  # a full disk is no error here, and keeps the reserve
    assert _summary(tmp_path / "r")["completed"] == []
    err = OutputWriteError("no space left on device writing x", errno.ENOSPC, "x")
    assert folder.close(err) == "failed"
    s = _summary(tmp_path / "r")
    assert s["status"] == "failed" and s["error"] == "no space left on device writing x"
    assert s["completed"] == ["bring-up"] and s["files"] == ["summary.json"]
    assert folder.summary_error is None
