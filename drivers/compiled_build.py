"""``cosim build-compiled``: compile the hot-path modules with mypyc into the per-user cache.

The sources of the ``drivers``, ``cosim`` and ``fmus`` packages are copied to a temporary
folder, mypyc compiles the modules of :data:`drivers.compiled.MODULES` there (it type-checks
them against the rest, as ``mypy -p cosim -p drivers`` does), and the extension modules are
moved to :func:`drivers.compiled.build_dir` with a manifest: nothing is written beside the
sources or into the installed packages.

Needs mypy (which carries mypyc; ``pip install 'feeddrive-cosim[compiled]'``), the Python
headers (``Python.h``: Debian's ``python3-dev``) and a C compiler; each missing one is named
by :class:`CompiledBuildError` before anything is built.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from drivers.compiled import MANIFEST, MODULES, ROOT, build_dir, source_key
from drivers.errors import DriversError

#: Longest a build may take, s (about 60 s on 2 cores).
BUILD_TIMEOUT_S = 900


class CompiledBuildError(DriversError):
    """The compiled modules cannot be built here (the message names what is missing)."""


def _check_tools() -> str:
    """The C compiler to use; raises when mypyc, Python.h or the compiler is missing."""
    try:
        import mypyc  # noqa: F401
    except ImportError:
        raise CompiledBuildError(
            "mypyc is not installed (it comes with mypy): pip install "
            "'feeddrive-cosim[compiled]' or pip install mypy"
        ) from None
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").is_file():
        raise CompiledBuildError(
            f"the Python headers are missing ({include / 'Python.h'}): on Debian/Ubuntu "
            "apt install python3-dev"
        )
    cc = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    compiler = cc.split()[0]
    if shutil.which(compiler) is None:
        raise CompiledBuildError(f"no C compiler: {compiler!r} (from $CC or Python's build "
                                 "configuration) is not on PATH; apt install gcc")
    return cc


def _copy_sources(dest: Path) -> None:
    # mypyc type-checks as `mypy -p cosim -p drivers` does (the project's [tool.mypy]),
    # also where the packages are installed without the project's pyproject.toml
    (dest / "mypy.ini").write_text("[mypy]\npython_version = 3.11\nignore_missing_imports = True\n",
                                   encoding="utf-8")
    for package in ("drivers", "cosim", "fmus"):
        src = ROOT / package
        if not src.is_dir():
            continue
        for path in src.rglob("*"):
            if "__pycache__" in path.parts or path.suffix not in (".py", ".typed"):
                continue
            target = dest / path.relative_to(ROOT)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, target)


def build(*, force: bool = False, verbose: bool = False) -> Path:
    """Compile :data:`~drivers.compiled.MODULES`; the build folder.

    Parameters
    ----------
    force : bool
        Rebuild even when a build of these sources exists.
    verbose : bool
        Print mypyc's and the compiler's output.

    Returns
    -------
    Path
        :func:`drivers.compiled.build_dir` of the current sources, with the manifest.

    Raises
    ------
    CompiledBuildError
        When mypyc, Python.h or a C compiler is missing, or mypyc fails (with the tail of
        its output).
    """
    key = source_key()
    folder = build_dir(key)
    if (folder / MANIFEST).is_file() and not force:
        return folder
    cc = _check_tools()
    with tempfile.TemporaryDirectory(prefix="feeddrive-compiled-") as tmp:
        work = Path(tmp)
        _copy_sources(work)
        files = [str(Path(*m.split(".")).with_suffix(".py")) for m in MODULES]
        env = {**os.environ, "CC": cc, "PYTHONPATH": str(work)}
        try:
            proc = subprocess.run(
                [sys.executable, "-m", "mypyc", *files], cwd=work, env=env,
                capture_output=True, text=True, timeout=BUILD_TIMEOUT_S, check=False,
            )
        except subprocess.TimeoutExpired:
            raise CompiledBuildError(f"mypyc took longer than {BUILD_TIMEOUT_S} s") from None
        if verbose:
            print(proc.stdout + proc.stderr)
        if proc.returncode != 0:
            tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-15:])
            raise CompiledBuildError(f"mypyc failed (exit {proc.returncode}):\n{tail}")
        suffix = sysconfig.get_config_var("EXT_SUFFIX")
        staged = Path(tempfile.mkdtemp(prefix=folder.name + ".", dir=_parent(folder)))
        manifest: dict[str, str] = {}
        for so in work.rglob(f"*{suffix}"):
            if "build" in so.relative_to(work).parts:
                continue  # mypyc's intermediate copy; the in-place one is beside the source
            rel = so.relative_to(work)
            name = ".".join((*rel.parent.parts, rel.name[: -len(suffix)]))
            (staged / rel.parent).mkdir(parents=True, exist_ok=True)
            shutil.copy2(so, staged / rel)
            manifest[name] = rel.as_posix()
        missing = [m for m in MODULES if m not in manifest]
        if missing:
            shutil.rmtree(staged, ignore_errors=True)
            raise CompiledBuildError(f"mypyc built no extension for {', '.join(missing)}")
        (staged / MANIFEST).write_text(json.dumps(
            {"key": key, "files": manifest}, indent=1, sort_keys=True), encoding="utf-8")
        if folder.exists():
            shutil.rmtree(folder)
        staged.rename(folder)
    return folder


def _parent(folder: Path) -> Path:
    folder.parent.mkdir(parents=True, exist_ok=True)
    return folder.parent

