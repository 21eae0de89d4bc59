"""The import graph of the library: one-way layers and no circle.

Layers, lowest first (a module may import its own layer and the ones below, never above):

1. ``data``: ``ycb_tools`` (files, registry, rendering, datasets; knows no network);
2. ``geometry``: ``symmetrynet.geometry`` and the ``symmetrynet`` package itself (whose
   ``__init__`` loads only the geometry);
3. ``metrics``: ``ycb_eval`` (pure metrics and reports);
4. ``engine``: ``symmetrynet.engine`` (what both trainers share; knows no model);
5. ``symmetrynet``: the rest of SymmetryNet;
6. ``densefusion_sym``;
7. ``entry``: the console-script modules of ``[project.scripts]``, which may reach across
   (but not into one another).

Read from the source with ``ast``; nothing is imported. Function-level imports count (a
circle hidden inside a function still couples the two modules), except the lazy re-exports in
a package ``__init__``'s module-level ``__getattr__`` (they run on first use of the name, not
on import). Importing ``a.b`` from outside package ``a`` also runs ``a/__init__.py``, so it
counts as importing ``a`` too.
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
ENTRY_MODULES = {"ycb_tools.cli", "ycb_eval.cli", "symmetrynet.cli", "densefusion_sym.cli"}
LAYERS = ("data", "geometry", "metrics", "engine", "symmetrynet", "densefusion_sym", "entry")


def layer(module: str) -> str:
    """The layer of a library module (see the module docstring)."""
    if module in ENTRY_MODULES:
        return "entry"
    package = module.split(".")[0]
    if module in ("symmetrynet", "symmetrynet.geometry"):
        return "geometry"
    if module == "symmetrynet.engine" or module.startswith("symmetrynet.engine."):
        return "engine"
    return {"ycb_tools": "data", "ycb_eval": "metrics"}.get(package, package)


def _lazy_nodes(tree: ast.Module) -> set[ast.AST]:
    """The nodes inside a module-level ``def __getattr__`` (lazy re-exports)."""
    lazy: set[ast.AST] = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name == "__getattr__":
            lazy.update(ast.walk(node))
    return lazy


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the library modules it imports (absolute imports, anywhere in the file), of
    ``modules`` (name -> source file, the ``library_modules`` fixture)."""
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        lazy = _lazy_nodes(tree) if path.name == "__init__.py" else set()
        targets: set[str] = set()
        for node in ast.walk(tree):
            if node in lazy:
                continue
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets.add(node.module)
                targets.update(f"{node.module}.{alias.name}" for alias in node.names)
            elif isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
        own = name.split(".")[0]
        for target in list(targets):  # a package's __init__ runs on its first import
            parts = target.split(".")
            if parts[0] != own:
                targets.update(".".join(parts[:k]) for k in range(1, len(parts)))
        graph[name] = {t for t in targets if t in modules and t != name}
    return graph


def upward_arrows(graph: dict[str, set[str]]) -> list[str]:
    """Each import from a lower layer into a higher one, or between entry modules."""
    rank = {name: i for i, name in enumerate(LAYERS)}
    bad = []
    for module, targets in sorted(graph.items()):
        for target in sorted(targets):
            up = rank[layer(target)] > rank[layer(module)]
            across = layer(module) == layer(target) == "entry"
            if up or across:
                bad.append(f"{module} ({layer(module)}) -> {target} ({layer(target)})")
    return bad


@pytest.fixture(scope="module")
def graph(library_modules) -> dict[str, set[str]]:
    return import_graph(library_modules)


def test_the_graph_is_read(graph):
    assert len(graph) > 50
    assert "symmetrynet.engine.checkpoint" in graph["symmetrynet.predictor"]
    assert "ycb_tools.camera" in graph["symmetrynet.verify"]
    assert "symmetrynet" in graph["ycb_eval.symmetry_eval"]  # through symmetrynet.geometry


def test_the_entry_modules_are_the_console_scripts():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert {target.split(":")[0] for target in scripts.values()} == ENTRY_MODULES


def test_the_layer_rule_catches_an_upward_import():
    graph = {"ycb_tools.reader": {"symmetrynet.model"}, "symmetrynet.model": set()}
    assert upward_arrows(graph) == ["ycb_tools.reader (data) -> symmetrynet.model (symmetrynet)"]
    assert upward_arrows({"symmetrynet.cli": {"ycb_tools.cli"}})  # entry into entry
    assert not upward_arrows({"ycb_eval.cli": {"densefusion_sym.estimator"}})


def test_no_import_goes_up_a_layer(graph):
    bad = upward_arrows(graph)
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_no_module_circle(graph):
    try:
        order = list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as e:
        raise AssertionError(f"import circle: {' -> '.join(e.args[1])}") from None
    assert len(order) == len(graph)


def test_no_package_circle_below_the_entry_modules(graph):
    packages: dict[str, set[str]] = {}
    for module, targets in graph.items():
        if layer(module) == "entry":
            continue
        # symmetrynet.geometry sits below ycb_eval: a layer of its own, not the package
        source = "geometry" if layer(module) == "geometry" else module.split(".")[0]
        for target in targets:
            sink = "geometry" if layer(target) == "geometry" else target.split(".")[0]
            if sink != source:
                packages.setdefault(source, set()).add(sink)
    try:
        graphlib.TopologicalSorter(packages).prepare()
    except graphlib.CycleError as e:
        raise AssertionError(f"package circle: {' -> '.join(e.args[1])}") from None
