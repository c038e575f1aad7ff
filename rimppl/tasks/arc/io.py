"""Readers for ARC task sets: one JSON file per task (ARC-AGI-1, ARC-AGI-2), the combined
Kaggle layout (one challenges file and one solutions file: ConceptARC, ARC Prize), and
``arckit`` task sets.

A task file reads ``{"train": [{"input": grid, "output": grid}, ...], "test": [{"input": grid,
"output": grid}, ...]}``; a grid is a list of 1..30 rows of equally many (1..30) integers 0-9.
The Kaggle layout splits a set in two: challenges ``{task_id: {"train": [...], "test":
[{"input": grid}, ...]}}`` and solutions ``{task_id: [output grid of each test input]}``.

Everything malformed raises :class:`ARCFormatError` naming the file and the task: text that
is not UTF-8, bad JSON, ragged or empty grids, grids over 30x30, cells that are not integers
or lie outside 0-9 (however large: the range is checked before any conversion), a test input
with no solution where one is needed, a solutions file that disagrees with its challenges
file. A test output is ``None`` where it is unknown and not needed.

>>> import json, os, tempfile
>>> folder = tempfile.mkdtemp()
>>> task = {"train": [{"input": [[1, 0]], "output": [[0, 1]]}], "test": [{"input": [[2, 0]]}]}
>>> _ = open(os.path.join(folder, "flip.json"), "w").write(json.dumps(task))
>>> subset = load_task_dir(folder, need_solutions=False)
>>> subset.counts, subset.puzzles[0].test[0].output is None
((1, 1, 1), True)
>>> load_task_dir(folder)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
rimppl.tasks.arc.io.ARCFormatError: .../flip.json: task flip: test input 0 has no output ...
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np

from rimppl.tasks.base import TaskError

MAX_SIDE = 30  # ARC grids have 1..30 rows and columns
NUM_COLOURS = 10


class ARCFormatError(TaskError):
    """A malformed ARC file or task (the message names the file, the task and the fix)."""


@dataclass(frozen=True, eq=False)
class Pair:
    """One example: an input grid and its output, (h, w) uint8 colours 0..9.

    ``output`` is None for a test input whose solution is not known.
    """

    input: np.ndarray
    output: np.ndarray | None


@dataclass(frozen=True, eq=False)
class Puzzle:
    """One ARC task: its demonstration pairs (``train``) and test pairs, and where it came from."""

    id: str
    train: tuple[Pair, ...]
    test: tuple[Pair, ...]
    source: str

    def grids(self) -> list[np.ndarray]:
        """Every known grid: demonstration inputs and outputs, test inputs, known test outputs."""
        pairs = self.train + self.test
        return [g for p in pairs for g in (p.input, p.output) if g is not None]


@dataclass(frozen=True, eq=False)
class Subset:
    """A named set of puzzles read from ``source``."""

    name: str
    puzzles: tuple[Puzzle, ...]
    source: str

    @property
    def counts(self) -> tuple[int, int, int]:
        """(tasks, demonstration pairs, test inputs)."""
        ps = self.puzzles
        return len(ps), sum(len(p.train) for p in ps), sum(len(p.test) for p in ps)

    @property
    def has_solutions(self) -> bool:
        return all(t.output is not None for p in self.puzzles for t in p.test)

    def __len__(self) -> int:
        return len(self.puzzles)


# ---------------------------------------------------------------- grids and pairs


def parse_grid(value: Any, where: str) -> np.ndarray:
    """A validated (h, w) uint8 grid from JSON rows; ``where`` prefixes every error message."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
        raise ARCFormatError(f"{where}: a grid must be a non-empty list of rows: {_show(value)}")
    widths = sorted({len(r) for r in value})
    if len(widths) > 1:
        raise ARCFormatError(f"{where}: ragged grid: its rows have lengths {widths}")
    h, w = len(value), widths[0]
    if w == 0:
        raise ARCFormatError(f"{where}: empty grid ({h} rows of no cells)")
    if h > MAX_SIDE or w > MAX_SIDE:
        raise ARCFormatError(f"{where}: {h}x{w} grid exceeds ARC's {MAX_SIDE}x{MAX_SIDE}")
    kinds = set(map(type, chain.from_iterable(value)))
    if kinds != {int}:  # bool is not int here: type() is exact
        bad = sorted(k.__name__ for k in kinds - {int})
        raise ARCFormatError(f"{where}: cells must be integers 0-9, found {', '.join(bad)}")
    # the range is checked on the Python ints, before any fixed-width conversion: a cell of
    # 10**30 must be named as a colour outside 0-9, not overflow int64
    cells = ((r, c, v) for r, row in enumerate(value) for c, v in enumerate(row))
    outside = next(((r, c, v) for r, c, v in cells if not 0 <= v < NUM_COLOURS), None)
    if outside is not None:
        r, c, v = outside
        raise ARCFormatError(f"{where}: colour {_show(v)} at row {r}, column {c} is outside 0-9")
    return np.array(value, dtype=np.uint8)


