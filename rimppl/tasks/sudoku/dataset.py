"""Sudoku as (inputs, labels) token tensors.

``inputs`` are puzzle tokens (blank 1, digit d -> d + 1), ``labels`` the solution tokens for
every cell, clues included, as in TRM/HRM. The training stream (:mod:`.stream`) draws,
augments and encodes its rows batched.
"""

from __future__ import annotations

import torch

from rimppl.tasks.sudoku.grid import SUDOKU_9, SudokuSpec
from rimppl.tasks.sudoku.tokens import encode


def sudoku_tensors(
    puzzles, solutions, spec: SudokuSpec = SUDOKU_9
) -> tuple[torch.Tensor, torch.Tensor]:
    """Puzzles and solutions (strings or digits) -> (inputs, labels) tokens, each (B, C).

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> x, y = sudoku_tensors(["12..34....4....3"], ["1234341223414123"], SUDOKU_4)
    >>> x[0, :4].tolist(), y[0, :4].tolist()
    ([2, 3, 1, 1], [2, 3, 4, 5])
    """
    return encode(puzzles, spec), encode(solutions, spec)


__all__ = ["sudoku_tensors"]
