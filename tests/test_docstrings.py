"""Every public function of the library that takes or returns arrays (``torch.Tensor`` or
``np.ndarray`` in its annotations) states their shapes in its docstring, in one notation:
parenthesised sizes such as ``(B, N, 3)``, ``(3, 3)``, ``(N,)`` or ``(..., 3)``."""

from __future__ import annotations

import ast
import re
from pathlib import Path

_SIZE = r"(?:\.\.\.|[A-Za-z_]\w*(?:\(\w+\))?(?: ?[-+*/] ?\w+)?|[0-9]+)"
SHAPE = re.compile(rf"\({_SIZE}\s*,(?:\s*{_SIZE}\s*,)*(?:\s*{_SIZE})?\s*\)|shape \(\)")
"""A size is a name (``N``, ``Kr``, ``num``, ``len(items)``, ``N - 1``), a number or ``...``;
a shape is two or more sizes between parentheses, or one with a trailing comma: ``(N,)``;
a scalar tensor is "shape ()"."""
ARRAY = re.compile(r"\b(Tensor|ndarray)\b")


def _overload(node: ast.FunctionDef) -> bool:
    return any(ast.unparse(d).endswith("overload") for d in node.decorator_list)


def _public_functions(tree: ast.Module):
    """Module-level functions and the methods of module-level classes, not ``_private`` and
    not the ``@overload`` signatures (the implementation holds the docstring)."""
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and not _overload(node):
            yield node.name, node
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for item in node.body:
                if isinstance(item, ast.FunctionDef) and not _overload(item):
                    yield f"{node.name}.{item.name}", item


def _takes_arrays(node: ast.FunctionDef) -> bool:
    args = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
    notes = [ast.unparse(a.annotation) for a in args if a.annotation is not None]
    if node.returns is not None:
        notes.append(ast.unparse(node.returns))
    return any(ARRAY.search(n) for n in notes)


def missing_shapes(modules: dict[str, Path]) -> list[str]:
    """The public array functions of ``modules`` (name -> source) without a shape."""
    out = []
    for module, path in sorted(modules.items()):
        for name, node in _public_functions(ast.parse(path.read_text())):
            if name.split(".")[-1].startswith("_") or not _takes_arrays(node):
                continue
            if not SHAPE.search(ast.get_docstring(node) or ""):
                out.append(f"{module}.{name} ({path.name}:{node.lineno})")
    return out


def test_the_notation_is_recognised():
    for text in ("(B, N, 3)", "(3, 3)", "(N,)", "(..., 3)", "(len(items),)", "shape ()"):
        assert SHAPE.search(text), text
    for text in ("(metres)", "(see below)", "()", "(N)"):
        assert not SHAPE.search(text), text


def test_every_public_array_function_states_its_shapes(library_modules):
    missing = missing_shapes(library_modules)
    assert not missing, "no shapes in the docstring of:\n" + "\n".join(missing)