def _show(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, np.ndarray) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _pairs(
    entries: Any, where: str, kind: str, need_outputs: bool, fix: str = ""
) -> tuple[Pair, ...]:
    """The ``kind`` ("train" or "test") pairs of one task; ``fix`` says where a missing test
    output belongs."""
    if not isinstance(entries, list) or (kind == "test" and not entries):
        raise ARCFormatError(f"{where}: '{kind}' must be a non-empty list of pairs")
    if kind == "train" and not entries:
        raise ARCFormatError(f"{where}: the task has no demonstration ('train') pairs")
    label = "demonstration pair" if kind == "train" else "test input"
    out = []
    for i, entry in enumerate(entries):
        at = f"{where}: {label} {i}"
        if not isinstance(entry, dict) or "input" not in entry:
            raise ARCFormatError(f"{at}: expected an object with an 'input' grid")
        output = entry.get("output")
        if output is None and kind == "train":
            raise ARCFormatError(f"{at} has no output: every demonstration needs one")
        if output is None and need_outputs:
            raise ARCFormatError(
                f"{at} has no output (a solution is needed here: test pairs of a training "
                f"subset are training data); {fix or 'give its output'}, or use the subset "
                "only as the test set"
            )
        out.append(
            Pair(
                parse_grid(entry["input"], f"{at} input"),
                None if output is None else parse_grid(output, f"{at} output"),
            )
        )
    return tuple(out)


def parse_task(
    data: Any, task_id: str, source: str, need_solutions: bool = True, fix: str = ""
) -> Puzzle:
    """A :class:`Puzzle` from one task's JSON object ({"train": [...], "test": [...]});
    ``fix`` says where a missing test output belongs."""
    where = f"{source}: task {task_id}"
    if not isinstance(data, dict) or "train" not in data or "test" not in data:
        missing = [k for k in ("train", "test") if k not in data] if isinstance(data, dict) else []
        what = f"no {' and no '.join(repr(k) for k in missing)} key" if missing else _show(data)
        raise ARCFormatError(
            f"{where}: expected an object with 'train' and 'test' lists of {{'input', 'output'}} "
            f"pairs, got {what}"
        )
    train = _pairs(data["train"], where, "train", need_outputs=True)
    test = _pairs(data["test"], where, "test", need_outputs=need_solutions, fix=fix)
    return Puzzle(task_id, train, test, source)


# ---------------------------------------------------------------- JSON files


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict:
    keys = [k for k, _ in pairs]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise _DuplicateKey(dup)
    return dict(pairs)


class _DuplicateKey(Exception):
    pass


