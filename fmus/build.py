"""Build the plant FMUs: generate, compile with the system C compiler, zip.

Each plant folder ``fmus/<plant>/`` holds ``variables.toml`` and ``model.c``; the shared
glue and the drive firmware live in ``fmus/common/``: the co-simulation core ``cs_core.{c,h}``
(tick clock, doStep loop with RK4, value access) under the API glue of each FMI version. A
plant builds as an FMI 2.0 co-simulation FMU (``fmi_version=2``, the default: ``<plant>.fmu``,
glue ``fmi2_glue.c``, the FMU the runs load) or as an FMI 3.0 one (``fmi_version=3``:
``<plant>-fmi3.fmu``, glue ``fmi3_glue.c``, XML from :mod:`fmus.model_description3`), from
the same model sources, core and variable table. A build

1. loads the variable table (:mod:`fmus.variables`) and hashes every input of the build
   (table, C sources, FMI headers, generator code, compiler flags); the GUID is derived from
   that hash, so an unchanged plant always gets the same GUID;
2. writes ``sources/`` (plant and common C, the core included, with the glue of its FMI
   version only; the FMI headers shipped in fmpy, the generated ``model_variables.{h,c}``,
   for FMI 3.0 also ``buildDescription.xml``) and ``modelDescription.xml``;
3. compiles ``binaries/<platform>/<modelIdentifier>.so`` (platform ``linux64`` for FMI 2.0,
   the platform tuple ``x86_64-linux`` for FMI 3.0) with
   ``-std=c99 -O2 -fPIC -shared -Wall -Wextra -Werror ... -lm``;
4. zips a standard co-simulation FMU that carries its sources, so other tools can rebuild it.

The FMI 2.0 build hashes and packs only its own files (never ``fmi3_glue.c``, the FMI 3
headers or :mod:`fmus.model_description3`), so FMI 3.0 work does not touch the FMI 2.0
FMUs; the FMI 3.0 hash adds its version, files and generator to the same inputs. What both
versions compile or generate from (the core ``cs_core.{c,h}``, the model and firmware
sources, :mod:`fmus.model_description_common`) is in both hashes.

No built binary is committed or installed: :func:`ensure_fmu` builds on demand into

* ``$COSIM_FMU_DIR`` when set: the user's folder. A missing FMU is built there, one whose GUID
  matches the current content hash is used, and any other file (another GUID, truncated, not
  a zip) is refused with :class:`fmus.errors.FmuMismatchError` and never overwritten;
* else the per-user cache, ``platformdirs.user_cache_dir("feeddrive-cosim")/fmus/<plant>-<hash>``
  (``~/.cache/feeddrive-cosim/fmus/ballscrew-0123456789abcdef/ballscrew.fmu`` on Linux;
  ``ballscrew-fmi3-<hash>/ballscrew-fmi3.fmu`` for FMI 3.0), one folder per content hash, so
  checkouts and installed versions never overwrite each other's FMUs; a damaged file there
  is rebuilt.

Every FMU is zipped into a temporary file next to its target and moved into place with
:func:`os.replace` (with no-clobber :func:`os.link` in the user's folder), so processes
building the same FMU at once never see a partial file.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import platformdirs

from fmus.errors import CompilerNotFoundError, FmuBuildError, FmuMismatchError, UnknownPlantError
from fmus.model_description3 import build_description_xml, model_description3_xml
from fmus.variables import (
    GENERATOR_FILES,
    VariableTable,
    c_header,
    c_source,
    load_table,
    model_description_xml,
)

#: The ``fmus/`` package folder: one sub-folder per plant, plus ``common/``.
FMUS_DIR = Path(__file__).resolve().parent
#: Shared FMI glue (core and the glue of each FMI version) and drive firmware.
COMMON_DIR = FMUS_DIR / "common"
#: Application name of the per-user cache folder (:func:`platformdirs.user_cache_dir`).
CACHE_APP_NAME = "feeddrive-cosim"
#: Environment variable naming the user's FMU folder, overriding the per-user cache.
BUILD_DIR_ENV = "COSIM_FMU_DIR"
#: Hex digits of the content hash in a cache folder's name.
_CACHE_HASH_DIGITS = 16
#: Compiler flags (-std=c99 also implies -ffp-contract=off, so no FMA
#: contraction and the C firmware rounds like its Python twin).
CFLAGS: tuple[str, ...] = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror")
#: FMI 2 headers copied from fmpy into each FMU's sources/ (FMI 3.0 FMUs too: the model
#: API, model.h, is written in FMI 2 types).
FMI2_HEADERS: tuple[str, ...] = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: FMI 3 headers copied from fmpy into the sources/ of each FMI 3.0 FMU.
FMI3_HEADERS: tuple[str, ...] = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
#: FMI versions the build writes.
FMI_VERSIONS: tuple[int, ...] = (2, 3)
#: The glue source of each FMI version in fmus/common/; an FMU gets only its own.
GLUE_SOURCES: dict[int, str] = {2: "fmi2_glue.c", 3: "fmi3_glue.c"}
#: Generator module of the FMI 3.0 XML (hashed into FMI 3.0 builds only).
FMI3_GENERATOR = "model_description3.py"
#: Name of the sources/ file listing the build of an FMI 3.0 FMU.
BUILD_DESCRIPTION = "buildDescription.xml"
#: Names of the generated sources.
GENERATED_HEADER = "model_variables.h"
GENERATED_SOURCE = "model_variables.c"
#: Bumped when the build recipe changes in a way the hashed files do not show.
_RECIPE_VERSION = "1"
_COMPILE_TIMEOUT_S = 300
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed timestamps: the same inputs give the same zip


def _fmi_header_dir() -> Path:
    return Path(fmpy.__file__).resolve().parent / "c-code"


def _check_version(fmi_version: int) -> int:
    if isinstance(fmi_version, bool) or fmi_version not in FMI_VERSIONS:
        raise FmuBuildError(
            f"fmi_version = {fmi_version!r} is not supported; use one of {list(FMI_VERSIONS)}"
        )
    return fmi_version


def _headers(fmi_version: int) -> tuple[str, ...]:
    return FMI2_HEADERS if fmi_version == 2 else FMI2_HEADERS + FMI3_HEADERS


def fmu_name(plant: str, fmi_version: int = 2) -> str:
    """File name of a plant's FMU.

    Parameters
    ----------
    plant : str
        Plant name.
    fmi_version : int, optional
        2 (default) or 3.

    Returns
    -------
    str
        ``<plant>.fmu`` for FMI 2.0, ``<plant>-fmi3.fmu`` for FMI 3.0, so both fit in one
        folder.
    """
    return f"{plant}.fmu" if _check_version(fmi_version) == 2 else f"{plant}-fmi3.fmu"


def _plant_dir(plant: str, plants_dir: Path | None) -> Path:
    root = FMUS_DIR if plants_dir is None else Path(plants_dir)
    folder = root / plant
    if plant == "common" or not (folder / "variables.toml").is_file():
        known = available_plants(plants_dir)
        raise UnknownPlantError(f"no plant {plant!r} under {root} (known: {known})")
    return folder


def available_plants(plants_dir: Path | None = None) -> list[str]:
    """Names of the plant folders (those holding a ``variables.toml`` and a ``model.c``).

    Parameters
    ----------
    plants_dir : pathlib.Path, optional
        Folder to look in; default the ``fmus/`` package folder.

    Returns
    -------
    list[str]
        Sorted plant names, e.g. ``["ballscrew"]``.
    """
    root = FMUS_DIR if plants_dir is None else Path(plants_dir)
    if not root.is_dir():
        return []
    return sorted(
        p.name
        for p in root.iterdir()
        if p.is_dir()
        and p.name != "common"
        and (p / "variables.toml").is_file()
        and (p / "model.c").is_file()
    )


def find_compiler(cc: str | None = None) -> list[str]:
    """Resolve the C compiler command.

    Parameters
    ----------
    cc : str, optional
        Compiler command (may carry arguments, e.g. ``"gcc -m64"``). Default: ``$CC``, else
        ``cc`` or ``gcc`` on PATH.

    Returns
    -------
    list[str]
        The command as an argument list, program resolved to a path.

    Raises
    ------
    fmus.errors.CompilerNotFoundError
        If the named compiler (or, with none named, both ``cc`` and ``gcc``) is not found.
    """
    if cc is None:
        cc = os.environ.get("CC") or None
        source = "$CC"
    else:
        source = "the cc argument"
    if cc is not None:
        args = shlex.split(cc)
        if not args:
            raise CompilerNotFoundError(f"C compiler {cc!r} (from {source}) is empty")
        program = shutil.which(args[0])
        if program is None:
            raise CompilerNotFoundError(
                f"C compiler {args[0]!r} (from {source}) not found or not executable"
            )
        return [program, *args[1:]]
    for name in ("cc", "gcc"):
        program = shutil.which(name)
        if program is not None:
            return [program]
    raise CompilerNotFoundError(
        "no C compiler found: looked for $CC (unset), 'cc' and 'gcc' on PATH; install one "
        "(e.g. apt-get install gcc) or pass cc=..."
    )


def _source_files(plant_dir: Path, fmi_version: int = 2) -> list[Path]:
    """C sources and headers that go into the FMU, plant first, then common: every file there
    (the core ``cs_core.{c,h}`` and the firmware for both versions) but the glue of the other
    FMI version."""
    other_glue = {name for v, name in GLUE_SOURCES.items() if v != fmi_version}
    plant_files = sorted(p for p in plant_dir.iterdir() if p.suffix in (".c", ".h"))
    common = sorted(
        p for p in COMMON_DIR.iterdir() if p.suffix in (".c", ".h") and p.name not in other_glue
    )
    names = [p.name for p in plant_files + common]
    clashes = {n for n in names if names.count(n) > 1}
    if clashes:
        raise FmuBuildError(f"{plant_dir}: source names clash with fmus/common: {sorted(clashes)}")
    if {GENERATED_HEADER, GENERATED_SOURCE} & set(names):
        raise FmuBuildError(
            f"{plant_dir}: {GENERATED_HEADER}/{GENERATED_SOURCE} are generated; remove them"
        )
    return plant_files + common


def content_hash(plant: str, plants_dir: Path | None = None, *, fmi_version: int = 2) -> str:
    """SHA-256 over every input of a plant's build (hex).

    Parameters
    ----------
    plant : str
        Plant name (folder under ``fmus/``).
    plants_dir : pathlib.Path, optional
        Folder holding the plant; default ``fmus/``.
    fmi_version : int, optional
        2 (default) or 3. Each version hashes the files it compiles and generates from: the
        FMI 2.0 hash covers the FMI 2.0 inputs only; the FMI 3.0 hash also covers its
        version, ``fmi3_glue.c`` (instead of ``fmi2_glue.c``), the FMI 3 headers and
        :mod:`fmus.model_description3`. The shared core ``cs_core.{c,h}`` and the shared
        generators are in both.

    Returns
    -------
    str
        Hex digest; :func:`ensure_fmu` rebuilds when it changes, and the GUID (FMI 3.0:
        instantiationToken) derives from it.

    Raises
    ------
    fmus.errors.FmuBuildError
        If ``fmi_version`` is neither 2 nor 3, or the plant is unknown.
    """
    _check_version(fmi_version)
    folder = _plant_dir(plant, plants_dir)
    digest = hashlib.sha256()

    def feed(label: str, data: bytes) -> None:
        digest.update(label.encode() + b"\0" + len(data).to_bytes(8, "little") + data)

    feed("recipe", (_RECIPE_VERSION + " ".join(CFLAGS)).encode())
    if fmi_version != 2:  # the FMI 2.0 hash keeps its original inputs and order
        feed("fmiVersion", str(fmi_version).encode())
    feed("variables.toml", (folder / "variables.toml").read_bytes())
    for path in _source_files(folder, fmi_version):
        feed(f"src/{path.name}", path.read_bytes())
    for name in _headers(fmi_version):
        feed(f"fmi/{name}", (_fmi_header_dir() / name).read_bytes())
    generators = (*GENERATOR_FILES, "build.py")
    if fmi_version == 3:
        generators = (*generators, FMI3_GENERATOR)
    for gen in generators:
        feed(f"gen/{gen}", (FMUS_DIR / gen).read_bytes())
    return digest.hexdigest()


def guid_for(digest: str) -> str:
    """The FMU GUID for a content hash: ``{uuid}`` from its first 128 bits."""
    return "{" + str(uuid.UUID(hex=digest[:32])) + "}"


def _write_sources(
    table: VariableTable, folder: Path, guid: str, src: Path, fmi_version: int = 2
) -> list[str]:
    src.mkdir(parents=True)
    for path in _source_files(folder, fmi_version):
        shutil.copy2(path, src / path.name)
    for name in _headers(fmi_version):
        shutil.copy2(_fmi_header_dir() / name, src / name)
    (src / GENERATED_HEADER).write_text(c_header(table, guid), encoding="utf-8")
    (src / GENERATED_SOURCE).write_text(c_source(table), encoding="utf-8")
    c_files = sorted(p.name for p in src.iterdir() if p.suffix == ".c")
    if fmi_version == 3:
        (src / BUILD_DESCRIPTION).write_text(
            build_description_xml(table, c_files), encoding="utf-8"
        )
    return c_files


def _compile(compiler: list[str], src: Path, c_files: list[str], library: Path) -> None:
    cmd = [*compiler, *CFLAGS, "-I", str(src), *c_files, "-o", str(library), "-lm"]
    try:
        result = subprocess.run(
            cmd, cwd=src, capture_output=True, text=True, timeout=_COMPILE_TIMEOUT_S, check=False
        )
    except FileNotFoundError as err:
        raise CompilerNotFoundError(f"C compiler {compiler[0]!r} could not be run: {err}") from err
    except subprocess.TimeoutExpired as err:
        raise FmuBuildError(f"compiler timed out after {_COMPILE_TIMEOUT_S} s: {cmd}") from err
    if result.returncode != 0:
        raise FmuBuildError(
            f"compiling {library.name} failed (exit {result.returncode}):\n"
            f"$ {' '.join(shlex.quote(c) for c in cmd)}\n{result.stderr}{result.stdout}"
        )


def _zip_fmu(staging: Path, fmu: Path) -> None:
    with zipfile.ZipFile(fmu, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(staging.rglob("*")):
            if path.is_file():
                info = zipfile.ZipInfo(path.relative_to(staging).as_posix(), _ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, path.read_bytes())


def build_fmu(
    plant: str,
    out_dir: Path,
    *,
    cc: str | None = None,
    plants_dir: Path | None = None,
    replace: bool = True,
    fmi_version: int = 2,
) -> Path:
    """Build one plant FMU.

    Parameters
    ----------
    plant : str
        Plant name (folder under ``fmus/``, or under ``plants_dir``).
    out_dir : pathlib.Path
        Folder for the FMU, :func:`fmu_name`: ``<plant>.fmu`` or ``<plant>-fmi3.fmu``
        (created if needed).
    cc : str, optional
        C compiler command; default ``$CC``, else ``cc``/``gcc`` on PATH.
    plants_dir : pathlib.Path, optional
        Folder holding the plant folder (for plants outside the package); the glue in
        ``fmus/common`` is used either way.
    replace : bool, optional
        True (default): an existing FMU of that name is replaced atomically. False: it is
        never overwritten; if one appears while building (a concurrent build of the same
        plant) it is kept when its GUID matches, else :class:`fmus.errors.FmuMismatchError`
        is raised.
    fmi_version : int, optional
        2 (default): an FMI 2.0 co-simulation FMU, binary in ``binaries/linux64``. 3: an
        FMI 3.0 one from the same model sources and table, binary in
        ``binaries/x86_64-linux``, ``sources/buildDescription.xml`` beside the sources.

    Returns
    -------
    pathlib.Path
        The written ``<out_dir>/<plant>.fmu`` (FMI 3.0: ``<out_dir>/<plant>-fmi3.fmu``).

    Raises
    ------
    fmus.errors.CompilerNotFoundError
        If no compiler is found.
    fmus.errors.VariableTableError
        If the variable table is malformed.
    fmus.errors.FmuBuildError
        If compiling fails (the message holds the compiler's stderr), ``fmi_version`` is
        neither 2 nor 3, or (FMI 3.0) the table uses the name or value reference of the
        independent variable ``time``.
    fmus.errors.FmuMismatchError
        With ``replace=False``, if the FMU file exists and is another FMU.
    """
    _check_version(fmi_version)
    folder = _plant_dir(plant, plants_dir)
    compiler = find_compiler(cc)
    table = load_table(folder / "variables.toml")
    guid = guid_for(content_hash(plant, plants_dir, fmi_version=fmi_version))
    # the FMI 3.0 XML first: it checks the table before anything is compiled
    xml3 = model_description3_xml(table, guid) if fmi_version == 3 else None
    out_dir = Path(out_dir).resolve()  # the compiler runs in the sources folder
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = out_dir / fmu_name(plant, fmi_version)
    with tempfile.TemporaryDirectory(prefix=f".{plant}-", dir=out_dir) as tmp:
        staging = Path(tmp) / "fmu"
        c_files = _write_sources(table, folder, guid, staging / "sources", fmi_version)
        xml = model_description_xml(table, guid, c_files) if xml3 is None else xml3
        (staging / "modelDescription.xml").write_text(xml, encoding="utf-8")
        bin_dir = staging / "binaries" / _platform(fmi_version)
        bin_dir.mkdir(parents=True)
        library = bin_dir / (table.model_identifier + fmpy.sharedLibraryExtension)
        _compile(compiler, staging / "sources", c_files, library)
        partial = Path(tmp) / fmu.name
        _zip_fmu(staging, partial)
        _publish(partial, fmu, guid, replace=replace, fmi_version=fmi_version)
    return fmu


def _platform(fmi_version: int) -> str:
    """Folder of the binary under ``binaries/``: FMI 2.0 platform or FMI 3.0 platform tuple."""
    return fmpy.platform if fmi_version == 2 else fmpy.platform_tuple


def _publish(partial: Path, fmu: Path, guid: str, *, replace: bool, fmi_version: int = 2) -> None:
    """Move a finished FMU into place without ever exposing a partial file.

    With ``replace`` the move is :func:`os.replace` (atomic on one file system: a concurrent
    reader sees the old or the new FMU). Without it, :func:`os.link` publishes the file only
    if the name is free; an FMU that got there first is kept when its GUID is ``guid``.
    """
    if replace:
        os.replace(partial, fmu)
        return
    try:
        os.link(partial, fmu)
    except FileExistsError:
        pass
    except OSError:  # no hard links on this file system: check, then move
        if not (fmu.exists() or fmu.is_symlink()):
            os.replace(partial, fmu)
            return
    else:
        return
    found, problem = _inspect_fmu(fmu, fmi_version)
    if found != guid or problem is not None:
        raise FmuMismatchError(fmu, found, guid, problem, env_var=BUILD_DIR_ENV)


def build_all(out_dir: Path, *, fmi_version: int = 2) -> list[Path]:
    """Build every plant under ``fmus/``.

    Parameters
    ----------
    out_dir : pathlib.Path
        Folder for the ``.fmu`` files.
    fmi_version : int, optional
        2 (default, ``<plant>.fmu``) or 3 (``<plant>-fmi3.fmu``), as :func:`build_fmu`.

    Returns
    -------
    list[pathlib.Path]
        The FMUs built, in :func:`available_plants` order.
    """
    _check_version(fmi_version)
    return [build_fmu(plant, out_dir, fmi_version=fmi_version) for plant in available_plants()]


def _inspect_fmu(fmu: Path, fmi_version: int = 2) -> tuple[str | None, str | None]:
    """GUID of an FMU file and what makes it unusable here.

    Returns
    -------
    tuple[str or None, str or None]
        ``(guid, None)`` for a readable co-simulation FMU of ``fmi_version`` with a binary
        for this platform; otherwise the GUID (FMI 3.0: instantiationToken) if one could be
        read (else None) and the problem in words.
    """
    if not fmu.is_file():
        return None, "not a regular file"
    size_bytes = fmu.stat().st_size
    try:
        with zipfile.ZipFile(fmu) as zf:
            names = set(zf.namelist())
            if "modelDescription.xml" not in names:
                return None, "a zip archive without modelDescription.xml"
            root = ET.fromstring(zf.read("modelDescription.xml"))
    except zipfile.BadZipFile:
        return None, f"not a zip archive: {size_bytes} bytes, truncated or not an FMU"
    except (OSError, EOFError, zipfile.LargeZipFile, ValueError) as err:
        return None, f"unreadable zip archive ({size_bytes} bytes): {err}"
    except ET.ParseError as err:
        return None, f"modelDescription.xml is not valid XML: {err}"
    version = root.get("fmiVersion")
    guid = root.get("guid") if fmi_version == 2 else root.get("instantiationToken")
    if version != f"{fmi_version}.0":
        return guid, f"fmiVersion {version!r}, expected '{fmi_version}.0'"
    ident = root.find("CoSimulation")
    if ident is None:
        return guid, "not a co-simulation FMU (no <CoSimulation> element)"
    platform = _platform(fmi_version)
    lib = f"binaries/{platform}/{ident.get('modelIdentifier')}{fmpy.sharedLibraryExtension}"
    if lib not in names:
        return guid, f"no binary {lib}"
    return guid, None


def cache_root() -> Path:
    """Per-user cache folder of built FMUs.

    Returns
    -------
    pathlib.Path
        ``platformdirs.user_cache_dir("feeddrive-cosim")/fmus``, e.g.
        ``~/.cache/feeddrive-cosim/fmus`` on Linux (``$XDG_CACHE_HOME`` is honoured).
    """
    return Path(platformdirs.user_cache_dir(CACHE_APP_NAME)) / "fmus"


def cache_dir(plant: str, digest: str | None = None, *, fmi_version: int = 2) -> Path:
    """Cache folder of one build of a plant: ``<cache_root>/<plant>-<first 16 hex of hash>``.

    Parameters
    ----------
    plant : str
        Plant name.
    digest : str, optional
        Its :func:`content_hash` (of ``fmi_version``); computed when omitted.
    fmi_version : int, optional
        2 (default) or 3; FMI 3.0 folders are ``<plant>-fmi3-<first 16 hex of hash>``.

    Returns
    -------
    pathlib.Path
        The folder (not created).
    """
    if digest is None:
        digest = content_hash(plant, fmi_version=fmi_version)
    tag = "" if _check_version(fmi_version) == 2 else f"-fmi{fmi_version}"
    return cache_root() / f"{plant}{tag}-{digest[:_CACHE_HASH_DIGITS]}"


def ensure_fmu(plant: str, build_dir: Path | None = None, *, fmi_version: int = 2) -> Path:
    """Return an up-to-date FMU of ``plant``, building it when missing.

    Parameters
    ----------
    plant : str
        Plant name.
    build_dir : pathlib.Path, optional
        Build folder, ours to manage: a stale or damaged FMU there is rebuilt.
        Default: ``$COSIM_FMU_DIR`` when set, else the per-user cache (:func:`cache_dir`).
    fmi_version : int, optional
        2 (default): the FMI 2.0 FMU ``<plant>.fmu`` the runs load. 3: the FMI 3.0 FMU
        ``<plant>-fmi3.fmu``, managed the same way beside it.

    Returns
    -------
    pathlib.Path
        Path of ``<folder>/<plant>.fmu`` (FMI 3.0: ``<folder>/<plant>-fmi3.fmu``) whose GUID
        matches the current content hash.

    Raises
    ------
    fmus.errors.FmuMismatchError
        If ``$COSIM_FMU_DIR`` (with no ``build_dir``) holds a file of that name with another
        GUID, or one that is truncated or not an FMU of that version; the file is left
        unchanged.
    fmus.errors.FmuBuildError
        As :func:`build_fmu`.
    """
    digest = content_hash(plant, fmi_version=fmi_version)
    expected = guid_for(digest)
    env = os.environ.get(BUILD_DIR_ENV)
    users_folder = build_dir is None and bool(env)
    if build_dir is not None:
        folder = Path(build_dir)
    elif env:
        folder = Path(env)
    else:
        folder = cache_dir(plant, digest, fmi_version=fmi_version)
    fmu = folder / fmu_name(plant, fmi_version)
    if fmu.exists() or fmu.is_symlink():
        found, problem = _inspect_fmu(fmu, fmi_version)
        if found == expected and problem is None:
            return fmu
        if users_folder:
            raise FmuMismatchError(fmu, found, expected, problem, env_var=BUILD_DIR_ENV)
    return build_fmu(plant, folder, replace=not users_folder, fmi_version=fmi_version)
