"""The compiled hot path (drivers.compiled): the same results as the Python source, bit for
bit, and never a stale build.

The parity test builds the modules with mypyc into a temporary folder unless a build of
these sources is already in ``$FEEDDRIVE_COMPILED_DIR`` or the per-user cache (``.ci/run``
builds one), then runs one short closed-loop session twice in fresh interpreters, compiled
and from source, and compares every recorded signal and every frame on the bus.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from drivers import compiled

ROOT = Path(__file__).resolve().parents[1]

#: One closed-loop session: CSV velocity sine, then a NaN target (the quick stop), printed
#: as JSON: which implementation ran, the signals' SHA-256, the frames' SHA-256.
SESSION = r"""
import hashlib, json, math, sys, tempfile
from pathlib import Path
import numpy as np
from drivers import compiled
from cosim.commissioning.session import CommissioningSession
from cosim.errors import CommissioningError
from cosim.scenario import load_scenario
from drivers.cia402 import OperationMode

out = Path(tempfile.mkdtemp())
sc = load_scenario("ballscrew", ["output.rerun=false", "output.report=false"])
s = CommissioningSession(sc, out, entity="/ballscrew/x", blueprint_images=[],
                         total_sim_s=2.0, progress=False)
def program(t_ns, actual):
    t = t_ns * 1e-9
    return math.nan if t > 1.2 else 0.02 * math.sin(2 * math.pi * 5.0 * t)
with s:
    s.configure(OperationMode.CSV)
    s.enable()
    try:
        s.run(1500, program)
    except CommissioningError as err:
        stopped = str(err)
    s.stop()
h = hashlib.sha256(np.ascontiguousarray(s.signals.t_ns).tobytes())
for name, values in sorted(s.signals.as_dict().items()):
    h.update(name.encode()); h.update(np.ascontiguousarray(values).tobytes())
frames = (out / sc.output.trace).read_bytes()
print(json.dumps({"active": compiled.active()[0], "signals": h.hexdigest(),
                  "frames": hashlib.sha256(frames).hexdigest(), "n_frames": frames.count(b"\n"),
                  "stopped": stopped}))
"""


def _run(env: dict[str, str]) -> dict:
    proc = subprocess.run([sys.executable, "-c", SESSION], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _tools_missing() -> str | None:
    try:
        import mypyc  # noqa: F401
    except ImportError:
        return "mypyc (mypy) is not installed"
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").is_file():
        return "the Python headers (python3-dev) are missing"
    return None


@pytest.fixture(scope="module")
def build_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of builds that holds one of these sources."""
    existing = compiled.build_dir()
    if (existing / compiled.MANIFEST).is_file():
        return existing.parent
    why = _tools_missing()
    if why is not None:
        pytest.skip(f"cannot build the compiled modules here: {why}")
    folder = tmp_path_factory.mktemp("compiled")
    env = {**os.environ, compiled.DIR_ENV: str(folder)}
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "build-compiled"], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=900, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"{len(compiled.MODULES)} modules compiled" in proc.stdout
    return folder


@pytest.mark.slow
def test_compiled_and_python_runs_are_bit_identical(build_folder: Path) -> None:
    env = {**os.environ, compiled.DIR_ENV: str(build_folder)}
    fast = _run({**env, compiled.ENV: "1"})
    slow = _run({**env, compiled.ENV: "0"})
    assert (fast["active"], slow["active"]) == ("compiled", "python")
    assert fast["signals"] == slow["signals"]
    assert fast["frames"] == slow["frames"] and fast["n_frames"] > 4000  # 4 frames a cycle
    assert fast["stopped"] == slow["stopped"] and "nan" in fast["stopped"]


def test_a_change_to_a_compiled_source_changes_the_key(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    for folder in compiled.KEY_FOLDERS:
        (tmp_path / folder).mkdir(parents=True, exist_ok=True)
        for py in (ROOT / folder).glob("*.py"):
            shutil.copy(py, tmp_path / folder / py.name)
    monkeypatch.setattr(compiled, "ROOT", tmp_path)
    before = compiled.source_key()
    assert compiled.source_key() == before  # a pure function of the files
    pdo = tmp_path / "drivers" / "pdo_engine.py"
    pdo.write_text(pdo.read_text() + "\n# a comment is a change too\n")
    assert compiled.source_key() != before
    # a module outside the key folders (the analysis) does not invalidate the build
    (tmp_path / "cosim" / "analysis").mkdir()
    changed = compiled.source_key()
    (tmp_path / "cosim" / "analysis" / "modal.py").write_text("x = 1\n")
    assert compiled.source_key() == changed


def _fresh(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    code = "from drivers import compiled; print(compiled.active()[0])"
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120, check=False)


def test_without_a_build_the_python_source_runs_and_1_says_why(tmp_path: Path) -> None:
    env = {**os.environ, compiled.DIR_ENV: str(tmp_path)}
    env.pop(compiled.ENV, None)
    assert _fresh(env).stdout.strip() == "python"
    assert _fresh({**env, compiled.ENV: "0"}).stdout.strip() == "python"
    required = _fresh({**env, compiled.ENV: "1"})
    assert required.returncode != 0
    assert "FEEDDRIVE_COMPILED=1 but the compiled modules cannot load: no build of these " \
        f"sources in {tmp_path}" in required.stderr
    assert "cosim build-compiled" in required.stderr
    bad = _fresh({**env, compiled.ENV: "yes"})
    assert bad.returncode != 0 and "FEEDDRIVE_COMPILED='yes'" in bad.stderr


def test_an_incomplete_build_is_not_loaded(tmp_path: Path) -> None:
    env = {**os.environ, compiled.DIR_ENV: str(tmp_path)}
    env.pop(compiled.ENV, None)
    key_dir = tmp_path / _fresh_key(env)
    key_dir.mkdir()
    (key_dir / compiled.MANIFEST).write_text(json.dumps(
        {"files": {"drivers.pdo": "drivers/pdo.so"}}))
    assert _fresh(env).stdout.strip() == "python"
    required = _fresh({**env, compiled.ENV: "1"})
    assert "is incomplete; rebuild with cosim build-compiled" in required.stderr


def _fresh_key(env: dict[str, str]) -> str:
    code = "from drivers import compiled; print(compiled.build_dir().name)"
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120, check=True)
    return proc.stdout.strip()
