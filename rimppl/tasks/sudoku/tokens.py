"""Reference tokenisation of Sudoku grids: 0 PAD, 1 blank, digit d -> d + 1.

For 9x9 this is the Sudoku-Extreme vocabulary of TRM/HRM (vocab 11); an n x n grid has vocab
n + 2 (``spec.vocab_size``). ``encode`` takes strings or digit arrays and gives a LongTensor
(B, n*n); ``decode`` inverts it.

>>> from rimppl.tasks.sudoku.grid import SUDOKU_4
>>> t = encode(["12..34....4....3"], SUDOKU_4)
>>> t[0, :4].tolist()
[2, 3, 1, 1]
>>> decode(t, SUDOKU_4, as_strings=True)
['12..34....4....3']
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from rimppl.tasks.sudoku.grid import SUDOKU_9, SudokuSpec, format_grid, parse_batch

PAD = 0
BLANK = 1


def as_digits(grids, spec: SudokuSpec = SUDOKU_9) -> np.ndarray:
    """Strings, or digit arrays / tensors (B, C) or (C,), -> int64 digits (B, C) in 0..n.

    >>> as_digits("1" + "." * 80).shape
    (1, 81)
    """
    if isinstance(grids, str):
        grids = [grids]
    if isinstance(grids, Sequence) and grids and isinstance(grids[0], str):
        return parse_batch(grids, spec).astype(np.int64)
    if isinstance(grids, torch.Tensor):
        grids = grids.cpu().numpy()
    g = np.asarray(grids, dtype=np.int64)
    g = g[None] if g.ndim == 1 else g
    if g.ndim != 2 or g.shape[1] != spec.cells:
        raise ValueError(f"expected digit grids of shape (B, {spec.cells}), got {g.shape}")
    if g.size and (g.min() < 0 or g.max() > spec.n):
        raise ValueError(f"digits must be in 0..{spec.n} (0 = blank), got {g.min()}..{g.max()}")
    return g


def encode(grids, spec: SudokuSpec = SUDOKU_9) -> torch.Tensor:
    """Puzzle strings or digits (0 blank) -> tokens (B, C) int64: blank 1, digit d -> d + 1.

    A single string or a (C,) array is a batch of one.

    >>> encode("." * 80 + "9")[0, -2:].tolist()
    [1, 10]
    """
    return torch.from_numpy(as_digits(grids, spec) + 1)


def decode(tokens: torch.Tensor, spec: SudokuSpec = SUDOKU_9, *, as_strings: bool = False):
    """Tokens (B, C) -> digits (B, C) int8, or strings; PAD decodes as a blank.

    PAD can appear in a model's predictions; reading it as a blank makes such a grid
    incomplete rather than silently valid.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> decode(torch.tensor([[0, 1, 2, 5] + [1] * 12]), SUDOKU_4)[0, :4].tolist()
    [0, 0, 1, 4]
    """
    t = torch.as_tensor(tokens).detach().cpu()
    if t.dim() != 2 or t.shape[1] != spec.cells:
        raise ValueError(f"expected tokens of shape (B, {spec.cells}), got {tuple(t.shape)}")
    if t.numel() and (t.min() < 0 or t.max() >= spec.vocab_size):
        raise ValueError(
            f"tokens must be in 0..{spec.vocab_size - 1} for a {spec.n}x{spec.n} grid, "
            f"got {int(t.min())}..{int(t.max())}"
        )
    digits = (t - 1).clamp(min=0).numpy().astype(np.int8)  # PAD (0) and blank (1) -> 0
    if as_strings:
        return [format_grid(g, spec) for g in digits]
    return digits
