"""The validation split: held out from training like the test split, and disjoint from it
(generated Sudoku and mazes); a task whose rows beyond the test split are not known to be
apart from it is refused in one line."""

import pytest
import torch

from rimppl.evaluation.validation import validation_split
from rimppl.tasks import TASKS
from rimppl.tasks.base import TaskError
from rimppl.tasks.sudoku.holdout import reserved


def _disjoint(a, b) -> bool:
    return not bool((a.inputs[:, None, :] == b.inputs[None]).all(-1).any())


def test_sudoku_validation_rows_are_held_out_and_not_test_rows():
    task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=16)
    val = validation_split(task, 12)
    assert len(val) == 12 and _disjoint(val, task.test_split())
    digits = (val.inputs - 1).clamp(min=0).numpy()  # tokens -> digits, blank 0
    assert reserved(digits, task.spec).all()  # the training stream never draws them
    assert torch.equal(validation_split(task, 12).inputs, val.inputs)  # fixed


def test_maze_validation_rows_are_not_test_rows():
    task = TASKS.build("maze", size=5, min_path=7, train_size=8, test_size=4, data_dir="",
                       cache=False)  # fmt: skip
    val = validation_split(task, 3)
    assert len(val) == 3 and _disjoint(val, task.test_split())


def test_maze_validation_rows_score_against_their_own_shortest_paths():
    # the split's per-row shortest distances are cut with its rows (they were the larger
    # split's, one per row of test + validation: scoring crashed on the length mismatch)
    task = TASKS.build("maze", size=5, min_path=7, train_size=8, test_size=4, data_dir="",
                       cache=False)  # fmt: skip
    val = validation_split(task, 3)
    assert val.info["shortest"].shape == (3,)
    scores = task.score(val, val.labels)
    assert scores["exact"] == 1.0 and scores["valid_optimal"] == 1.0


def test_a_split_not_made_by_count_is_refused():
    class Fixed:
        name = "arc"

        def options_dict(self):
            return {"data_dir": "x"}

    with pytest.raises(TaskError, match="validation: task 'arc' fixes its held-out rows"):
        validation_split(Fixed(), 4)
