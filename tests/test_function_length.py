"""No function or method of the command line (rimppl/cli/) or the TabRIM protocol
(rimppl/tabrim/protocol/) is longer than 60 lines: a longer one does several things and is
split into named steps. Lines are counted from the ``def`` to the last line of the body
(decorators, docstring and comments included), from the source's syntax tree."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("rimppl/cli", "rimppl/tabrim/protocol")
LIMIT = 60


def _lengths(source: str):
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            yield node.name, node.lineno, node.end_lineno - first + 1


def test_the_line_count_is_def_to_last_line():
    source = (
        "def f(x):\n    y = x\n\n    return y\n\n"
        "class C:\n    @staticmethod\n    def g():\n        pass\n"
    )
    assert sorted(n for *_, n in _lengths(source)) == [3, 4]


def test_no_function_in_the_cli_or_the_protocol_is_over_60_lines():
    files = [p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))]
    assert len(files) > 10  # the scan sees the packages
    long = [
        f"{path.relative_to(ROOT)}:{line} {name} ({n} lines)"
        for path in files
        for name, line, n in _lengths(path.read_text())
        if n > LIMIT
    ]
    assert not long, "split these into named steps: " + "; ".join(long)
