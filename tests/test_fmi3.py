"""FMI 3.0 co-simulation FMUs, built beside the FMI 2.0 ones from the same sources and table.

Every plant's FMI 3.0 FMU validates, rebuilds from its ``sources/``, and run through fmpy's
FMI 3.0 path gives bit-identical outputs to its FMI 2.0 twin for the same inputs; the FMI 2.0
build does not depend on any FMI 3.0 file.
"""

from __future__ import annotations

import ctypes
import math
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.model_description import ModelDescription
from fmpy.validation import validate_fmu

import fmus.build
from cosim.cli import EXIT_OK, main
from fmus.build import (
    CFLAGS,
    FMUS_DIR,
    available_plants,
    build_fmu,
    cache_dir,
    content_hash,
    ensure_fmu,
    find_compiler,
    guid_for,
)
from fmus.errors import FmuBuildError, FmuMismatchError, FmusError
from fmus.model_description3 import TIME_NAME, TIME_VR

PLANTS = ("ballscrew", "pressbrake", "rackpinion", "xy_table")
TICK_S = 125e-6
TYPE_2_TO_3 = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def test_all_plants_are_covered() -> None:
    assert set(available_plants()) == set(PLANTS)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], Path]:
    """Fresh FMI 2.0 and 3.0 builds of every plant in one folder (not the shared cache)."""
    out = tmp_path_factory.mktemp("fmus")
    return {(p, v): build_fmu(p, out, fmi_version=v) for p in PLANTS for v in (2, 3)}


# ----------------------------------------------------------------- validation, packaging


@pytest.mark.parametrize("plant", PLANTS)
def test_fmi3_fmu_validates(plant: str, built: dict[tuple[str, int], Path]) -> None:
    fmu = built[plant, 3]
    assert fmu.name == f"{plant}-fmi3.fmu"
    assert validate_fmu(str(fmu)) == []
    cli = subprocess.run(
        [sys.executable, "-m", "fmpy", "validate", str(fmu)],
        capture_output=True, text=True, check=False, timeout=60,
    )  # fmt: skip
    assert cli.returncode == 0, cli.stdout + cli.stderr  # exit code = number of problems
    assert "No problems found." in cli.stdout


@pytest.mark.parametrize("plant", PLANTS)
def test_model_descriptions_agree(plant: str, built: dict[tuple[str, int], Path]) -> None:
    """Same variables (names, order, value references, units, causality, variability,
    start, range); FMI 3.0 adds only the independent variable ``time``."""
    md2 = read_model_description(str(built[plant, 2]))
    md3 = read_model_description(str(built[plant, 3]))
    assert (md2.fmiVersion, md3.fmiVersion) == ("2.0", "3.0")
    assert md2.guid == guid_for(content_hash(plant, fmi_version=2))
    assert md3.guid == guid_for(content_hash(plant, fmi_version=3))  # the instantiationToken
    assert md2.guid != md3.guid
    time, *vars3 = md3.modelVariables
    assert (time.name, time.valueReference, time.causality, time.type, time.unit) == (
        TIME_NAME, TIME_VR, "independent", "Float64", "s",
    )  # fmt: skip
    vars2 = md2.modelVariables
    assert [v.name for v in vars3] == [v.name for v in vars2]
    for v2, v3 in zip(vars2, vars3, strict=True):
        assert v3.type == TYPE_2_TO_3[v2.type], v2.name
        for attr in ("valueReference", "unit", "causality", "variability", "start", "min", "max"):
            assert getattr(v3, attr) == getattr(v2, attr), (v2.name, attr)
    outs2 = [u.variable.name for u in md2.outputs]
    assert [u.variable.name for u in md3.outputs] == outs2
    assert [u.variable.name for u in md3.initialUnknowns] == outs2
    assert md3.defaultExperiment.stepSize == md2.defaultExperiment.stepSize
    assert {u.name for u in md3.unitDefinitions} == {u.name for u in md2.unitDefinitions} | {"s"}
    assert md3.coSimulation.modelIdentifier == md2.coSimulation.modelIdentifier == plant


