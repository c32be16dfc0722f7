"""The packages' layering, read from the source with :mod:`ast` (nothing is imported).

Layers, lowest first: the plant FMUs' build with the firmware templates (:mod:`fmus`, whose
gain limits the drive's Python firmware shares), the core (clock, errors, exit codes), the
protocol and the drive (:mod:`drivers`), and on top the co-simulation (:mod:`cosim`: the
plant layer, the CNC, commissioning, the machine types, the command line). A layer imports
only the layers below it:

(a) no module of ``drivers/`` or ``fmus/`` imports :mod:`cosim`;
(b) ``fmus/`` imports neither :mod:`drivers` nor :mod:`cosim`;
(c) no two modules import each other, directly or through others (no import cycle).

Stand-alone scripts kept beside data (a folder without ``__init__.py``, e.g. the
generators of ``fmus/<plant>/reference/``) are tools on top of every layer: (a) and (b)
leave them out. Every ``import x`` and ``from x import y`` counts, at module level and inside functions or
classes; relative imports are resolved against the importing module. ``from pkg import
name`` depends on the module ``pkg.name`` when that module exists, else on ``pkg``. A
package's ``__init__`` that runs when one of its submodules is imported is not counted as
a dependency of the importer (otherwise every package that re-exports its submodules would
be a cycle).

Imports under ``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``) never run: they count for
(a) and (b), which are about what a layer may know of, but not for the cycles of (c).

``benchmarks/import_graph.py`` prints the same graph, aggregated per subpackage, for a note.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

#: Repository root (this file is tests/test_layers.py).
ROOT = Path(__file__).resolve().parents[1]
#: Top-level packages whose modules form the graph.
PACKAGES: tuple[str, ...] = ("cosim", "drivers", "fmus")


@dataclass(frozen=True)
class Import:
    """One import statement's dependency on a module of :data:`PACKAGES`.

    Attributes
    ----------
    source : str
        Dotted name of the importing module (``cosim.cnc.dbc``).
    target : str
        Dotted name of the imported module (the longest prefix that is a module of the
        tree, so ``from cosim.clock import TickClock`` gives ``cosim.clock``).
    path : Path
        File of the importing module.
    line : int
        Line number of the statement.
    type_checking : bool
        The statement sits under ``if TYPE_CHECKING:`` and never runs.
    """

    source: str
    target: str
    path: Path
    line: int
    type_checking: bool

    def where(self, root: Path) -> str:
        """``file:line`` relative to ``root``."""
        try:
            rel = self.path.relative_to(root)
        except ValueError:
            rel = self.path
        return f"{rel}:{self.line}"


def module_name(path: Path, root: Path) -> str:
    """Dotted module name of a source file (``pkg/__init__.py`` is ``pkg``)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def source_files(root: Path, packages: Iterable[str] = PACKAGES) -> dict[str, Path]:
    """Every ``.py`` file under the packages of ``root``, by module name."""
    files: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            files[module_name(path, root)] = path
    return files


def _is_type_checking(test: ast.expr) -> bool:
    if isinstance(test, ast.Name):
        return test.id == "TYPE_CHECKING"
    return isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"


def _statements(tree: ast.AST) -> Iterator[tuple[ast.Import | ast.ImportFrom, bool]]:
    """Every import statement in ``tree`` (functions and classes included), with a flag
    telling whether it sits under ``if TYPE_CHECKING:``."""
    stack: list[tuple[ast.AST, bool]] = [(tree, False)]
    while stack:
        node, guarded = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node, guarded
            continue
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend((child, True) for child in node.body)
            stack.extend((child, guarded) for child in node.orelse)
            continue
        stack.extend((child, guarded) for child in ast.iter_child_nodes(node))


