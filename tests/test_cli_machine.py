"""``cosim machine``: the virtual machine served as CAN nodes until SIGTERM, closed cleanly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np


def _serve(out: Path, *args: str, seconds: float) -> int:
    """Run ``cosim machine ballscrew --out out *args`` for ``seconds``, then SIGTERM it;
    its exit code."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim.cli", "machine", "ballscrew", *args, "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    try:
        line = proc.stdout.readline()  # type: ignore[union-attr]
        assert "serving ballscrew (CiA 402 nodes 1)" in line, line + proc.stderr.read()  # type: ignore[union-attr]
        time.sleep(seconds)
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 0, proc.stderr.read()  # type: ignore[union-attr]
    return rc


def test_machine_serves_until_sigterm_and_writes_its_trace(tmp_path: Path) -> None:
    out = tmp_path / "m"
    _serve(out, "--bus", "virtual:cli-m", seconds=0.3)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["drives"][0]["state"] == "SWITCH_ON_DISABLED"
    frames = list(can.LogReader(str(out / "bus.log")))
    assert frames and frames[0].arbitration_id == 0x701  # the drive's boot-up frame
    assert frames[0].data == b"\x00"


def test_machine_without_bus_log_writes_no_trace(tmp_path: Path) -> None:
    out = tmp_path / "nolog"
    _serve(out, "--bus", "virtual:cli-nolog", "--set", "output.bus_log=false", seconds=0.3)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] >= 1  # the boot-up frame, counted
    assert not (out / "bus.log").exists()
    assert "bus.log" not in summary["files"]


def test_realtime_machine_with_a_blf_trace_runs_its_own_clock(tmp_path: Path) -> None:
    """--realtime without any controller: the machine's own cycles run (no SYNC) at about
    the wall-clock rate, and --trace picks python-can's BLF writer."""
    out = tmp_path / "rt"
    _serve(out, "--bus", "virtual:cli-rt", "--realtime", "--trace", "machine.blf", seconds=0.6)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["realtime"] is True
    assert summary["local_cycles"] == summary["cycles"] > 100
    assert summary["simulated_time_s"] > 0.1 and "x_table" in summary["plant"]
    frames = list(can.BLFReader(str(out / "machine.blf")))
    # the boot-up only: the heartbeat producer 0x1017 is off until a CNC configures it
    assert [(f.arbitration_id, bytes(f.data)) for f in frames] == [(0x701, b"\x00")]


def test_served_machine_streams_its_signals_decimated(tmp_path: Path) -> None:
    """The plant's ports and the statusword go to signals.arrow as it serves, every
    ``output.signal_decimation``-th cycle; SIGTERM closes the file (complete)."""
    from cosim.signals import read_signals

    out = tmp_path / "sig"
    _serve(out, "--bus", "virtual:cli-sig", "--realtime", "--set", "output.signal_decimation=5",
           seconds=0.8)
    summary = json.loads((out / "summary.json").read_text())
    data = read_signals(out)
    assert data.complete and data.metadata["decimation"] == "5"
    assert {"x_table", "omega_m", "statusword_node1"} <= set(data.signals)
    assert data.units["x_table"] == "m" and data.units["omega_m"] == "rad/s"
    assert data.t_ns.size == summary["cycles"] // 5 > 20
    assert np.all(np.diff(data.t_ns) == 5_000_000)
    assert data.signals["x_table"][-1] == summary["plant"]["x_table"]