def test_archives_hold_only_their_own_version(built: dict[tuple[str, int], Path]) -> None:
    """Both FMUs carry the same model sources byte for byte, each with its own glue."""
    with zipfile.ZipFile(built["ballscrew", 2]) as zf:
        files2 = {n: zf.read(n) for n in zf.namelist()}
    with zipfile.ZipFile(built["ballscrew", 3]) as zf:
        files3 = {n: zf.read(n) for n in zf.namelist()}
    assert "binaries/linux64/ballscrew.so" in files2
    assert not any("fmi3" in n or n.endswith("buildDescription.xml") for n in files2)
    assert "binaries/x86_64-linux/ballscrew.so" in files3
    assert not any(n.startswith("binaries/linux64/") for n in files3)
    assert "sources/fmi2_glue.c" not in files3
    assert {"sources/fmi3_glue.c", "sources/fmi3Functions.h", "sources/model.h"} <= set(files3)
    guid2 = read_model_description(str(built["ballscrew", 2])).guid
    guid3 = read_model_description(str(built["ballscrew", 3])).guid
    shared = [n for n in files2 if n.startswith("sources/") and n != "sources/fmi2_glue.c"]
    assert "sources/model.c" in shared and "sources/model_variables.h" in shared
    for name in shared:  # the generated header differs in the GUID only
        assert files3[name] == files2[name].replace(guid2.encode(), guid3.encode()), name
    build_xml = ET.fromstring(files3["sources/buildDescription.xml"])
    listed = [f.get("name") for f in build_xml.iter("SourceFile")]
    assert listed == [
        "cs_core.c",
        "drive_firmware.c",
        "fmi3_glue.c",
        "model.c",
        "model_variables.c",
    ]


