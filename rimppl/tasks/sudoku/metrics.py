"""Evaluation on token tensors: exact match, accuracy on blank cells, and validity.

Predictions may be tokens (B, C) or logits (B, C, V), in which case the argmax is taken.
Everything stays on the inputs' device.

>>> import torch
>>> from rimppl.tasks.sudoku.grid import SUDOKU_4
>>> from rimppl.tasks.sudoku.tokens import encode
>>> x = encode(["12..34....4....3"], SUDOKU_4)
>>> y = encode(["1234341223414123"], SUDOKU_4)
>>> exact_match_accuracy(y, y), blank_cell_accuracy(x, y, x)
(tensor(1.), tensor(0.))
>>> valid_solutions(y, x, SUDOKU_4)
tensor([True])
"""

from __future__ import annotations

import torch

from rimppl.tasks.sudoku.grid import SUDOKU_9, SudokuSpec
from rimppl.tasks.sudoku.tokens import BLANK


def _tokens(pred: torch.Tensor) -> torch.Tensor:
    """Logits (B, C, V) -> argmax tokens (B, C); tokens pass through."""
    return pred.argmax(-1) if pred.is_floating_point() else pred


def _check_shapes(pred: torch.Tensor, labels: torch.Tensor) -> None:
    if pred.shape != labels.shape or pred.dim() != 2:
        raise ValueError(
            f"predictions {tuple(pred.shape)} and labels {tuple(labels.shape)} must both be "
            f"token tensors (B, C)"
        )


def exact_match_accuracy(pred: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Fraction of grids whose every cell is right (0-d float tensor).

    >>> exact_match_accuracy(torch.tensor([[2, 3], [2, 2]]), torch.tensor([[2, 3], [2, 3]]))
    tensor(0.5000)
    """
    pred = _tokens(pred)
    _check_shapes(pred, labels)
    return (pred == labels).all(dim=-1).float().mean()


def blank_cell_accuracy(
    pred: torch.Tensor, labels: torch.Tensor, inputs: torch.Tensor
) -> torch.Tensor:
    """Fraction of right cells among those blank in ``inputs`` (clues are free); nan if none.

    >>> inputs = torch.tensor([[1, 1, 4, 1]])
    >>> blank_cell_accuracy(torch.tensor([[2, 3, 4, 9]]), torch.tensor([[2, 3, 4, 5]]), inputs)
    tensor(0.6667)
    """
    pred = _tokens(pred)
    _check_shapes(pred, labels)
    _check_shapes(inputs, labels)
    blank = inputs == BLANK  # (B, C)
    right = (pred == labels) & blank
    return right.sum().float() / blank.sum().float()


def valid_solutions(
    pred: torch.Tensor, inputs: torch.Tensor | None = None, spec: SudokuSpec = SUDOKU_9
) -> torch.Tensor:
    """Per grid (B,) bool: complete, every row/column/box a permutation of 1..n, and (given
    ``inputs``) equal to every clue. Needs no label, so it also scores non-unique puzzles.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> good = torch.tensor([[2, 3, 4, 5, 4, 5, 2, 3, 3, 2, 5, 4, 5, 4, 3, 2]])
    >>> valid_solutions(torch.cat([good, good.flip(0).roll(1, 1)]), spec=SUDOKU_4)
    tensor([ True, False])
    """
    pred = _tokens(pred)
    if pred.dim() != 2 or pred.shape[1] != spec.cells:
        raise ValueError(f"expected predictions (B, {spec.cells}), got {tuple(pred.shape)}")
    units = torch.as_tensor(spec.units.copy(), device=pred.device)  # (3n, n)
    digits = pred - 1  # PAD -> -1, blank -> 0, digits 1..n
    vals = digits[:, units].sort(dim=-1).values  # (B, 3n, n)
    want = torch.arange(1, spec.n + 1, device=pred.device)
    ok = (vals == want).all(dim=-1).all(dim=-1)  # each unit sorted equals 1..n
    if inputs is not None:
        _check_shapes(inputs, pred)
        ok &= ((inputs == BLANK) | (inputs == pred)).all(dim=-1)
    return ok
