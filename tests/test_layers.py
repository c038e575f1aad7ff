"""The layer rule (README "Layout"): each layer imports only the layers below it.

language (rimppl/ top level, rimppl/interpreters/) < tasks < programs < models
< training (with evaluation), tabrim < cli

TabRIM's data (rimppl/tabrim/data/: tables, loaders, the noise protocol) is on the tasks
layer, below the conditional models that read its tables; the rest of rimppl/tabrim/ is above.

plus: programs import only the language; programs and models never import an interpreter
module directly (they use the language's public API); interpreters never import programs or
models; training (and evaluation) and tabrim do not import each other; benchmarks import
library code, never the CLI. Checked on every import statement of every module
(function-level imports included), so a lazy import cannot hide a violation.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LANGUAGE, TASKS, PROGRAMS, MODELS, TRAINING, TABRIM, CLI = range(7)
NAMES = ["language", "tasks", "programs", "models", "training", "tabrim", "cli"]


def unit(module: str) -> str:
    """The package a module belongs to for the layer rule (rimppl.tabrim.data is its own)."""
    parts = module.split(".")
    return ".".join(parts[:3] if parts[:3] == ["rimppl", "tabrim", "data"] else parts[:2])


def layer_of(module: str) -> int | None:
    """The layer of a dotted module name inside rimppl (None: not rimppl)."""
    parts = module.split(".")
    if parts[0] != "rimppl":
        return None
    if unit(module) == "rimppl.tabrim.data":
        return TASKS
    second = parts[1] if len(parts) > 1 else ""
    return {
        "tasks": TASKS,
        "programs": PROGRAMS,
        "models": MODELS,
        "training": TRAINING,
        "evaluation": TRAINING,  # evaluating a trained reasoner: training's layer
        "tabrim": TABRIM,
        "cli": CLI,
        "__main__": CLI,
    }.get(second, LANGUAGE)


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[0] in ("programs", "models"):
        parts = ["rimppl", *parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports(path: Path, module: str) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((node.lineno, target))
            # "from rimppl import interpreters" names a module too
            found += [(node.lineno, f"{target}.{a.name}") for a in node.names
                      if target in ("rimppl", "rimppl.models", "rimppl.tasks")]  # fmt: skip
    return found


def sources():
    for folder in ("rimppl", "programs", "models"):
        yield from sorted((ROOT / folder).rglob("*.py"))


def violation(src: str, dst: str) -> str | None:
    a, b = layer_of(src), layer_of(dst)
    if b is None or unit(dst) == unit(src):
        return None
    if b > a:
        return f"{NAMES[a]} imports {NAMES[b]}"
    if {a, b} == {TRAINING, TABRIM}:
        return "training and tabrim import each other"
    interpreter = dst.startswith("rimppl.interpreters")
    if a == PROGRAMS and b != LANGUAGE:
        return "programs import only the language"
    if a in (PROGRAMS, MODELS) and interpreter:
        return f"{NAMES[a]} import an interpreter module"
    if src.startswith("rimppl.interpreters") and b in (PROGRAMS, MODELS):
        return "interpreters import programs or models"
    return None


def test_every_import_respects_the_layer_rule():
    bad = []
    for path in sources():
        src = module_name(path)
        for line, dst in imports(path, src):
            why = violation(src, dst)
            if why:
                bad.append(f"{path.relative_to(ROOT)}:{line}: {src} -> {dst} ({why})")
    assert not bad, "\n".join(bad)


def test_benchmarks_import_library_code_not_the_cli():
    bad = []
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        for line, dst in imports(path, f"benchmarks.{path.stem}"):
            if layer_of(dst) == CLI:
                bad.append(f"{path.relative_to(ROOT)}:{line}: imports {dst}")
    assert not bad, "\n".join(bad)


def test_the_checker_catches_violations():
    assert violation("rimppl.tasks.sudoku.task", "rimppl.training.config")
    assert violation("rimppl.programs.simrim", "rimppl.models.trm")
    assert violation("rimppl.models.trm", "rimppl.interpreters.smc")
    assert violation("rimppl.interpreters.smc", "rimppl.models.trm")
    assert violation("rimppl.training.trainer", "rimppl.tabrim.machine")
    assert violation("rimppl.evaluation.particles", "rimppl.cli.eval")
    assert violation("rimppl.tabrim.machine", "rimppl.evaluation.particles")
    assert not violation("rimppl.training.trainer", "rimppl.evaluation.unroll")
    assert violation("rimppl.machine", "rimppl.tasks")
    assert not violation("rimppl.cli.train", "rimppl.training.trainer")
    assert not violation("rimppl.models.tabular.emission", "rimppl.tabrim.data.table")
    assert violation("rimppl.tabrim.data.table", "rimppl.tabrim.machine")  # data is below
    assert violation("rimppl.tabrim.data.sources", "rimppl.models.tabular.conditionals")
    assert not violation("rimppl.tabrim.protocol.seed", "rimppl.tabrim.data.table")


def test_every_package_is_installed():
    """Every folder with an __init__.py is in pyproject's package list (else a plain
    ``pip install`` would leave it out)."""
    text = (ROOT / "pyproject.toml").read_text()
    listed = text.split("packages = [", 1)[1].split("]", 1)[0]
    missing = []
    for init in sorted(p for f in ("rimppl", "programs", "models")
                       for p in (ROOT / f).rglob("__init__.py")):  # fmt: skip
        name = module_name(init)
        if f'"{name}"' not in listed:
            missing.append(name)
    assert not missing, f"add to pyproject.toml packages: {missing}"
