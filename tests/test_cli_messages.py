"""What the command line says: the tool's warnings in one line, ``--set`` errors blamed on
``--set``, and the live view of ``--view`` served on the loopback only.

The CLI runs in its own process (``python -m cosim``), as a user starts it, with no display
(``DISPLAY``/``WAYLAND_DISPLAY`` removed: no viewer window is ever started); every wait is
bounded.
"""

from __future__ import annotations

import json
import os
import queue
import socket
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import pytest
from test_rerun_log import _listeners

from cosim import cli
from cosim.cli_warnings import one_line
from cosim.errors import ScenarioError
from cosim.rerun_log import LiveView, RerunRecorder, live_view
from cosim.rerun_read import read_blueprint_views, read_recording
from cosim.scenario import load_scenario, scenario_path
from drivers.periodic_load import BusLoadWarning

#: The CLI's environment: no display, no user CAN set-up.
ENV = {k: v for k, v in os.environ.items()
       if k not in ("DISPLAY", "WAYLAND_DISPLAY", "CAN_INTERFACE", "CAN_CHANNEL",
                    "CAN_BITRATE", "CAN_CONFIG")}


def _cosim(*args: str, cwd: Path, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, env=ENV, cwd=cwd, timeout=timeout_s, check=False)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ---------------------------------------------------------------------------------------
# Warnings
# ---------------------------------------------------------------------------------------


def test_bus_load_warning_of_a_run_is_one_line_not_python_can_s(tmp_path: Path) -> None:
    # 500 kbit/s: the ballscrew's cycle loads the bus over 80 %, which the load meter (a
    # python-can listener) warns about from inside python-can's listener.py.
    done = _cosim("cnc", "ballscrew", "--in-process", "--moves", "1", "--no-progress",
                  "--set", "bus.bitrate=500000", "--set", "output.rerun=false",
                  "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert any(line.startswith("cosim: warning: bus load ") and "500000 bit/s" in line
               for line in lines), done.stderr
    assert "listener.py" not in done.stderr
    assert "BusLoadWarning" not in done.stderr
    assert "self.on_message_received" not in done.stderr


def test_cycle_warnings_of_busload_are_one_line_each(tmp_path: Path) -> None:
    done = _cosim("busload", "ballscrew", cwd=tmp_path, timeout_s=60.0)
    warned = [line for line in done.stderr.splitlines() if line.startswith("cosim: warning: ")]
    assert any("classic 125 kbit/s" in line for line in warned), done.stderr
    # Nothing but those lines: no "file.py:N: BusCycleWarning:" and no source lines.
    assert warned == done.stderr.splitlines(), done.stderr
    assert ".py:" not in done.stderr


def test_foreign_warnings_keep_python_s_format() -> None:
    shown: list[tuple[Any, ...]] = []

    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
             file: Any = None, line: str | None = None) -> None:
        shown.append((message, category, filename, lineno, file, line))

    class Out:
        text = ""

        def write(self, s: str) -> None:
            self.text += s

        def flush(self) -> None:
            pass

    out = Out()
    display = one_line(show)
    file: Any = out
    display(DeprecationWarning("old"), DeprecationWarning, "numpy/x.py", 3, file, None)
    display(BusLoadWarning("bus load 90 %"), BusLoadWarning, "can/listener.py", 41, file,
            "self.on_message_received(msg)")
    assert [a[1] for a in shown] == [DeprecationWarning]  # handed to Python's own display
    assert out.text == "cosim: warning: bus load 90 %\n"
    with warnings.catch_warnings():  # the display is a showwarning Python accepts
        warnings.simplefilter("always")
        warnings.showwarning = display
        warnings.warn(BusLoadWarning("via warn"), stacklevel=1)
    assert shown[-1][1] is DeprecationWarning


# ---------------------------------------------------------------------------------------
# --set errors
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("item", "key"), [
    ("drive.gains.Kp=-1", "drive.gains.Kp"),
    ('axes.0.eds="no_such.eds"', "axes[0].eds"),
])
def test_bad_set_value_names_set_not_the_machine_file(tmp_path: Path, item: str,
                                                      key: str) -> None:
    done = _cosim("run", "ballscrew", "--set", "bus.bitrate=500000", "--set", item,
                  "--out", str(tmp_path / "out"), cwd=tmp_path, timeout_s=60.0)
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith(f"cosim: error: --set {item}: {key} "), done.stderr
    assert "ballscrew.toml" not in done.stderr
    assert not (tmp_path / "out").exists()  # nothing was simulated


def test_a_bad_sweep_point_names_its_param_not_set(tmp_path: Path) -> None:
    done = _cosim("sweep", "rackpinion", "--param", "Kp=1,-1", "--out", str(tmp_path / "out"),
                  cwd=tmp_path, timeout_s=60.0)
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith("cosim: error: sweep point Kp-1: --param Kp=-1: "
                                  "rackpinion.Kp_Nms_rad = -1.0 "), done.stderr
    assert "--set" not in done.stderr and "rackpinion.toml" not in done.stderr


def test_an_error_of_the_file_itself_still_names_the_file(tmp_path: Path) -> None:
    text = scenario_path("ballscrew").read_text(encoding="utf-8")
    bad = tmp_path / "mine.toml"
    bad.write_text(text.replace("Kp = 700.0", "Kp = -700.0", 1), encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"^mine\.toml: drive\.gains\.Kp = -700"):
        load_scenario(str(bad), ["bus.bitrate=500000"])
    # ... unless --set brings the same error in a value of its own.
    with pytest.raises(ScenarioError, match=r"^--set bus\.bitrate=7: bus\.bitrate = 7 "):
        load_scenario(str(bad), ["drive.gains.Kp=1", "bus.bitrate=7"])


