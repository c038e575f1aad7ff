"""The training stream: deterministic by (seed, step, rank), and disjoint from the test set."""

import torch

from rimppl.tasks import sudoku as sd
from rimppl.tasks.sudoku.stream import SudokuStream, make_test_set


def test_stream_is_deterministic_per_step_and_rank():
    s = SudokuStream(sd.SUDOKU_4, num_blanks=8, seed=3)
    a, b = s.draw(5, step=7), SudokuStream(sd.SUDOKU_4, num_blanks=8, seed=3).draw(5, step=7)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    assert not torch.equal(a[0], s.draw(5, step=8)[0])
    assert not torch.equal(a[0], s.draw(5, step=7, rank=1)[0])
    assert bool(sd.valid_solutions(a[1], a[0], sd.SUDOKU_4).all())


def test_training_never_sees_a_test_puzzle():
    # 4x4 with 1 blank: 288 * 16 puzzles in all, so collisions are common without the filter
    test = make_test_set(sd.SUDOKU_4, num_blanks=1, size=500, seed=0)
    assert len({tuple(r) for r in test.inputs.tolist()}) == 500  # distinct
    held_out = {tuple(r) for r in test.inputs.tolist()}
    for stream in (
        SudokuStream(sd.SUDOKU_4, 1, seed=1, exclude=test.inputs),
        SudokuStream(sd.SUDOKU_4, 1, seed=1, pool=50, exclude=test.inputs),
    ):
        drawn = torch.cat([stream.draw(64, step=s)[0] for s in range(1, 30)])
        assert not held_out & {tuple(r) for r in drawn.tolist()}
    unfiltered = SudokuStream(sd.SUDOKU_4, 1, seed=1)
    drawn = torch.cat([unfiltered.draw(64, step=s)[0] for s in range(1, 30)])
    assert held_out & {tuple(r) for r in drawn.tolist()}  # the filter is doing real work