def _known(name: str, modules: set[str]) -> str | None:
    """The longest prefix of ``name`` that is a module of the tree."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in modules:
            return candidate
        parts.pop()
    return None


def _resolve_relative(module: str, is_package: bool, level: int, name: str | None) -> str:
    package = module.split(".") if is_package else module.split(".")[:-1]
    if level > 1:
        package = package[: len(package) - (level - 1)]
    return ".".join([*package, name] if name else package)


def collect_imports(root: Path = ROOT, packages: Iterable[str] = PACKAGES) -> list[Import]:
    """Parse every module under ``root``'s packages and list its imports of the tree.

    Parameters
    ----------
    root : Path
        Repository root holding the package folders.
    packages : iterable of str
        Top-level package folders to read.

    Returns
    -------
    list of Import
        One entry per (statement, imported module of the tree), in file order; imports of
        other libraries are left out.
    """
    files = source_files(root, packages)
    modules = set(files)
    tops = set(packages)
    found: list[Import] = []
    for module, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        for node, guarded in _statements(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                base = node.module or ""
                if node.level:
                    base = _resolve_relative(module, is_package, node.level, node.module)
                names = [f"{base}.{alias.name}" if base else alias.name for alias in node.names]
                if not any(n in modules for n in names):
                    names = [base]
            for name in names:
                if name.split(".")[0] not in tops:
                    continue
                target = _known(name, modules) or name
                if target != module:
                    found.append(Import(module, target, path, node.lineno, guarded))
    found.sort(key=lambda imp: (str(imp.path), imp.line, imp.target))
    return found


def strongly_connected(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative).

    Returns
    -------
    list of list of str
        Each component's modules, sorted; components sorted by their first module.
    """
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    counter = 0
    nodes = sorted(set(edges) | {t for ts in edges.values() for t in ts})
    for start in nodes:
        if start in index:
            continue
        work: list[tuple[str, Iterator[str]]] = [(start, iter(sorted(edges.get(start, ()))))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component: list[str] = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(sorted(component))
    return sorted(components)


def shortest_cycle(component: list[str], edges: dict[str, set[str]]) -> list[str]:
    """One shortest cycle through the first module of ``component`` (breadth first),
    as the list of modules with the first repeated at the end."""
    members = set(component)
    start = component[0]
    parent: dict[str, str] = {}
    queue = [start]
    for node in queue:
        for child in sorted(edges.get(node, ())):
            if child not in members:
                continue
            if child == start:
                path = [node]
                while path[-1] != start:
                    path.append(parent[path[-1]])
                return [*reversed(path), start]
            if child not in parent:
                parent[child] = node
                queue.append(child)
    return [start]


def runtime_edges(imports: Iterable[Import]) -> dict[str, set[str]]:
    """Module -> modules it imports when it runs (``TYPE_CHECKING`` imports left out)."""
    edges: dict[str, set[str]] = defaultdict(set)
    for imp in imports:
        if not imp.type_checking:
            edges[imp.source].add(imp.target)
    return dict(edges)


def cycle_report(imports: list[Import], root: Path = ROOT) -> list[str]:
    """One paragraph per import cycle: its modules, a shortest cycle, and the statements
    (``file:line``) of the imports between its modules."""
    edges = runtime_edges(imports)
    paragraphs = []
    for component in strongly_connected(edges):
        members = set(component)
        lines = [f"cycle of {len(component)} modules: {', '.join(component)}",
                 f"  e.g. {' -> '.join(shortest_cycle(component, edges))}"]  # fmt: skip
        for imp in imports:
            if not imp.type_checking and imp.source in members and imp.target in members:
                lines.append(f"  {imp.where(root)}: {imp.source} imports {imp.target}")
        paragraphs.append("\n".join(lines))
    return paragraphs


def in_package(path: Path, root: Path = ROOT) -> bool:
    """True when ``path`` is a module of a package (every folder from the top-level package
    down to it has an ``__init__.py``); False for a stand-alone script kept beside data, such
    as ``fmus/<plant>/reference/make_reference.py``, which regenerates a plant's reference
    results with the whole tool and is never imported."""
    rel = path.resolve().relative_to(root.resolve())
    folder = root
    for part in rel.parts[:-1]:
        folder = folder / part
        if not (folder / "__init__.py").is_file():
            return False
    return True


def layer_violations(imports: Iterable[Import], root: Path = ROOT) -> list[str]:
    """Imports of package modules that break rules (a) and (b) of the module docstring, as
    messages (stand-alone scripts, :func:`in_package`, are tools on top of every layer)."""
    forbidden = {"drivers": {"cosim"}, "fmus": {"cosim", "drivers"}}
    out = []
    for imp in imports:
        if not in_package(imp.path, root):
            continue
        banned = forbidden.get(imp.source.split(".")[0], set())
        if imp.target.split(".")[0] in banned:
            guard = " (under TYPE_CHECKING)" if imp.type_checking else ""
            out.append(f"{imp.where(root)}: {imp.source} imports {imp.target}{guard}")
    return out


# ====================================================================== tests


@pytest.fixture(scope="module")
def imports() -> list[Import]:
    return collect_imports(ROOT)


def test_the_parser_sees_every_kind_of_import(tmp_path: Path) -> None:
    pkg = tmp_path / "cosim"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "import cosim.b\n"
        "from . import c\n"
        "from .sub import d as dd\n"
        "if TYPE_CHECKING:\n"
        "    from cosim.sub.d import Thing\n"
        "def f():\n"
        "    from cosim.b import name\n"
    )
    for name in ("b", "c"):
        (pkg / f"{name}.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "d.py").write_text("from .. import a\nfrom ..c import x\n")
    found = collect_imports(tmp_path, ("cosim",))
    got = {(i.source, i.target, i.line, i.type_checking) for i in found}
    assert got == {
        ("cosim.a", "cosim.b", 2, False),
        ("cosim.a", "cosim.c", 3, False),
        ("cosim.a", "cosim.sub.d", 4, False),
        ("cosim.a", "cosim.sub.d", 6, True),
        ("cosim.a", "cosim.b", 8, False),
        ("cosim.sub.d", "cosim.a", 1, False),
        ("cosim.sub.d", "cosim.c", 2, False),
    }
    # a -> d -> a is a cycle; the TYPE_CHECKING import alone would not make one
    report = cycle_report(found, tmp_path)
    assert len(report) == 1 and "cosim.a, cosim.sub.d" in report[0]


def test_drivers_do_not_import_cosim(imports: list[Import]) -> None:
    """(a): the protocol and the drive know nothing of the co-simulation."""
    bad = layer_violations(i for i in imports if i.source.split(".")[0] == "drivers")
    assert not bad, "drivers/ imports against the layering:\n" + "\n".join(bad)


def test_fmus_import_neither_drivers_nor_cosim(imports: list[Import]) -> None:
    """(b): the FMU build (and every script under fmus/) knows nothing of the drives or
    the co-simulation."""
    bad = layer_violations(i for i in imports if i.source.split(".")[0] == "fmus")
    assert not bad, "fmus/ imports against the layering:\n" + "\n".join(bad)


def test_no_import_cycles(imports: list[Import]) -> None:
    """(c): the module graph (runtime imports, TYPE_CHECKING left out) has no cycle."""
    report = cycle_report(imports)
    assert not report, f"{len(report)} import cycles:\n\n" + "\n\n".join(report)


def test_only_stand_alone_scripts_are_left_out_of_the_layer_rules() -> None:
    assert in_package(ROOT / "cosim" / "machines" / "registry.py")
    assert in_package(ROOT / "fmus" / "build.py")
    assert not in_package(ROOT / "fmus" / "rackpinion" / "reference" / "make_reference.py")
