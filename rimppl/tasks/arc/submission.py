"""ARC Prize submissions: ``{task_id: [{"attempt_1": grid, "attempt_2": grid}, ...]}`` with
one entry per test input in order, and their score against a solutions file.

The attempts are the vote's first two answers. Where the vote has one answer, attempt 2
repeats it; where it has none (every crop empty), both attempts are ``[[0]]``.

The score is the ARC Prize rule: a test input is solved when either attempt equals its
solution; a task scores the fraction of its test inputs solved (``pass@2``, TRM's
aggregation and ARC Prize's arc-agi-benchmarking scorer's); ``all_pass@2`` counts the tasks
with every input solved; ``output_pass@2`` scores each test output separately (the Kaggle
competition's stated rule: the fraction of all test outputs). A task missing from the submission
scores 0; a task that is not in the solutions is an error.

>>> sub = {"t": [{"attempt_1": [[1]], "attempt_2": [[2]]},
...              {"attempt_1": [[0]], "attempt_2": [[0]]}]}
>>> score_submission(sub, {"t": [[[2]], [[3]]]})
{'pass@2': 0.5, 'all_pass@2': 0.0, 'output_pass@2': 0.5, 'tasks': 1}
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rimppl.files import atomic_write
from rimppl.tasks.arc.io import ARCFormatError, parse_grid, read_json
from rimppl.tasks.arc.vote import Votes

NO_ANSWER = [[0]]


def make_submission(votes: Votes, task_ids: list[str], group_task) -> dict[str, list[dict]]:
    """The submission of a vote: groups in order, grouped by task (``group_task[g]``)."""
    out: dict[str, list[dict]] = {t: [] for t in task_ids}
    for g in range(votes.num_groups):
        best = [a.tolist() for a in votes.ranked(g, top=2)] or [NO_ANSWER]
        out[task_ids[int(group_task[g])]].append(
            {"attempt_1": best[0], "attempt_2": best[1] if len(best) > 1 else best[0]}
        )
    return out


def write_submission(submission: dict, path: str | Path) -> Path:
    """Write ``submission`` to ``path`` atomically (a crash leaves the old file or the new
    one, never a torn one); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(submission, separators=(",", ":")).encode())
    return path


def _load(value: Any) -> Any:
    return read_json(Path(value)) if isinstance(value, (str, Path)) else value


def score_submission(submission: dict | str | Path, solutions: dict | str | Path) -> dict:
    """``pass@2``, ``all_pass@2``, ``output_pass@2`` and the number of ``tasks`` of a
    submission (a dict or a JSON file) against solutions ``{task_id: [grid per test input]}``
    (a dict or a file)."""
    sub, sol = _load(submission), _load(solutions)
    where = str(submission) if isinstance(submission, (str, Path)) else "submission"
    if not isinstance(sub, dict) or not isinstance(sol, dict) or not sol:
        raise ARCFormatError(f"{where}: task (none): submission and solutions map task ids")
    unknown = sorted(set(sub) - set(sol))
    if unknown:
        raise ARCFormatError(
            f"{where}: task {unknown[0]}: not in the solutions ({len(unknown)} such tasks)"
        )
    fractions, solved, inputs = [], 0, 0
    for task_id, outputs in sol.items():
        truth = [
            parse_grid(o, f"solutions: task {task_id}: output {i}").tolist()
            for i, o in enumerate(outputs)
        ]
        entries = sub.get(task_id)
        inputs += len(truth)
        if entries is None:
            fractions.append(0.0)
            continue
        if not isinstance(entries, list) or len(entries) != len(truth):
            got = len(entries) if isinstance(entries, list) else type(entries).__name__
            raise ARCFormatError(
                f"{where}: task {task_id}: {got} entries for {len(truth)} test inputs"
            )
        right = 0
        for i, (entry, want) in enumerate(zip(entries, truth, strict=True)):
            if not isinstance(entry, dict) or not {"attempt_1", "attempt_2"} <= set(entry):
                raise ARCFormatError(
                    f"{where}: task {task_id}: entry {i} needs 'attempt_1' and 'attempt_2'"
                )
            right += want in (entry["attempt_1"], entry["attempt_2"])
        fractions.append(right / len(truth))
        solved += right
    return {
        "pass@2": sum(fractions) / len(fractions),
        "all_pass@2": sum(f == 1.0 for f in fractions) / len(fractions),
        "output_pass@2": solved / inputs,
        "tasks": len(fractions),
    }
