"""Every JSON file the tool writes is strict JSON (no NaN, no Infinity), written atomically by
one helper (:mod:`cosim.json_out`): each cheap kind of output is produced here and every
``*.json`` in it parsed with a parser that rejects NaN and ±Infinity."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.json_out import dumps, loads_strict, to_json_value, write_json

SHORT_RUN = ["--set", "experiments.mechanics.duration_s=0.5",
             "--set", "experiments.velocity_loop.duration_s=0.5"]
SHORT_SHAKER = ["--set", "experiments.shaker.duration_s=2", "--set", "experiments.shaker.repeats=1",
                "--set", "experiments.shaker.settle_s=0.2"]


def _reject(name: str) -> object:
    raise AssertionError(f"{name} in JSON output")


def _strict_files(folder: Path) -> list[Path]:
    """Every ``*.json`` below ``folder``, each parsed strictly (a NaN fails the test)."""
    files = sorted(folder.rglob("*.json"))
    for path in files:
        text = path.read_text(encoding="utf-8")
        assert "NaN" not in text and "Infinity" not in text, path
        json.loads(text, parse_constant=_reject)
    assert not list(folder.rglob(".*.tmp")), "a temporary file of an atomic write was left"
    return files


def test_the_helper_writes_nan_and_infinity_as_null_and_refuses_them_raw(tmp_path: Path) -> None:
    value = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": np.float64("nan"),
             "d": np.arange(3), "e": np.int64(7), "f": np.bool_(True), 3: (np.float32(2.5),),
             "g": Path("x/y")}
    assert to_json_value(value) == {"a": None, "b": [None, None, 1.5], "c": None,
                                    "d": [0, 1, 2], "e": 7, "f": True, "3": [2.5], "g": "x/y"}
    path = write_json(tmp_path / "v.json", value)
    assert loads_strict(path.read_text()) == to_json_value(value)
    assert [p.name for p in tmp_path.iterdir()] == ["v.json"]  # no temporary file left
    with pytest.raises(ValueError, match="NaN"):
        loads_strict('{"x": NaN}')
    with pytest.raises(ValueError, match="Infinity"):
        loads_strict("[-Infinity]")
    with pytest.raises(TypeError, match="object"):
        dumps({"x": object()})
    # a failed write leaves the previous file whole
    with pytest.raises(TypeError):
        write_json(path, {"x": object()})
    assert loads_strict(path.read_text())["e"] == 7


def test_every_json_of_cnc_replay_run_sweep_and_machine_is_strict(tmp_path: Path) -> None:
    found: list[str] = []
    # cosim cnc (in-process, one move) and a --duration run that ends mid-move
    cnc = tmp_path / "cnc"
    assert main(["cnc", "ballscrew", "--in-process", "--moves", "1", "--no-progress",
                 "--out", str(cnc), "--set", "experiments.move.dwell_s=0.05"]) == 0
    mid = tmp_path / "mid"
    assert main(["cnc", "ballscrew", "--in-process", "--duration", "0.2", "--no-progress",
                 "--out", str(mid), "--set", "output.rerun=false"]) == 0
    assert loads_strict((mid / "summary.json").read_text())["final_position_error_m"] is None
    # cosim replay of that trace: replay.json
    rp = tmp_path / "rp"
    assert main(["replay", "--to", "machine", "ballscrew", str(cnc / "bus.log"),
                 "--out", str(rp)]) in (0, 1)
    # cosim run (short experiments, with the report)
    run = tmp_path / "run"
    assert main(["run", "ballscrew", "--out", str(run), "--no-progress", *SHORT_RUN]) in (0, 1)
    # cosim sweep: two points on two spawned workers, with the per-point summaries
    sweep = tmp_path / "sweep"
    assert main(["sweep", "rackpinion", "--param", "Kp=0.5,1", "--jobs", "2", "--no-lft",
                 "--out", str(sweep), *SHORT_SHAKER]) == 0
    # cosim machine, served until SIGTERM
    machine = tmp_path / "machine"
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "machine", "ballscrew", "--bus",
                             "virtual:strict-json", "--out", str(machine)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()  # type: ignore[union-attr]
        assert "serving ballscrew" in line, line
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, proc.stderr.read()  # type: ignore[union-attr]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    for folder in (cnc, mid, rp, run, sweep, machine):
        found += [str(p.relative_to(tmp_path)) for p in _strict_files(folder)]
    assert found == ["cnc/summary.json", "mid/summary.json", "rp/replay.json",
                     "run/summary.json", "sweep/points/Kp0.5/summary.json",
                     "sweep/points/Kp1/summary.json", "sweep/summary.json",
                     "machine/summary.json"]
    for name in ("cnc", "mid", "run", "sweep", "machine"):
        s = loads_strict((tmp_path / name / "summary.json").read_text())
        assert s["status"] == "complete", (name, s.get("error"))
        assert s["files"] == sorted((p.name + ("/" if p.is_dir() else "")
                                     for p in (tmp_path / name).iterdir()
                                     if not p.name.startswith(".")),
                                    key=lambda n: (n != "summary.json", n))
    sw = loads_strict((sweep / "summary.json").read_text())
    assert sw["points"] == 2 and sorted(sw["completed"]) == ["point Kp0.5", "point Kp1"]
    assert (sweep / "table.csv").exists()
