"""Sudoku as (inputs, labels) token tensors, optionally augmented afresh on every access.

``inputs`` are puzzle tokens (blank 1, digit d -> d + 1), ``labels`` the solution tokens for
every cell, clues included, as in TRM/HRM. With ``augment=True`` each fetch draws a new random
symmetry; a DataLoader with batch_size fetches a whole batch through ``__getitems__`` so the
augmentation runs batched.

>>> from rimppl.tasks.sudoku.grid import SUDOKU_4
>>> ds = SudokuDataset(["12..34....4....3"], spec=SUDOKU_4, augment=True, seed=0)
>>> x, y = ds[0]
>>> x.shape, y.shape, int((x == 1).sum())
(torch.Size([16]), torch.Size([16]), 10)
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset, get_worker_info

from rimppl.tasks.sudoku.augment import augment as augment_grids
from rimppl.tasks.sudoku.grid import SUDOKU_9, SudokuSpec, has_conflict
from rimppl.tasks.sudoku.io import check_answers_agree
from rimppl.tasks.sudoku.solver import label_puzzles
from rimppl.tasks.sudoku.tokens import as_digits, encode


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


class SudokuDataset(Dataset):
    """Puzzles with their solutions as token pairs ``(inputs (C,), labels (C,))``.

    ``solutions`` defaults to solving each puzzle with the exact solver (each must then have
    exactly one solution). Augmentation draws from ``numpy.random.default_rng(seed)`` in the
    main process; a DataLoader worker seeds from ``(seed, worker seed)`` instead, so workers
    and epochs do not repeat each other's augmentations.
    """

    def __init__(
        self,
        puzzles,
        solutions=None,
        spec: SudokuSpec = SUDOKU_9,
        *,
        augment: bool = False,
        seed: int = 0,
    ):
        self.spec = spec
        self.puzzles = as_digits(puzzles, spec).astype(np.int8)  # (B, C)
        if solutions is None:
            solutions = label_puzzles(self.puzzles, spec, progress=len(self.puzzles) > 1000)
        self.solutions = as_digits(solutions, spec).astype(np.int8)  # (B, C)
        self._validate()
        self.augment = augment
        self.seed = seed
        self._rng: np.random.Generator | None = None
        self._rng_owner: int | None = None

    def _validate(self) -> None:
        if self.solutions.shape != self.puzzles.shape:
            raise ValueError(
                f"{len(self.solutions)} solutions for {len(self.puzzles)} puzzles; give one each"
            )
        bad = has_conflict(self.solutions, self.spec) | (self.solutions == 0).any(axis=1)
        if bad.any():
            raise ValueError(f"solution {int(np.argmax(bad))} is not a complete valid grid")
        check_answers_agree(self.puzzles, self.solutions, self.spec, lambda i: f"puzzle {i}")

    def _generator(self) -> np.random.Generator:
        """This process's augmentation stream, created on first use in each worker."""
        info = get_worker_info()
        owner = -1 if info is None else info.seed
        if self._rng is None or self._rng_owner != owner:
            key = [self.seed] if info is None else [self.seed, info.seed]
            self._rng, self._rng_owner = np.random.default_rng(key), owner
        return self._rng

    def __len__(self) -> int:
        return len(self.puzzles)

    def batch(self, indices) -> tuple[torch.Tensor, torch.Tensor]:
        """(inputs, labels) for a list of indices, each (B, C), augmented in one pass."""
        idx = np.asarray(indices, dtype=np.intp)
        p, s = self.puzzles[idx], self.solutions[idx]  # (B, C)
        if self.augment:
            p, s = augment_grids(p, s, self._generator(), self.spec)
        return encode(p, self.spec), encode(s, self.spec)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        x, y = self.batch([i])
        return x[0], y[0]

    def __getitems__(self, indices) -> list[tuple[torch.Tensor, torch.Tensor]]:
        # DataLoader's batched fetch: one augmentation pass, then the per-sample list that
        # default_collate stacks back into (B, C).
        x, y = self.batch(indices)
        return list(zip(x, y, strict=True))