def read_json(path: Path, task: str | None = None) -> Any:
    """Parse ``path``; errors name the file and the task (for a combined file: the task whose
    text holds the error)."""
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ARCFormatError(f"{path}: cannot read the file ({err.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        before = raw[: err.start].decode("utf-8-sig")  # valid up to the bad byte
        near = task or _task_near(before, len(before))
        line, column = before.count("\n") + 1, len(before) - before.rfind("\n")
        raise ARCFormatError(
            f"{path}: task {near}: is not UTF-8 text (byte {raw[err.start]:#04x} at line {line}, "
            f"column {column}: {err.reason}): save the file as UTF-8"
        ) from None
    try:
        return json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as err:
        near = task or _task_near(text, err.pos)
        raise ARCFormatError(
            f"{path}: task {near}: malformed JSON at line {err.lineno}, column {err.colno}: "
            f"{err.msg}"
        ) from None
    except _DuplicateKey as dup:
        raise ARCFormatError(
            f"{path}: task {task or dup.args[0]}: the key {dup.args[0]!r} appears twice"
        ) from None


_TASK_KEY = re.compile(r'"([^"\\]+)"\s*:\s*[\{\[]\s*(?:"(?:train|test)"|\[)')


def _task_near(text: str, pos: int) -> str:
    """The id of the last task that starts before ``pos`` in a combined file, if any."""
    found = [m.group(1) for m in _TASK_KEY.finditer(text, 0, pos)]
    found = [f for f in found if f not in ("train", "test", "input", "output")]
    return f"{found[-1]} (near)" if found else "(unknown: the error precedes every task)"


def load_task_file(path: str | Path, need_solutions: bool = True) -> Puzzle:
    """One task from its own JSON file (the task id is the file name without ``.json``)."""
    path = Path(path)
    fix = "add the output to the test pair in the file"
    return parse_task(read_json(path, path.stem), path.stem, str(path), need_solutions, fix)


def load_task_dir(
    directory: str | Path, name: str | None = None, need_solutions: bool = True
) -> Subset:
    """Every ``*.json`` task of ``directory``, in id order (ARC-AGI-1/2's ``data/training``).

    Where a listing ``<directory>.txt`` sits beside the folder (ARC-AGI-2's ``training.txt``),
    it must name exactly the tasks of the folder.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise ARCFormatError(f"{directory}: no such folder of ARC task files")
    files = sorted(directory.glob("*.json"))
    if not files:
        raise ARCFormatError(
            f"{directory}: the folder holds no *.json task files: give a folder of ARC tasks, "
            "one <task id>.json each (ARC-AGI's data/training), or a *_challenges.json file"
        )
    listing = directory.with_suffix(".txt")
    if listing.is_file():
        listed = {line.strip() for line in listing.read_text().splitlines() if line.strip()}
        found = {f.stem for f in files}
        if listed != found:
            extra, missing = sorted(listed - found), sorted(found - listed)
            raise ARCFormatError(
                f"{listing}: task {(extra or missing)[0]}: the listing disagrees with the "
                f"folder ({len(extra)} listed without a file, {len(missing)} files unlisted)"
            )
    puzzles = tuple(load_task_file(f, need_solutions) for f in files)
    return Subset(name or directory.name, puzzles, str(directory))


def solutions_path(challenges: Path) -> Path:
    """``arc-agi_X_challenges.json`` -> ``arc-agi_X_solutions.json`` (the Kaggle naming)."""
    return challenges.with_name(challenges.name.replace("challenges", "solutions"))


def load_challenges(
    challenges: str | Path,
    solutions: str | Path | None = None,
    name: str | None = None,
    need_solutions: bool = True,
) -> Subset:
    """A combined challenges file and its solutions file (by default the file named like the
    challenges with ``solutions`` for ``challenges``; without one, test outputs are unknown).

    The two must agree: the same task ids, one solution per test input.
    """
    challenges = Path(challenges)
    tasks = read_json(challenges)
    if not isinstance(tasks, dict) or not tasks:
        raise ARCFormatError(f"{challenges}: task (none): expected an object of task id -> task")
    if solutions is None and solutions_path(challenges) != challenges:
        candidate = solutions_path(challenges)
        solutions = candidate if candidate.is_file() else None
    answers = None
    if solutions is not None:
        solutions = Path(solutions)
        answers = read_json(solutions)
        if not isinstance(answers, dict):
            raise ARCFormatError(f"{solutions}: task (none): expected task id -> output grids")
        extra = sorted(set(answers) - set(tasks))
        missing = sorted(set(tasks) - set(answers))
        if extra or missing:
            which = extra[0] if extra else missing[0]
            raise ARCFormatError(
                f"{solutions}: task {which}: the solutions disagree with {challenges.name} "
                f"({len(extra)} tasks without a challenge, {len(missing)} without solutions)"
            )
    fix = ""
    if answers is None:  # where the solutions file would have been found
        expected = solutions_path(challenges)
        fix = (
            f"put its solutions file beside it as {expected.name}"
            if expected != challenges
            else "name it <set>_challenges.json and put <set>_solutions.json beside it "
            "(the Kaggle naming, how the solutions file is found)"
        )
    puzzles = []
    for task_id in sorted(tasks):
        data = tasks[task_id]
        if answers is not None:
            data = _with_solutions(data, answers[task_id], task_id, challenges, solutions)
        puzzles.append(parse_task(data, task_id, str(challenges), need_solutions, fix))
    name = name or challenges.stem.replace("_challenges", "")
    return Subset(name, tuple(puzzles), str(challenges))


def _with_solutions(data: Any, outputs: Any, task_id: str, challenges: Path, solutions: Path):
    """The task object with each test input's output taken from the solutions file."""
    where = f"{solutions}: task {task_id}"
    if not isinstance(data, dict) or not isinstance(data.get("test"), list):
        return data  # parse_task reports the malformed challenge
    tests = data["test"]
    if not isinstance(outputs, list) or len(outputs) != len(tests):
        got = len(outputs) if isinstance(outputs, list) else _show(outputs)
        raise ARCFormatError(
            f"{where}: {got} solutions for the {len(tests)} test inputs of {challenges.name}"
        )
    merged = []
    for i, (entry, output) in enumerate(zip(tests, outputs, strict=True)):
        if not isinstance(entry, dict):
            return data
        inline = entry.get("output")
        if inline is not None and inline != output:
            raise ARCFormatError(
                f"{where}: solution {i} disagrees with the output given in {challenges.name}"
            )
        parse_grid(output, f"{where}: solution {i}")
        merged.append({**entry, "output": output})
    return {**data, "test": merged}


# ---------------------------------------------------------------- arckit


def load_arckit(
    version: str = "arcagi", which: str = "train", module: Any = None, name: str | None = None
) -> Subset:
    """A task set of the ``arckit`` package: ``arckit.load_data(version)`` gives (train, eval)
    task sets whose tasks hold ``id``, ``train`` and ``test`` lists of (input, output) arrays.

    ``module`` stands in for the package (tests pass a fake one).
    """
    if which not in ("train", "eval"):
        raise ARCFormatError(f"arckit:{version}: task set must be 'train' or 'eval', got {which!r}")
    if module is None:
        try:
            import arckit as module  # noqa: PLC0415 - optional, imported on use
        except ImportError:
            raise ARCFormatError(
                f"arckit:{version}/{which}: the arckit package is not installed: pip install arckit"
            ) from None
    source = f"arckit:{version}/{which}"
    try:
        train_set, eval_set = module.load_data(version)
    except (ValueError, KeyError) as err:
        raise ARCFormatError(f"{source}: task (none): arckit cannot load it: {err}") from None
    puzzles = []
    for task in train_set if which == "train" else eval_set:
        data = {
            "train": [{"input": i, "output": o} for i, o in task.train],
            "test": [{"input": i, "output": o} for i, o in task.test],
        }
        puzzles.append(parse_task(data, str(task.id), source))
    puzzles.sort(key=lambda p: p.id)
    return Subset(name or source, tuple(puzzles), source)