# ---------------------------------------------------------------------------------------
# --view
# ---------------------------------------------------------------------------------------


def _read_until(proc: subprocess.Popen[str], needle: str, timeout_s: float) -> list[str]:
    """stdout lines of ``proc`` up to the first containing ``needle`` (bounded wait; a
    thread reads, since a select on the pipe misses lines already in the reader's buffer)."""
    assert proc.stdout is not None
    stdout = proc.stdout
    lines: queue.Queue[str] = queue.Queue()

    def read() -> None:
        for line in iter(stdout.readline, ""):
            lines.put(line)

    threading.Thread(target=read, daemon=True).start()
    seen: list[str] = []
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        try:
            seen.append(lines.get(timeout=left))
        except queue.Empty:
            break
        if needle in seen[-1]:
            return seen
    raise AssertionError(f"no {needle!r} in stdout within {timeout_s} s: {seen}")


def test_view_serves_the_run_on_loopback_and_still_writes_the_recording(
        tmp_path: Path) -> None:
    port = _free_port()
    out = tmp_path / "out"
    # --realtime: the run lasts its simulated time at least, for the connection below.
    err_file = tmp_path / "stderr.txt"
    with err_file.open("w", encoding="utf-8") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "cosim", "cnc", "ballscrew", "--in-process", "--moves", "2",
             "--realtime", "--no-progress", "--view", "--view-port", str(port),
             "--out", str(out)],
            stdout=subprocess.PIPE, stderr=err, text=True, env=ENV, cwd=tmp_path)
    try:
        uri = f"rerun+http://127.0.0.1:{port}/proxy"
        lines = _read_until(proc, "rerun --connect", timeout_s=60.0)
        assert any(uri in line for line in lines), lines
        assert f"  rerun --connect {uri}\n" in lines
        assert "no display" in "".join(lines)  # no viewer was started
        deadline = time.monotonic() + 10.0
        while True:  # the server comes up in rerun's thread: bounded retries
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                    break
            except OSError as err:
                assert proc.poll() is None, f"the run ended before its server was reached: {err}"
                assert time.monotonic() < deadline, f"nothing listens on 127.0.0.1:{port}"
                time.sleep(0.05)
        assert _listeners(port) == ["0100007F"]  # 127.0.0.1 only, no wildcard address
        proc.wait(timeout=120.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10.0)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode == 0, err_file.read_text(encoding="utf-8")
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "complete"
    series = read_recording(out / "recording.rrd")
    # every recorded signal has every cycle; a limit line is a constant series drawn from
    # the first to the last cycle (two points)
    signals = {e: t for e, (t, _) in series.items() if "/limits/" not in e}
    limits = {e: t for e, (t, _) in series.items() if "/limits/" in e}
    assert signals and all(len(t) == summary["cycles"] for t in signals.values())
    t_all = next(iter(signals.values()))
    assert all(list(t) == [t_all[0], t_all[-1]] for t in limits.values()), limits
    assert read_blueprint_views(out / "recording.rrd")
    assert _listeners(port) == []  # the server ended with the run


def test_live_view_serves_the_first_recorder_of_the_block_only(tmp_path: Path) -> None:
    port = _free_port()
    served: list[str] = []
    with live_view(LiveView(port, on_serve=served.append)) as view:
        with RerunRecorder(tmp_path / "first.rrd") as first:
            assert first.grpc_uri == view.uri == f"rerun+http://127.0.0.1:{port}/proxy"
        with RerunRecorder(tmp_path / "second.rrd") as second:
            assert second.grpc_uri is None  # one server per port: files only after it
    assert served == [view.uri]
    with RerunRecorder(tmp_path / "after.rrd") as after:
        assert after.grpc_uri is None


def test_with_a_display_view_starts_a_viewer_on_loopback(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    # A stand-in for the rerun executable (no window is opened): it notes its arguments.
    args_file = tmp_path / "args.txt"
    fake = tmp_path / "rerun"
    fake.write_text(f"#!/bin/sh\necho \"$@\" > {args_file}\n", encoding="utf-8")
    fake.chmod(0o755)
    monkeypatch.setattr(cli, "_has_display", lambda: True)
    monkeypatch.setattr(cli, "_rerun_executable", lambda: str(fake))
    uri = "rerun+http://127.0.0.1:9876/proxy"
    cli._on_serve(uri)
    deadline = time.monotonic() + 10.0
    while not args_file.is_file() or not args_file.read_text(encoding="utf-8"):
        assert time.monotonic() < deadline, "the viewer was not started"
        time.sleep(0.02)
    assert args_file.read_text(encoding="utf-8").split() == ["--bind", "127.0.0.1",
                                                             "--connect", uri]
    out = capsys.readouterr().out
    assert "live view: started the Rerun viewer" in out and "rerun --connect" not in out


def test_view_port_taken_is_refused_before_the_run(tmp_path: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        done = _cosim("cnc", "ballscrew", "--in-process", "--view", "--view-port", str(port),
                      "--out", str(tmp_path / "out"), cwd=tmp_path, timeout_s=60.0)
    assert done.returncode == 2, done.stderr
    assert f"cosim: error: --view-port {port}: 127.0.0.1:{port} cannot be served" in done.stderr
    assert not (tmp_path / "out").exists()
