"""Only ``rimppl/_runtime.py`` touches Pyro's internals (``pyro.poutine.runtime`` and its
handler stack ``_PYRO_STACK``): a Pyro upgrade that moves them is fixed in one file."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNTIME = ROOT / "rimppl" / "_runtime.py"


def _touches(tree: ast.AST) -> list[int]:
    """Lines that import from pyro.poutine.runtime or name _PYRO_STACK."""
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            hit = (node.module or "").startswith("pyro.poutine.runtime")
        elif isinstance(node, ast.Import):
            hit = any(a.name.startswith("pyro.poutine.runtime") for a in node.names)
        elif isinstance(node, ast.Name):
            hit = node.id == "_PYRO_STACK"
        elif isinstance(node, ast.Attribute):
            hit = node.attr in ("_PYRO_STACK", "runtime") and "poutine" in ast.unparse(node)
        else:
            hit = False
        if hit:
            lines.append(node.lineno)
    return lines


def test_only_the_runtime_module_touches_pyro_internals():
    offenders = {}
    for package in ("rimppl", "models", "programs"):
        for path in sorted((ROOT / package).rglob("*.py")):
            if path != RUNTIME and (lines := _touches(ast.parse(path.read_text()))):
                offenders[str(path.relative_to(ROOT))] = lines
    assert not offenders, f"Pyro internals outside rimppl/_runtime.py: {offenders}"
    assert _touches(ast.parse(RUNTIME.read_text())), "the check no longer sees _runtime's use"
