"""The FMU build: generation from the variable table, compilation, packaging, rebuilds."""

from __future__ import annotations

import pickle
import re
import shutil
import subprocess
import threading
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

import fmus.build
from cosim.cli import EXIT_BUILD, main
from fmus.build import (
    FMUS_DIR,
    _publish,
    available_plants,
    build_fmu,
    cache_dir,
    content_hash,
    ensure_fmu,
    find_compiler,
    guid_for,
)
from fmus.errors import (
    CompilerNotFoundError,
    FmuBuildError,
    FmuMismatchError,
    FmusError,
    VariableTableError,
)
from fmus.variables import load_table

BALLSCREW = FMUS_DIR / "ballscrew"


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh build of the ballscrew FMU (not the shared cache)."""
    return build_fmu("ballscrew", tmp_path_factory.mktemp("fmu"))


def test_available_plants_lists_ballscrew_not_common() -> None:
    plants = available_plants()
    assert "ballscrew" in plants
    assert "common" not in plants


def test_fmu_validates_with_no_problems(built: Path) -> None:
    assert validate_fmu(str(built)) == []


def test_zip_holds_xml_binary_and_all_sources(built: Path) -> None:
    with zipfile.ZipFile(built) as zf:
        names = set(zf.namelist())
        header = zf.read("sources/model_variables.h").decode()
    expected = {
        "modelDescription.xml",
        "binaries/linux64/ballscrew.so",
        "sources/model.c",
        "sources/model.h",
        "sources/fmi2_glue.c",
        "sources/variable_info.h",
        "sources/drive_firmware.c",
        "sources/drive_firmware.h",
        "sources/model_variables.h",
        "sources/model_variables.c",
        "sources/fmi2Functions.h",
        "sources/fmi2FunctionTypes.h",
        "sources/fmi2TypesPlatform.h",
    }
    assert expected <= names, expected - names
    # the generated header carries the table's value references and the struct
    table = load_table(BALLSCREW / "variables.toml")
    for var in table.variables:
        assert re.search(rf"#define VR_{var.name}\s+{var.vr}\b", header), var.name
    assert "fmi2Real tr_torque[16];" in header
    assert "fmi2Integer stiffness_model;" in header
    assert "fmi2Boolean bearing_right_preloaded;" in header


def test_source_files_listed_and_rebuildable(built: Path, tmp_path: Path) -> None:
    """Another tool can rebuild the binary from sources/ and the <SourceFiles> list."""
    md = read_model_description(str(built))
    listed = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert set(listed) == {
        "model.c",
        "cs_core.c",
        "fmi2_glue.c",
        "drive_firmware.c",
        "model_variables.c",
    }
    with zipfile.ZipFile(built) as zf:
        zf.extractall(tmp_path)
    src = tmp_path / "sources"
    out = tmp_path / "rebuilt.so"
    cc = find_compiler()
    result = subprocess.run(
        [*cc, "-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-I", str(src),
         *[str(src / f) for f in listed], "-o", str(out), "-lm"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    nm = subprocess.run(["nm", "-D", str(out)], capture_output=True, text=True, check=True)
    for fn in ("fmi2Instantiate", "fmi2DoStep", "fmi2GetReal", "fmi2SetBoolean", "fmi2Reset"):
        assert re.search(rf"\bT {fn}\b", nm.stdout), fn


def test_model_structure_and_count_expansion(built: Path) -> None:
    md = read_model_description(str(built))
    by_name = {v.name: v for v in md.modelVariables}
    for k in range(16):
        assert by_name[f"tr_torque_{k + 1}"].valueReference == 300 + k
        assert by_name[f"fw_exc_{k + 1}"].valueReference == 120 + k
    assert "tr_torque_17" not in by_name
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    assert {u.variable.name for u in md.outputs} == outputs
    assert {u.variable.name for u in md.initialUnknowns} == outputs
    assert len(outputs) == 9 + 4 * 16
    # start values and units come from the table
    assert by_name["J_m"].start == "0.00050853"
    assert by_name["k_t"].unit == "N.m/rad"
    assert md.defaultExperiment.stepSize == "0.000125"


def test_guid_is_deterministic_from_content(built: Path, tmp_path: Path) -> None:
    again = build_fmu("ballscrew", tmp_path)
    guid1 = read_model_description(str(built)).guid
    assert read_model_description(str(again)).guid == guid1 == guid_for(content_hash("ballscrew"))
    # a changed table gives another GUID
    plants = tmp_path / "plants"
    shutil.copytree(BALLSCREW, plants / "ballscrew")
    toml = plants / "ballscrew" / "variables.toml"
    toml.write_text(toml.read_text().replace("start = 418.15", "start = 420.0"))
    assert guid_for(content_hash("ballscrew", plants)) != guid1


def test_ensure_fmu_builds_once_and_rebuilds_when_stale(tmp_path: Path) -> None:
    fmu = ensure_fmu("ballscrew", tmp_path)
    stamp = fmu.stat().st_mtime_ns
    assert ensure_fmu("ballscrew", tmp_path) == fmu
    assert fmu.stat().st_mtime_ns == stamp  # up to date: not rebuilt
    fmu.write_bytes(b"not a zip")  # stale or corrupt: rebuilt
    assert ensure_fmu("ballscrew", tmp_path) == fmu
    assert validate_fmu(str(fmu)) == []


def test_ensure_fmu_honours_env_build_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COSIM_FMU_DIR", str(tmp_path / "envdir"))
    assert ensure_fmu("ballscrew") == tmp_path / "envdir" / "ballscrew.fmu"


def test_missing_compiler_from_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CC", "/nonexistent")
    with pytest.raises(CompilerNotFoundError, match="/nonexistent") as info:
        build_fmu("ballscrew", tmp_path)
    assert isinstance(info.value, FileNotFoundError)
    assert isinstance(info.value, FmusError)
    assert not (tmp_path / "ballscrew.fmu").exists()


def test_missing_compiler_argument(tmp_path: Path) -> None:
    with pytest.raises(CompilerNotFoundError, match="no-such-cc-xyz"):
        build_fmu("ballscrew", tmp_path, cc="no-such-cc-xyz")


def test_c_syntax_error_reports_compiler_output(tmp_path: Path) -> None:
    plants = tmp_path / "plants"
    shutil.copytree(BALLSCREW, plants / "broken")
    model = plants / "broken" / "model.c"
    model.write_text(model.read_text() + "\nint broken_function(void) { return 1 }\n")
    with pytest.raises(FmuBuildError) as info:
        build_fmu("broken", tmp_path / "out", plants_dir=plants)
    message = str(info.value)
    assert "model.c" in message
    assert "error" in message  # gcc's "error: expected ';' ..."
    assert "broken_function" in message or "expected" in message
    assert not (tmp_path / "out" / "broken.fmu").exists()


def test_unknown_plant(tmp_path: Path) -> None:
    with pytest.raises(FmuBuildError, match="no plant 'nope'"):
        build_fmu("nope", tmp_path)


# ----------------------------------------------------------------- table validation

_HEAD = 'modelIdentifier = "t"\ntick_s = 1e-4\nvariables = [\n'
_GLUE = (
    '{ name = "tick", vr = 1, type = "Real", causality = "parameter" },\n'
    '{ name = "max_substep", vr = 2, type = "Real", causality = "parameter", start = 1e-5 },\n'
)


def _table(tmp_path: Path, rows: str) -> Path:
    path = tmp_path / "variables.toml"
    path.write_text(_HEAD + _GLUE + rows + "]\n")
    return path


def test_table_minimal_fills_tick_and_defaults(tmp_path: Path) -> None:
    table = load_table(
        _table(tmp_path, '{ name = "y", vr = 3, type = "Real", causality = "output", count = 3 },')
    )
    names = [v.name for v in table.variables]
    assert names == ["tick", "max_substep", "y_1", "y_2", "y_3"]
    assert table.by_name()["tick"].start == 1e-4
    assert table.by_name()["y_3"].vr == 5
    assert table.by_name()["y_1"].variability == "continuous"


@pytest.mark.parametrize(
    ("row", "match"),
    [
        ('{ name = "a", vr = 2, type = "Real", causality = "input", start = 0.0 },',
         r"variables\[2\] \(a\).*value reference 2 already used by 'max_substep'"),
        ('{ name = "a", vr = 3, type = "Float", causality = "input", start = 0.0 },',
         r"\(a\).*type = 'Float'"),
        ('{ name = "a", vr = 3, type = "Real", causality = "parameter" },',
         r"\(a\).*needs a start value"),
        ('{ name = "a", vr = 3, type = "Real", causality = "output", start = 1.0 },',
         r"\(a\).*must not have a start"),
        ('{ name = "a", vr = 3, type = "Integer", causality = "input", variability = "continuous", start = 0 },',
         r"\(a\).*cannot be continuous"),
        ('{ name = "a", vr = 3, type = "Real", causality = "input", start = 0.0, unit = "furlong" },',
         r"\(a\).*unit = 'furlong' is not defined"),
        ('{ name = "a", vr = 3, type = "Real", causality = "input", start = 0.0, colour = 1 },',
         r"\(a\).*unknown key.*colour"),
        ('{ name = "2a", vr = 3, type = "Real", causality = "input", start = 0.0 },',
         r"name = '2a' must be a C identifier"),
        (('{ name = "a", vr = 3, type = "Real", causality = "output", count = 2 },\n'
          '{ name = "a_2", vr = 9, type = "Real", causality = "output" },'),
         r"\(a_2\).*duplicate name"),
        ('{ name = "a", vr = 3, type = "Integer", causality = "parameter", start = 1.5 },',
         r"\(a\).*start = 1.5 must be an integer"),
        ('{ name = "a", vr = 3, type = "Real", causality = "parameter", start = 5.0, max = 1.0 },',
         r"\(a\).*start = 5.0 is above max = 1.0"),
    ],
)  # fmt: skip
def test_table_errors_name_row_and_key(tmp_path: Path, row: str, match: str) -> None:
    with pytest.raises(VariableTableError, match=match) as info:
        load_table(_table(tmp_path, row))
    assert str(tmp_path) in str(info.value)
    assert isinstance(info.value, ValueError)


def test_table_requires_glue_parameters(tmp_path: Path) -> None:
    path = tmp_path / "variables.toml"
    path.write_text(_HEAD + '{ name = "y", vr = 3, type = "Real", causality = "output" },\n]\n')
    with pytest.raises(VariableTableError, match="fixed Real parameter 'tick'"):
        load_table(path)


def test_table_bad_toml(tmp_path: Path) -> None:
    path = tmp_path / "variables.toml"
    path.write_text("modelIdentifier = \n")
    with pytest.raises(VariableTableError, match="not valid TOML"):
        load_table(path)


def test_xml_of_generated_description_parses(built: Path) -> None:
    with zipfile.ZipFile(built) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    cats = [c.get("name") for c in root.iter("Category")]
    assert cats == ["logStatusError", "logAll"]
    units = {u.get("name") for u in root.iter("Unit")}
    assert {"N.m/rad", "kg.m2", "rad/s", "m/s2"} <= units


def test_build_into_a_relative_folder(tmp_path, monkeypatch) -> None:
    """`cosim build-fmus --out rel/fmus` passes a relative path: it is built there."""
    from fmpy.validation import validate_fmu

    from fmus.build import build_fmu

    monkeypatch.chdir(tmp_path)
    path = build_fmu("ballscrew", Path("rel/fmus"))
    assert path.is_absolute() and path.is_file()
    assert validate_fmu(str(path)) == []


# ------------------------------------------------ where FMUs go: the cache and $COSIM_FMU_DIR


@pytest.fixture
def user_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The per-user cache redirected into tmp_path (never the real home); env override unset."""
    root = tmp_path / "user-cache"
    monkeypatch.setattr(fmus.build.platformdirs, "user_cache_dir", lambda app: str(root / app))
    monkeypatch.setenv("XDG_CACHE_HOME", str(root))
    monkeypatch.delenv("COSIM_FMU_DIR", raising=False)
    return root


