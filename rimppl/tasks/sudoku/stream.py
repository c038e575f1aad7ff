"""A resumable Sudoku stream for deep supervision, and fixed held-out test sets.

The stream has no position to save: the rows drawn at optimizer step ``s`` on rank ``r`` come
from ``numpy.random.default_rng([seed, s, r])``, so a resumed run (or a rerun) draws exactly
the puzzles an uninterrupted one would. Puzzles are either generated on the fly (``pool=0``:
fresh solved grids with ``num_blanks`` blanks, unique solutions) or sampled from a fixed pool
(``pool=N`` puzzles generated once from the seed, or a file such as Sudoku-Extreme's train.csv)
and augmented with a random Sudoku symmetry per draw.

Held-out puzzles never enter training. Generated test splits (``make_test_split``) hold only
test-side puzzles of :mod:`holdout`'s rule, and a stream with ``reserve=True`` redraws every
test-side puzzle (and keeps only train-side ones in its pool): no test split of any size, seed
or blank count shares a puzzle, or a symmetric copy of one, with such a stream. A test set
from a file is excluded row by row instead (``exclude``: a drawn puzzle equal to one of its
rows as a digit string is redrawn, whatever produced it). ``make_test_set`` is the split of
runs made before the rule (``holdout=1``): only its own rows were excluded from training.

>>> from rimppl.tasks.sudoku import SUDOKU_4
>>> test = make_test_split(SUDOKU_4, num_blanks=8, size=16, seed=123)
>>> stream = SudokuStream(SUDOKU_4, num_blanks=8, seed=0, reserve=True)
>>> x, y = stream.draw(4, step=1)
>>> x.shape, bool(((x == 1).sum(1) == 8).all())                  # (n, C) tokens, 8 blanks
(torch.Size([4, 16]), True)
>>> bool((stream.draw(4, step=1)[0] == x).all())                  # same step, same puzzles
True
>>> bigger = make_test_split(SUDOKU_4, num_blanks=8, size=40, seed=123)
>>> bool((bigger.inputs[:16] == test.inputs).all())               # a larger split extends it
True
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from rimppl.tasks import sudoku as sd
from rimppl.tasks.base import TaskError
from rimppl.tasks.sudoku.holdout import reserved

# Test sets draw from keys of other lengths than the stream's [seed, step, rank], so the two
# never share a numpy stream.
_TEST_KEY = 0x7E57
CHUNK = 64  # puzzles generated per key of a test split: [seed, _TEST_KEY, 2, chunk]
STALL_CHUNKS = 50  # chunks in a row without a new test-side puzzle: the space is exhausted


class TestSet(NamedTuple):
    inputs: torch.Tensor  # (N, C) puzzle tokens
    labels: torch.Tensor  # (N, C) solution tokens


def _keys(tokens: torch.Tensor | np.ndarray) -> set[bytes]:
    return {bytes(row) for row in np.asarray(tokens, dtype=np.int8)}


def make_test_split(spec: sd.SudokuSpec, num_blanks: int, size: int, seed: int = 0) -> TestSet:
    """``size`` distinct test-side unique-solution puzzles, fixed by ``seed`` (the same for
    every training seed). Chunk i of CHUNK puzzles draws from ``[seed, _TEST_KEY, 2, i]`` and
    chunks are read in order, so a split is the first rows of any larger one."""
    got: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    chunk = idle = 0
    while len(got) < size:
        rng = np.random.default_rng([seed, _TEST_KEY, 2, chunk])
        p, s = sd.make_puzzles(CHUNK, num_blanks, rng, spec, unique=True)
        before = len(got)
        for pi, si in zip(*(a[reserved(p, spec)] for a in (p, s)), strict=True):
            if len(got) < size:
                got.setdefault(pi.astype(np.int8).tobytes(), (pi, si))
        chunk += 1
        idle = 0 if len(got) > before else idle + 1
        if idle == STALL_CHUNKS:
            raise TaskError(
                f"only {len(got)} distinct held-out (test-side) {spec.n}x{spec.n} puzzles with "
                f"{num_blanks} blanks found in {chunk * CHUNK} draws: ask for a smaller "
                "test_size, or more blanks"
            )
    p, s = (np.stack(a) for a in zip(*got.values(), strict=True))
    return TestSet(*sd.sudoku_tensors(p, s, spec))


def make_test_set(spec: sd.SudokuSpec, num_blanks: int, size: int, seed: int = 0) -> TestSet:
    """The split of runs made before the held-out rule (``holdout=1``): ``size`` distinct
    unique-solution puzzles, fixed by ``seed``; splits of other sizes share no row with it."""
    rng = np.random.default_rng([seed, _TEST_KEY])
    got: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    while len(got) < size:
        p, s = sd.make_puzzles(size - len(got), num_blanks, rng, spec, unique=True)
        for pi, si in zip(p, s, strict=True):
            got.setdefault(bytes(pi.astype(np.int8) + 1), (pi, si))
    p, s = (np.stack(a) for a in zip(*got.values(), strict=True))
    return TestSet(*sd.sudoku_tensors(p, s, spec))


def load_test_file(path: str, spec: sd.SudokuSpec, limit: int | None = None) -> TestSet:
    """A test set from a Sudoku-Extreme CSV (``source,question,answer,rating``)."""
    rows = sd.read_sudoku_extreme(path, spec, limit=limit)
    return TestSet(*sd.sudoku_tensors(rows.questions, rows.answers, spec))


class SudokuStream:
    """Training puzzles as tokens, drawn by (step, rank); see the module docstring.

    Args:
        spec: the grid (``SUDOKU_4``, ``SUDOKU_6``, ``SUDOKU_9``).
        num_blanks: blanks per generated puzzle (unique solutions, so possibly fewer).
        seed: the stream's seed.
        pool: 0 to generate every puzzle fresh; N > 0 to sample from N puzzles made once.
        puzzles, solutions: a given pool (digits (N, C)) instead of a generated one.
        augment: apply a random symmetry to every drawn puzzle.
        exclude: test-set tokens (M, C) that training must never see.
        reserve: never draw a test-side puzzle (:mod:`holdout`): a pool keeps only train-side
            puzzles, and test-side draws are redrawn.
    """

    def __init__(
        self,
        spec: sd.SudokuSpec,
        num_blanks: int,
        seed: int = 0,
        *,
        pool: int = 0,
        puzzles: np.ndarray | None = None,
        solutions: np.ndarray | None = None,
        augment: bool = True,
        exclude: torch.Tensor | None = None,
        reserve: bool = False,
    ):
        self.spec, self.num_blanks, self.seed, self.augment = spec, num_blanks, seed, augment
        self.exclude = _keys(exclude) if exclude is not None else set()
        self.reserve = reserve
        if puzzles is None and pool > 0:
            rng = np.random.default_rng([seed, _TEST_KEY, 1])
            puzzles, solutions = sd.make_puzzles(pool, num_blanks, rng, spec, unique=True)
            if reserve:
                self._redraw_reserved(puzzles, solutions, rng)
        elif puzzles is not None and reserve:
            keep = ~reserved(np.asarray(puzzles), spec)
            if not keep.any():
                raise TaskError("every puzzle of the training pool is reserved for test splits")
            puzzles, solutions = np.asarray(puzzles)[keep], np.asarray(solutions)[keep]
        self.puzzles = None if puzzles is None else np.asarray(puzzles, dtype=np.int8)
        self.solutions = None if solutions is None else np.asarray(solutions, dtype=np.int8)

    def _redraw_reserved(self, puzzles: np.ndarray, solutions: np.ndarray, rng) -> None:
        """Replace the pool's test-side puzzles in place (a symmetry class keeps its side
        under augmentation, so a train-side pool never yields a test-side draw)."""
        for _ in range(100):
            bad = reserved(puzzles, self.spec)
            if not bad.any():
                return
            puzzles[bad], solutions[bad] = sd.make_puzzles(
                int(bad.sum()), self.num_blanks, rng, self.spec, unique=True
            )
        raise TaskError(self._starved())

    def _starved(self) -> str:
        n = self.spec.n
        return (
            f"the training stream keeps drawing held-out puzzles ({n}x{n}, {self.num_blanks} "
            "blanks): too few puzzles are left for training; use more blanks or a larger grid"
        )

    def _raw(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        if self.puzzles is None:
            p, s = sd.make_puzzles(n, self.num_blanks, rng, self.spec, unique=True)
        else:
            idx = rng.integers(0, len(self.puzzles), n)
            p, s = self.puzzles[idx], self.solutions[idx]
        if self.augment:
            p, s = sd.augment(p, s, rng, self.spec)
        return p, s

    def draw(self, n: int, step: int, rank: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
        """(inputs, labels), each (n, C) tokens, for optimizer step ``step`` on ``rank``."""
        rng = np.random.default_rng([self.seed, step, rank])
        p, s = self._raw(n, rng)
        for _ in range(100):  # redraw held-out puzzles; a handful of rounds always suffices
            held_out = np.array([bytes(row + 1) for row in p.astype(np.int8)], dtype=object)
            bad = np.array([k in self.exclude for k in held_out], dtype=bool)
            if self.reserve:
                bad |= reserved(p, self.spec)
            if not bad.any():
                break
            p[bad], s[bad] = self._raw(int(bad.sum()), rng)
        else:
            raise TaskError(self._starved())
        return sd.sudoku_tensors(p, s, self.spec)
