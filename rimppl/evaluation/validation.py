"""A validation split drawn apart from the test split, for tuning settings honestly.

A task whose held-out split is the first ``test_size`` rows of any larger one (generated
Sudoku under the held-out rule, generated mazes: see their task docstrings) has rows beyond
them that are just as held out from training and are not test rows: the validation split is
rows ``test_size .. test_size + n`` of the split of size ``test_size + n``. Both facts are
checked here on the rows themselves (the prefix, and no validation input equal to a test
input), so a task that breaks either is refused in one line rather than tuned on its test.

>>> from rimppl.tasks import TASKS
>>> task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=8)
>>> val = validation_split(task, 4)
>>> val.name, len(val), bool((val.inputs[:, None] == task.test_split().inputs).all(-1).any())
('validation', 4, False)
"""

from __future__ import annotations

import torch

from rimppl.tasks.base import Split, TaskError


def validation_split(task, n: int) -> Split:
    """``n`` held-out rows disjoint from ``task``'s test split (module docstring)."""
    if n < 1:
        raise TaskError(f"validation: must be >= 1 rows, got {n}")
    options = task.options_dict()
    if "test_size" not in options:
        raise TaskError(
            f"validation: task {task.name!r} fixes its held-out rows by its own options, not "
            "a count, so no rows beyond its test split can be drawn: tune on another task"
        )
    size = int(options["test_size"])
    test = task.test_split()
    full = type(task)(task.options, test_size=size + n).test_split()
    head = slice(0, len(test))
    if len(full) < len(test) + n or not torch.equal(full.inputs[head], test.inputs):
        raise TaskError(
            f"validation: task {task.name!r}'s {size}-row test split is not the start of its "
            f"{size + n}-row one (a file-backed split?), so the rows beyond it may be test "
            "rows: tune on a generated split"
        )
    tail = slice(len(test), len(test) + n)
    inputs = full.inputs[tail]
    shared = (inputs[:, None, :] == test.inputs[None]).all(-1).any(1)
    if bool(shared.any()):
        raise TaskError(
            f"validation: {int(shared.sum())} of the {n} rows beyond the test split repeat a "
            "test row: tune on a generated split"
        )
    where = f"validation rows {size}..{size + n - 1}, apart from test"
    return full.rows(tail, "validation", provenance=where)


__all__ = ["validation_split"]