def _files(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*"))


def _with_guid(fmu: Path, guid: str, dest: Path) -> Path:
    """A copy of ``fmu`` whose modelDescription.xml carries another GUID."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(dest, "w") as out:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                root.set("guid", guid)
                data = ET.tostring(root, xml_declaration=True, encoding="UTF-8")
            out.writestr(info, data)
    return dest


def test_ensure_fmu_builds_into_user_cache_when_env_unset(user_cache: Path) -> None:
    digest = content_hash("ballscrew")
    fmu = ensure_fmu("ballscrew")
    folder = user_cache / "feeddrive-cosim" / "fmus" / f"ballscrew-{digest[:16]}"
    assert fmu == folder / "ballscrew.fmu" == cache_dir("ballscrew") / "ballscrew.fmu"
    assert read_model_description(str(fmu)).guid == guid_for(digest)
    assert _files(folder) == ["ballscrew.fmu"]  # no temporary left behind
    # the cache is ours: a damaged file there is rebuilt
    fmu.write_bytes(b"PK\x03\x04 truncated")
    assert ensure_fmu("ballscrew") == fmu
    assert validate_fmu(str(fmu)) == []


def test_env_folder_uses_matching_fmu_without_rebuilding(
    built: Path, tmp_path: Path, user_cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    fmu = mine / "ballscrew.fmu"
    shutil.copy2(built, fmu)
    before = (fmu.read_bytes(), fmu.stat().st_mtime_ns, fmu.stat().st_ino)
    monkeypatch.setenv("COSIM_FMU_DIR", str(mine))
    assert ensure_fmu("ballscrew") == fmu
    assert (fmu.read_bytes(), fmu.stat().st_mtime_ns, fmu.stat().st_ino) == before
    assert not user_cache.exists()  # nothing built into the cache either


def test_env_folder_builds_a_missing_fmu_there(
    tmp_path: Path, user_cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mine = tmp_path / "mine"
    monkeypatch.setenv("COSIM_FMU_DIR", str(mine))
    assert ensure_fmu("ballscrew") == mine / "ballscrew.fmu"
    assert _files(mine) == ["ballscrew.fmu"]
    assert not user_cache.exists()


@pytest.mark.parametrize("kind", ["foreign_guid", "truncated", "not_a_zip"])
def test_env_folder_refuses_a_foreign_fmu_and_leaves_it(
    kind: str, built: Path, tmp_path: Path, user_cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    fmu = mine / "ballscrew.fmu"
    foreign = "{00000000-0000-4000-8000-000000000000}"
    if kind == "foreign_guid":
        _with_guid(built, foreign, fmu)
    elif kind == "truncated":
        fmu.write_bytes(built.read_bytes()[: built.stat().st_size // 2])
    else:
        fmu.write_bytes(b"my own notes, not a zip")
    before = (fmu.read_bytes(), fmu.stat().st_mtime_ns)
    monkeypatch.setenv("COSIM_FMU_DIR", str(mine))
    expected = guid_for(content_hash("ballscrew"))
    with pytest.raises(FmuMismatchError) as info:
        ensure_fmu("ballscrew")
    err = info.value
    assert isinstance(err, FmuBuildError)
    message = str(err)
    assert str(fmu) in message and expected in message
    assert "delete" in message and "unset COSIM_FMU_DIR" in message
    if kind == "foreign_guid":
        assert err.found_guid == foreign and f"found GUID {foreign}" in message
    else:
        assert err.found_guid is None and "not a zip archive" in message
    assert (fmu.read_bytes(), fmu.stat().st_mtime_ns) == before  # byte for byte, untouched
    assert _files(mine) == ["ballscrew.fmu"]
    assert not user_cache.exists()
    # the CLI reports it as a build failure (exit 3) naming the file
    assert main(["validate"]) == EXIT_BUILD
    assert fmu.read_bytes() == before[0]


def test_mismatch_error_survives_pickling(tmp_path: Path) -> None:
    """Raised in a sweep worker process, it must reach the parent intact."""
    err = FmuMismatchError(tmp_path / "x.fmu", None, "{guid}", "not a zip archive (3 bytes)")
    again = pickle.loads(pickle.dumps(err))
    assert str(again) == str(err) and again.path == err.path and again.found_guid is None


def test_no_clobber_publish_keeps_an_fmu_that_got_there_first(built: Path, tmp_path: Path) -> None:
    """The race of two builds into the user's folder: the loser keeps the winner's file."""
    guid = read_model_description(str(built)).guid
    winner = tmp_path / "ballscrew.fmu"
    shutil.copy2(built, winner)
    inode = winner.stat().st_ino
    partial = tmp_path / "partial.fmu"
    shutil.copy2(built, partial)
    _publish(partial, winner, guid, replace=False)
    assert winner.stat().st_ino == inode
    # a foreign file that appeared meanwhile is refused, not replaced
    _with_guid(built, "{00000000-0000-4000-8000-000000000001}", winner)
    foreign = winner.read_bytes()
    with pytest.raises(FmuMismatchError, match="00000000-0000-4000-8000-000000000001"):
        _publish(partial, winner, guid, replace=False)
    assert winner.read_bytes() == foreign


@pytest.mark.parametrize("where", ["cache", "env"])
def test_concurrent_builds_of_one_fmu(
    where: str, tmp_path: Path, user_cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    if where == "env":
        monkeypatch.setenv("COSIM_FMU_DIR", str(tmp_path / "mine"))
    results: list[Path] = []
    errors: list[BaseException] = []

    def build() -> None:
        try:
            results.append(ensure_fmu("ballscrew"))
        except BaseException as err:  # noqa: BLE001 - reported by the assertion below
            errors.append(err)

    threads = [threading.Thread(target=build) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert len(set(results)) == 1
    fmu = results[0]
    assert validate_fmu(str(fmu)) == []
    assert _files(fmu.parent) == ["ballscrew.fmu"]
