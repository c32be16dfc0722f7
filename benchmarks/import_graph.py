"""Print the import graph of cosim/, drivers/ and fmus/ per subpackage, and its cycles.

The source is read with :mod:`ast` by the checker of ``tests/test_layers.py`` (same rules:
module- and function-level imports, relative imports resolved, ``TYPE_CHECKING`` imports
left out of the cycles). Printed:

1. the edges between *units* with their statement counts, where a unit is a subpackage
   (``cosim.cnc``, ``cosim.commissioning``, ...) or a top-level module (``cosim.plant``,
   ``drivers.virtual_drive``, ...); ``TYPE_CHECKING``-only edges are marked;
2. the cycles between units (strongly connected components of the unit graph);
3. the cycles between modules, with the statements (``file:line``) that close them.

Run from the repository root (``--root`` reads another checkout, e.g. an exported tree)::

    .venv/bin/python benchmarks/import_graph.py [--root PATH] [--modules]
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from collections import Counter
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[1]


def _checker() -> ModuleType:
    """``tests/test_layers.py`` as a module (it holds the parser and the cycle search)."""
    path = REPO / "tests" / "test_layers.py"
    spec = importlib.util.spec_from_file_location("_layers_checker", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


def unit_of(module: str) -> str:
    """The unit of a module: its subpackage below the top level, or the module itself.

    ``cosim.cnc.dbc`` -> ``cosim.cnc``; ``cosim.plant`` -> ``cosim.plant``; ``cosim`` (the
    top-level ``__init__``) -> ``cosim``.
    """
    return ".".join(module.split(".")[:2])


def main(argv: list[str] | None = None) -> int:
    """Print the graph and the cycles; the exit status is 1 when there are cycles."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=REPO, help="repository root to read")
    parser.add_argument("--modules", action="store_true",
                        help="also print every module-level edge")  # fmt: skip
    args = parser.parse_args(argv)
    checker = _checker()
    root = args.root.resolve()
    imports = checker.collect_imports(root)
    files = checker.source_files(root)

    counts: Counter[tuple[str, str]] = Counter()
    runtime: Counter[tuple[str, str]] = Counter()
    for imp in imports:
        a, b = unit_of(imp.source), unit_of(imp.target)
        if a != b:
            counts[a, b] += 1
            if not imp.type_checking:
                runtime[a, b] += 1
    print(f"import graph of {root} ({len(files)} modules, {len(imports)} imports)\n")
    print("unit edges (statements; 'TYPE_CHECKING only' never runs):")
    for (a, b), n in sorted(counts.items()):
        note = "" if runtime[a, b] else "  (TYPE_CHECKING only)"
        print(f"  {a:<32} -> {b:<32} {n:3d}{note}")

    unit_edges: dict[str, set[str]] = {}
    for a, b in runtime:
        unit_edges.setdefault(a, set()).add(b)
    unit_cycles = checker.strongly_connected(unit_edges)
    print(f"\ncycles between units: {len(unit_cycles)}")
    for component in unit_cycles:
        path = " -> ".join(checker.shortest_cycle(component, unit_edges))
        print(f"  {', '.join(component)}\n    e.g. {path}")

    if args.modules:
        print("\nmodule edges:")
        for imp in imports:
            flag = "  (TYPE_CHECKING)" if imp.type_checking else ""
            print(f"  {imp.where(root)}: {imp.source} -> {imp.target}{flag}")

    report = checker.cycle_report(imports, root)
    print(f"\ncycles between modules: {len(report)}")
    for paragraph in report:
        print(paragraph)
    violations = checker.layer_violations(imports, root)
    print(f"\nimports against the layering: {len(violations)}")
    for line in violations:
        print(f"  {line}")
    return 1 if report or violations else 0


if __name__ == "__main__":
    raise SystemExit(main())
