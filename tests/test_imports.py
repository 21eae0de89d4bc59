"""The import graph of the library modules has no circle: no module reaches itself through
others, function-level imports included (a circle hidden inside a function still couples the
two modules). Read from the source with ``ast``; nothing is imported."""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {
    "ycb_tools": ROOT / "data" / "ycb_tools",
    "ycb_eval": ROOT / "eval",
    "symmetrynet": ROOT / "symmetrynet",
    "densefusion_sym": ROOT / "densefusion_sym",
}


def _modules() -> dict[str, Path]:
    out = {}
    for package, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = path.relative_to(folder).with_suffix("").parts
            out[".".join((package, *parts)).removesuffix(".__init__")] = path
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the library modules it imports (absolute imports, anywhere in the file)."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets.add(node.module)
                targets.update(f"{node.module}.{alias.name}" for alias in node.names)
            elif isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
        graph[name] = {t for t in targets if t in modules and t != name}
    return graph


def test_the_graph_is_read():
    graph = import_graph()
    assert len(graph) > 50
    assert "symmetrynet.checkpoint" in graph["symmetrynet.predictor"]
    assert "ycb_tools.camera" in graph["symmetrynet.verify"]


def test_no_module_circle():
    try:
        order = list(graphlib.TopologicalSorter(import_graph()).static_order())
    except graphlib.CycleError as e:
        raise AssertionError(f"import circle: {' -> '.join(e.args[1])}") from None
    assert len(order) == len(import_graph())