def test_fmi3_binary_rebuilds_from_its_sources(
    built: dict[tuple[str, int], Path], tmp_path: Path
) -> None:
    """Another tool can rebuild the FMI 3.0 binary from sources/ and buildDescription.xml."""
    md = read_model_description(str(built["rackpinion", 3]))
    (file_set,) = md.buildConfigurations[0].sourceFileSets
    with zipfile.ZipFile(built["rackpinion", 3]) as zf:
        zf.extractall(tmp_path)
    src = tmp_path / "sources"
    out = tmp_path / "rebuilt.so"
    result = subprocess.run(
        [*find_compiler(), *CFLAGS, "-I", str(src), *[str(src / f) for f in file_set.sourceFiles],
         "-o", str(out), "-lm"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    nm = subprocess.run(["nm", "-D", "--defined-only", str(out)], capture_output=True, text=True,
                        check=True).stdout  # fmt: skip
    for fn in ("fmi3InstantiateCoSimulation", "fmi3DoStep", "fmi3GetFloat64", "fmi3SetBoolean"):
        assert re.search(rf"\bT {fn}\b", nm), fn
    assert not re.search(r"\bfmi2\w+", nm)  # no FMI 2.0 entry points in an FMI 3.0 binary


# ----------------------------------------------------------------- bit-identical stepping


@dataclass
class Scenario:
    """Parameters set before initialization, and the inputs of every doStep (by name)."""

    parameters: dict[str, Any] = field(default_factory=dict)
    inputs: Callable[[int], dict[str, Any]] = lambda k: {}
    #: outputs that must take more than one value over the run (the comparison is not vacuous)
    moving: tuple[str, ...] = ()


TICKS_PER_STEP = 4
N_STEPS = 2500  # of 4 ticks of 125 us: 1.25 s


def _chirp(k: int, f0: float, f1: float, n: int = N_STEPS * TICKS_PER_STEP) -> float:
    """Linear chirp from f0 to f1 Hz over n ticks, at tick k."""
    t = k * TICK_S
    rate = (f1 - f0) / (n * TICK_S)
    return math.sin(2 * math.pi * (f0 * t + 0.5 * rate * t * t))


def _square(k: int, period: int) -> float:
    return 1.0 if (k // period) % 2 == 0 else -1.0


def _ballscrew(k: int) -> dict[str, Any]:
    tick = k * TICKS_PER_STEP  # open loop: torque chirp, load-force steps
    return {"T_m": 0.4 * _chirp(tick, 2.0, 400.0) + 0.05, "F_load": 80.0 * _square(k, 300)}


def _pressbrake(k: int) -> dict[str, Any]:
    tick = k * TICKS_PER_STEP  # valve chirp and steps; the pump stops for a while
    return {
        "u1": 0.15 * _chirp(tick, 1.0, 60.0) + 0.05,
        "u2": 0.1 * _square(k, 250),
        "pump_enable": not 600 <= k < 900,
        "F_ext1": 2000.0 * (k >= 1000),
        "F_ext2": 1500.0 * (k >= 1100),
    }


def _rackpinion(k: int) -> dict[str, Any]:
    tick = k * TICKS_PER_STEP  # both motors open loop against each other, shaker samples
    values: dict[str, Any] = {
        "T_m1": 2.0 * _chirp(tick, 2.0, 300.0) + 3.0,
        "T_m2": -2.5 + 1.5 * _square(k, 200),
        "F_tool": 50.0 * _square(k, 350),
    }
    for j in range(16):
        values[f"F_exc_{j + 1}"] = 20.0 * _chirp(tick + j, 50.0, 1500.0) if j < 4 else 0.0
    return values


def _xy_table(k: int) -> dict[str, Any]:
    tick = k * TICKS_PER_STEP  # X in CSV with torque excitation and a low limit, Y open loop
    values: dict[str, Any] = {
        "fwx_mode": 9 if k >= 20 else 0,
        "fwx_velocity_target": 0.03 * _square(k, 250),
        "fwx_exc_point": 1,
        "T_m_y": 0.3 * _chirp(tick, 5.0, 500.0),
        "F_load_y": 40.0 * _square(k, 400),
    }
    for j in range(16):
        values[f"fwx_exc_{j + 1}"] = 0.2 * _chirp(tick + j, 20.0, 800.0) if j < 4 else 0.0
    return values


SCENARIOS: dict[str, Scenario] = {
    "ballscrew": Scenario(
        parameters={"stiffness_model": 1, "bearing_right_preloaded": False, "T_c_m": 0.02},
        inputs=_ballscrew,
        moving=("theta_m", "x_scale", "k_eff", "tr_a_table_4"),
    ),
    "pressbrake": Scenario(inputs=_pressbrake, moving=("y1", "pA2", "p_supply", "y1_enc")),
    "rackpinion": Scenario(
        inputs=_rackpinion, moving=("x_carriage", "F_mesh2", "a_tool", "tr_F_tool_3")
    ),
    "xy_table": Scenario(
        parameters={"fwx_enable": True, "fwx_torque_limit": 1.5},
        inputs=_xy_table,
        moving=("fwx_torque_limited", "v_table_x", "torque_x", "x_table_y"),
    ),
}


#: getter and setter of each variable type, FMI 2.0 and 3.0
_ACCESS: dict[str, tuple[str, str]] = {
    "Real": ("getReal", "setReal"),
    "Integer": ("getInteger", "setInteger"),
    "Float64": ("getFloat64", "setFloat64"),
    "Int32": ("getInt32", "setInt32"),
    "Boolean": ("getBoolean", "setBoolean"),
}


class _Runner:
    """One instance of an FMU, FMI 2.0 or 3.0, set and read by variable name."""

    def __init__(self, path: Path, unzip: Path) -> None:
        md = read_model_description(str(path))
        self.md: ModelDescription = md
        self.v3 = md.fmiVersion == "3.0"
        self.vars = {v.name: v for v in md.modelVariables}
        cls = FMU3Slave if self.v3 else FMU2Slave
        self.fmu = cls(
            guid=md.guid, unzipDirectory=str(extract(str(path), str(unzip))),
            modelIdentifier=md.coSimulation.modelIdentifier, instanceName="twin",
        )  # fmt: skip
        self.fmu.instantiate()
        outputs = [v for v in md.modelVariables if v.causality == "output"]
        self.outputs: dict[str, list[Any]] = {}
        for v in outputs:
            self.outputs.setdefault(v.type, []).append(v)

    def _type(self, name: str) -> str:
        return str(self.vars[name].type)

    def set(self, values: dict[str, Any]) -> None:
        by_type: dict[str, tuple[list[int], list[Any]]] = {}
        for name, value in values.items():
            vrs, vals = by_type.setdefault(self._type(name), ([], []))
            vrs.append(self.vars[name].valueReference)
            vals.append(value)
        for typ, (vrs, vals) in by_type.items():
            getattr(self.fmu, _ACCESS[typ][1])(vrs, vals)

    def get(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for typ, variables in self.outputs.items():
            values = getattr(self.fmu, _ACCESS[typ][0])([v.valueReference for v in variables])
            out.update(zip((v.name for v in variables), values, strict=True))
        return out

    def time(self) -> float:
        assert self.v3
        (t,) = self.fmu.getFloat64([TIME_VR])
        return float(t)

    def initialize(self, parameters: dict[str, Any], first_inputs: dict[str, Any]) -> None:
        if self.v3:
            self.set(parameters)
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.set(parameters)
            self.fmu.enterInitializationMode()
        self.set(first_inputs)
        self.fmu.exitInitializationMode()

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def _run(path: Path, unzip: Path, scenario: Scenario) -> dict[str, np.ndarray]:
    runner = _Runner(path, unzip)
    missing = (set(scenario.parameters) | set(scenario.inputs(0))) - set(runner.vars)
    assert not missing, f"scenario names unknown variables {missing}"
    runner.initialize(scenario.parameters, scenario.inputs(0))
    h = TICKS_PER_STEP * TICK_S
    rows = [runner.get()]
    times = [runner.time() if runner.v3 else 0.0]
    for k in range(N_STEPS):
        runner.set(scenario.inputs(k))
        if runner.v3:
            event, terminate, early, last = runner.fmu.doStep(k * h, h)
            assert (event, terminate, early) == (False, False, False)
            assert last == runner.time()
            times.append(last)
        else:
            runner.fmu.doStep(k * h, h)
        rows.append(runner.get())
    runner.close()
    result = {name: np.array([r[name] for r in rows]) for name in rows[0]}
    if runner.v3:
        result[TIME_NAME] = np.array(times)
    return result


@pytest.mark.parametrize("plant", PLANTS)
def test_fmi3_steps_bit_identical_to_fmi2(
    plant: str, built: dict[tuple[str, int], Path], tmp_path: Path
) -> None:
    scenario = SCENARIOS[plant]
    out2 = _run(built[plant, 2], tmp_path / "fmi2", scenario)
    out3 = _run(built[plant, 3], tmp_path / "fmi3", scenario)
    time = out3.pop(TIME_NAME)
    # time runs on the integer tick clock: exactly k whole steps
    h_ns = TICKS_PER_STEP * round(TICK_S * 1e9)
    assert np.array_equal(time, np.arange(N_STEPS + 1) * h_ns / 1e9)
    assert list(out3) == list(out2)  # every output, same order
    differing = [n for n in out2 if not np.array_equal(out2[n], out3[n])]
    assert differing == [], f"{len(differing)} outputs differ, e.g. {differing[:5]}"
    for name in scenario.moving:
        assert len(np.unique(out2[name])) > 1, f"{name} never moved: the inputs are too weak"
    finite = [n for n, a in out2.items() if a.dtype.kind == "f" and not np.isfinite(a).all()]
    assert finite == []


@pytest.mark.parametrize("plant", PLANTS)
def test_fmpy_simulate_fmu_fmi3_equals_fmi2(plant: str, built: dict[tuple[str, int], Path]) -> None:
    """fmpy's own driver (simulate_fmu) through its FMI 2.0 and FMI 3.0 paths."""
    n = 2000
    t = np.arange(n + 1) * TICK_S
    scenario = SCENARIOS[plant]
    real_inputs = [
        name for name, value in scenario.inputs(0).items()
        if isinstance(value, float) and not name.startswith(("fwx_", "F_exc_"))
    ]  # fmt: skip
    dtype = [("time", np.float64)] + [(name, np.float64) for name in real_inputs]
    signals = np.zeros(n + 1, dtype=dtype)
    signals["time"] = t
    for k in range(n + 1):
        for name, value in scenario.inputs(k).items():
            if name in real_inputs:
                signals[name][k] = value
    results = [
        simulate_fmu(
            str(built[plant, v]), start_time=0.0, stop_time=n * TICK_S, output_interval=TICK_S,
            input=signals,
        )
        for v in (2, 3)
    ]  # fmt: skip
    r2, r3 = results
    assert r2.dtype.names == r3.dtype.names and len(r2.dtype.names) > 1
    assert len(r2) == n + 1
    differing = [name for name in r2.dtype.names if not np.array_equal(r2[name], r3[name])]
    assert differing == []
    moved = [name for name in r2.dtype.names if name != "time" and len(np.unique(r2[name])) > 1]
    assert len(moved) >= 5  # the inputs drove the plant


# ----------------------------------------------------------------- the FMI 3.0 glue itself


def test_fmi3_glue_types_time_and_misuse(
    built: dict[tuple[str, int], Path], tmp_path: Path
) -> None:
    """Boolean and Int32 values round-trip; time is read-only; misuse is logged and refused."""
    path = built["ballscrew", 3]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages: list[tuple[int, str]] = []

    def log(env: Any, status: int, category: bytes, message: bytes) -> None:
        messages.append((status, message.decode()))

    fmu = FMU3Slave(
        guid=md.guid, unzipDirectory=str(extract(str(path), str(tmp_path / "u"))),
        modelIdentifier="ballscrew", instanceName="glue",
    )  # fmt: skip
    fmu.instantiate(logMessage=log)
    assert fmu.getVersion() == "3.0"
    fmu.setBoolean([vr["bearing_right_preloaded"]], [False])
    fmu.setInt32([vr["stiffness_model"]], [1])
    fmu.enterInitializationMode(startTime=0.5)
    assert fmu.getBoolean([vr["bearing_right_preloaded"]]) == [False]
    assert fmu.getInt32([vr["stiffness_model"]]) == [1]
    assert fmu.getFloat64([TIME_VR]) == [0.5]
    fmu.exitInitializationMode()
    fmu.doStep(0.5, 10 * TICK_S)
    assert fmu.getFloat64([TIME_VR, vr["tick"]]) == [0.5 + 10 * TICK_S, TICK_S]
    assert messages == []

    refusals = [
        (lambda: fmu.setFloat64([TIME_VR], [1.0]), "time (vr 0) is the independent variable"),
        (lambda: fmu.getInt32([vr["J_m"]]), "J_m (vr 1) is Float64, not Int32"),
        (lambda: fmu.fmi3GetFloat64(fmu.component, (ctypes.c_uint32 * 1)(vr["J_m"]), 1,
                                    (ctypes.c_double * 2)(), 2), "nValues = 2"),
        (lambda: fmu.setFloat64([vr["J_m"]], [1e-3]), "J_m is a fixed parameter"),
        (lambda: fmu.getFloat32([vr["J_m"]]), "J_m (vr 1) is Float64, not Float32"),
        (lambda: fmu.getFMUState(), "fmi3GetFMUState is not supported"),
    ]  # fmt: skip
    for call, expected in refusals:
        fmu.reset()  # back to Instantiated, then into Step Mode again
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        messages.clear()
        with pytest.raises(Exception, match="failed with status 3"):  # fmi3Error
            call()
        assert messages and expected in messages[-1][1], (expected, messages)
        assert messages[-1][0] == 3
    fmu.freeInstance()

    other = FMU3Slave(
        guid="{00000000-0000-4000-8000-000000000000}", unzipDirectory=str(tmp_path / "u"),
        modelIdentifier="ballscrew", instanceName="foreign",
    )  # fmt: skip
    messages.clear()
    with pytest.raises(Exception, match="Failed to instantiate"):
        other.instantiate(logMessage=log)
    assert "instantiationToken" in messages[-1][1] and md.guid in messages[-1][1]


# ----------------------------------------------------------------- the build: hashes, caches


def _copy_fmus(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the fmus/ folder that the build reads instead of the real one."""
    root = tmp_path / "fmus"
    shutil.copytree(FMUS_DIR, root, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(fmus.build, "FMUS_DIR", root)
    monkeypatch.setattr(fmus.build, "COMMON_DIR", root / "common")
    return root


def _hashes() -> tuple[str, str]:
    return content_hash("ballscrew", fmi_version=2), content_hash("ballscrew", fmi_version=3)


@pytest.mark.parametrize(
    ("edited", "changes_2", "changes_3"),
    [
        ("common/fmi3_glue.c", False, True),
        ("model_description3.py", False, True),
        ("common/fmi2_glue.c", True, False),
        ("model_description.py", True, True),  # shared value formatting
        ("common/model.h", True, True),
        ("ballscrew/model.c", True, True),
    ],
)
def test_each_version_hashes_exactly_its_inputs(
    edited: str, changes_2: bool, changes_3: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The FMI 2.0 hash (and GUID) never depends on an FMI 3.0-only file, and vice versa."""
    root = _copy_fmus(tmp_path, monkeypatch)
    before = _hashes()
    assert before == (content_hash("ballscrew"), content_hash("ballscrew", fmi_version=3))
    path = root / edited
    path.write_bytes(path.read_bytes() + b"\n/* edited */\n")
    after = _hashes()
    assert (after[0] != before[0], after[1] != before[1]) == (changes_2, changes_3)


def test_fmi2_hash_is_the_real_tree_hash(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The copy is faithful: the copied tree hashes like the package (the test above is
    about the real build)."""
    real = _hashes()
    _copy_fmus(tmp_path, monkeypatch)
    assert _hashes() == real


@pytest.fixture
def user_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The per-user cache redirected into tmp_path (never the real home); env override unset."""
    root = tmp_path / "user-cache"
    monkeypatch.setattr(fmus.build.platformdirs, "user_cache_dir", lambda app: str(root / app))
    monkeypatch.delenv("COSIM_FMU_DIR", raising=False)
    return root


def test_ensure_fmu_fmi3_in_the_cache_beside_fmi2(user_cache: Path) -> None:
    digest = content_hash("ballscrew", fmi_version=3)
    fmu = ensure_fmu("ballscrew", fmi_version=3)
    folder = user_cache / "feeddrive-cosim" / "fmus" / f"ballscrew-fmi3-{digest[:16]}"
    assert fmu == folder / "ballscrew-fmi3.fmu" == cache_dir("ballscrew", fmi_version=3) / fmu.name
    assert read_model_description(str(fmu)).guid == guid_for(digest)
    stamp = fmu.stat().st_mtime_ns
    assert ensure_fmu("ballscrew", fmi_version=3) == fmu
    assert fmu.stat().st_mtime_ns == stamp  # up to date: not rebuilt
    assert cache_dir("ballscrew") != folder  # the FMI 2.0 folder is another one


def test_env_folder_holds_both_versions_and_refuses_a_swap(
    built: dict[tuple[str, int], Path], tmp_path: Path, user_cache: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    mine = tmp_path / "mine"
    mine.mkdir()
    shutil.copy2(built["ballscrew", 2], mine / "ballscrew.fmu")
    shutil.copy2(built["ballscrew", 3], mine / "ballscrew-fmi3.fmu")
    monkeypatch.setenv("COSIM_FMU_DIR", str(mine))
    assert ensure_fmu("ballscrew") == mine / "ballscrew.fmu"
    assert ensure_fmu("ballscrew", fmi_version=3) == mine / "ballscrew-fmi3.fmu"
    assert not user_cache.exists()
    # an FMI 2.0 FMU under the FMI 3.0 name is refused and left as it is
    shutil.copy2(built["ballscrew", 2], mine / "ballscrew-fmi3.fmu")
    before = (mine / "ballscrew-fmi3.fmu").read_bytes()
    with pytest.raises(FmuMismatchError, match="fmiVersion '2.0', expected '3.0'"):
        ensure_fmu("ballscrew", fmi_version=3)
    assert (mine / "ballscrew-fmi3.fmu").read_bytes() == before


@pytest.mark.parametrize("version", [1, 4, True, "3"])
def test_unsupported_fmi_version(version: Any, tmp_path: Path) -> None:
    with pytest.raises(FmuBuildError, match="fmi_version") as info:
        build_fmu("ballscrew", tmp_path, fmi_version=version)
    assert isinstance(info.value, FmusError)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ('name = "c", vr = 4,', 'name = "time", vr = 4,'),
        ('name = "J_m", vr = 1,', 'name = "J_m", vr = 0,'),
    ],
)
def test_table_clashing_with_time_is_refused_for_fmi3(old: str, new: str, tmp_path: Path) -> None:
    plants = tmp_path / "plants"
    shutil.copytree(FMUS_DIR / "ballscrew", plants / "ballscrew")
    toml = plants / "ballscrew" / "variables.toml"
    text = toml.read_text()
    assert old in text
    toml.write_text(text.replace(old, new))
    with pytest.raises(FmuBuildError, match="clashes with the FMI 3.0 independent variable"):
        build_fmu("ballscrew", tmp_path / "out", plants_dir=plants, fmi_version=3)
    assert not (tmp_path / "out" / "ballscrew-fmi3.fmu").exists()


def test_cli_build_fmus_fmi_version(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["build-fmus", "--fmi-version", "3", "--out", str(out), "ballscrew"]) == EXIT_OK
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / "ballscrew-fmi3.fmu")]
    assert read_model_description(printed[0]).fmiVersion == "3.0"
    with pytest.raises(SystemExit):
        main(["build-fmus", "--fmi-version", "4", "--out", str(out)])
    assert sorted(p.name for p in out.iterdir()) == ["ballscrew-fmi3.fmu"]
