"""The lockstep cycle's hot path, compiled with mypyc from the same sources (optional).

``cosim build-compiled`` compiles the modules of :data:`MODULES` (the CiA 402 drive, its PDO
engine and state machine, the CNC's cyclic exchange, the lockstep master, the in-process bus
and the firmware channel: the code that runs once or more per bus cycle) with mypyc into the
per-user cache. Nothing is rewritten: mypyc compiles the type-annotated Python source to C,
so there is one implementation of every node, run as C extension modules or as Python.

When a build of exactly these sources exists, importing one of the modules loads its
compiled extension instead of the ``.py`` (:func:`install`, called by the packages'
``__init__``). The build's key is the content hash of the compiled modules and of those
they are compiled against (:data:`KEY_FOLDERS`: ``drivers/``, ``cosim/`` and
``cosim/cnc/``), and the Python version (:func:`source_key`): after a change to any of
them the key no longer matches and the Python source runs, so a stale build never runs.

``FEEDDRIVE_COMPILED`` chooses:

* unset or ``auto``: the compiled modules when a matching build exists, else the Python ones;
* ``0``: always the Python source (e.g. to compare both, or to debug with pdb);
* ``1``: the compiled modules, and an :class:`ImportError` naming the cause when there is no
  matching build.

:func:`active` says which one runs (``cosim run`` prints it in its summary).
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
import sysconfig
from pathlib import Path
from types import ModuleType

#: The modules that run every bus cycle, compiled by ``cosim build-compiled``.
MODULES = (
    "drivers.actuals",
    "drivers.bus_load_meter",
    "drivers.cia402",
    "drivers.firmware_command",
    "drivers.frame_log",
    "drivers.frame_pump",
    "drivers.frames",
    "drivers.measuring",
    "drivers.monitoring",
    "drivers.nmt",
    "drivers.od",
    "drivers.pdo",
    "drivers.pdo_engine",
    "drivers.timebase",
    "drivers.unit_scaling",
    "drivers.virtual_bus",
    "drivers.virtual_drive",
    "cosim.clock",
    "cosim.cnc.axis_node",
    "cosim.cnc.bus_master",
    "cosim.cnc.cyclic",
    "cosim.firmware_channels",
    "cosim.master",
    "cosim.observers",
    "cosim.session_sample",
)
#: Environment variable: ``auto`` (default), ``0`` (Python source) or ``1`` (compiled).
ENV = "FEEDDRIVE_COMPILED"
#: Environment variable naming the folder of the builds instead of the per-user cache.
DIR_ENV = "FEEDDRIVE_COMPILED_DIR"
#: The build's manifest in its cache folder: module name -> extension file.
MANIFEST = "manifest.json"
#: Hex digits of the source key in a cache folder's name.
KEY_DIGITS = 16

ROOT = Path(__file__).resolve().parents[1]  # the folder holding drivers/ and cosim/
_state: dict[str, str | None] = {"active": None, "reason": None}


def cache_root() -> Path:
    """Folder of the compiled builds: ``$FEEDDRIVE_COMPILED_DIR`` when set, else the
    per-user cache (``~/.cache/feeddrive-cosim/compiled`` on Linux)."""
    folder = os.environ.get(DIR_ENV)
    if folder:
        return Path(folder)
    import platformdirs

    return Path(platformdirs.user_cache_dir("feeddrive-cosim")) / "compiled"


#: The folders whose ``.py`` files make the key: the compiled modules and every module whose
#: types they are compiled against (the analysis, commissioning and machine types are not).
KEY_FOLDERS = ("drivers", "cosim", "cosim/cnc")


def source_files() -> list[Path]:
    """The ``.py`` files of :data:`KEY_FOLDERS` (not their subfolders), sorted."""
    files: list[Path] = []
    for folder in KEY_FOLDERS:
        files += (ROOT / folder).glob("*.py")
    return sorted(files)


def source_key() -> str:
    """The key a build must carry to run: SHA-256 over the sources (paths and contents),
    the Python version and its ABI tag (the extensions carry mypyc's runtime)."""
    h = hashlib.sha256()
    h.update(f"{sys.version}|{sysconfig.get_config_var('SOABI')}".encode())
    for path in source_files():
        h.update(path.relative_to(ROOT).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def build_dir(key: str | None = None) -> Path:
    """Cache folder of the build of ``key`` (default: of the current sources)."""
    return cache_root() / (key or source_key())[:KEY_DIGITS]


class _CompiledFinder(importlib.abc.MetaPathFinder):
    """Finds the compiled extension of each module in a build's manifest."""

    def __init__(self, files: dict[str, Path]) -> None:
        self.files = files

    def find_spec(
        self, fullname: str, path: object = None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        file = self.files.get(fullname)
        if file is None:
            return None
        loader = importlib.machinery.ExtensionFileLoader(fullname, str(file))
        return importlib.util.spec_from_file_location(fullname, file, loader=loader)


def install() -> bool:
    """Load the compiled modules from now on, if a matching build exists and
    ``FEEDDRIVE_COMPILED`` allows; True when they will.

    Raises
    ------
    ImportError
        With ``FEEDDRIVE_COMPILED=1`` and no usable build, naming why.
    """
    if _state["active"] is not None:
        return _state["active"] == "compiled"
    choice = os.environ.get(ENV, "auto").strip().lower()
    if choice not in ("auto", "0", "1"):
        raise ImportError(f"{ENV}={choice!r}: use auto, 0 (Python source) or 1 (compiled)")
    folder = build_dir() if choice != "0" else None  # hashes the sources once
    reason = _usable_build(folder) if folder is not None else f"{ENV}=0"
    if isinstance(reason, dict):
        already = [m for m in MODULES if m in sys.modules]
        if already:  # imported before install(): mixing both would split the classes
            reason = f"imported before the compiled build could load: {', '.join(already)}"
        else:
            sys.meta_path.insert(0, _CompiledFinder(reason))
            _state.update(active="compiled", reason=str(folder))
            return True
    if choice == "1":
        raise ImportError(f"{ENV}=1 but the compiled modules cannot load: {reason}; run "
                          "`cosim build-compiled` (or unset it for the Python source)")
    _state.update(active="python", reason=str(reason))
    return False


def _usable_build(folder: Path) -> dict[str, Path] | str:
    """The manifest's files of the build in ``folder``, or why there is none."""
    manifest = folder / MANIFEST
    if not manifest.is_file():
        return f"no build of these sources in {folder} (cosim build-compiled)"
    try:
        entries = json.loads(manifest.read_text(encoding="utf-8"))["files"]
        files = {name: folder / rel for name, rel in entries.items()}
    except (OSError, ValueError, KeyError, TypeError) as err:
        return f"{manifest} is unreadable ({err}); rebuild with cosim build-compiled"
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing or not set(MODULES) <= set(files):
        return f"{folder} is incomplete; rebuild with cosim build-compiled"
    return files


def active() -> tuple[str, str]:
    """``("compiled", build folder)`` or ``("python", why not compiled)``."""
    if _state["active"] is None:
        install()
    return str(_state["active"]), str(_state["reason"])


def summary_entry() -> dict[str, str]:
    """``summary.json``'s ``hot_path``: ``{"implementation": "compiled" | "python",
    "detail": the build folder, or why the Python source runs}``."""
    implementation, detail = active()
    return {"implementation": implementation, "detail": detail}
