"""Sudoku as a :class:`~rimppl.tasks.base.Task`: a generated or file-backed training stream,
a fixed held-out split, exact/cell/blank accuracy, and a constraint verifier.

**Held-out rows.** A generated test split (no ``test_path``) holds only puzzles that
:mod:`~rimppl.tasks.sudoku.holdout`'s fixed rule reserves (one symmetry class in four), and
the training stream never draws one (nor a symmetric copy: the rule respects augmentation),
so every test split ``rimppl eval`` can build (any ``test_size``, ``test_seed`` or
``num_blanks``) is disjoint from training; a smaller split is the first rows of a larger
one. ``holdout=1`` is the rule of checkpoints made before (rimppl-train-2 and older): their
stream excluded only their own split's rows, and they keep drawing what they drew. A test
split from ``test_path`` is excluded from training row by row; a training pool from
``data_path`` with a generated test split keeps only its train-side puzzles (about three in
four). ``tests/test_holdout.py``
counts zero shared puzzles for the tiny and sudoku4-cpu runs against splits of several sizes,
seeds and blank counts.

**Solution grids do repeat** between training and test on 4x4: there are only 288 4x4
grids and sudoku4-cpu's 500 x 64 training rows hold all of them, so every test row's solution
grid (100% of its 512-, 2,000- and 5,000-row splits) was a training row's solution too; tiny's
48 rows hold 45 grids (12-19% of its test rows' grids). The held-out puzzles are new (other
clues, another symmetry class); their solutions are not. Measured by ``python
benchmarks/sudoku_holdout.py``, which also counts shared puzzles: 0 under the rule, 60 of
2,000 for sudoku4-cpu as runs drew before it. On 6x6 (28,200,960 grids) repeats are rare:
none of the 2,000-row split's grids is among 300 x 64 sudoku6-cpu rows (same script).

The verifier counts defects of a decoded answer: duplicate pairs within every row, column and
box, cells left blank (or PAD), and changed givens. A puzzle with a unique solution is solved
iff its answer has no defect, so the verifier needs no label.

>>> task = SudokuTask(grid="4x4", num_blanks=6, test_size=4)
>>> split = task.test_split()
>>> task.verify(split.inputs, split.labels).tolist()          # solutions pass
[0, 0, 0, 0]
>>> int(task.verify(split.inputs, split.inputs)[0]) > 0       # the puzzle itself does not
True
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import torch

from rimppl.tasks import sudoku as sd
from rimppl.tasks.base import OWN_SPLIT, Batch, Split, Task, TaskError, TaskMeta
from rimppl.tasks.sudoku.stream import (
    SudokuStream,
    load_test_file,
    make_test_set,
    make_test_split,
)

GRIDS = {"4x4": sd.SUDOKU_4, "6x6": sd.SUDOKU_6, "9x9": sd.SUDOKU_9}


@dataclass(frozen=True)
class SudokuOptions:
    grid: str = "9x9"  # 4x4 | 6x6 | 9x9
    num_blanks: int = 55  # blanks per generated puzzle (unique solutions)
    pool: int = 0  # 0: generate every training puzzle; N: sample from N made once
    augment: bool = True  # a random Sudoku symmetry on every drawn training puzzle
    data_path: str = ""  # Sudoku-Extreme CSV as the training pool
    data_limit: int = 0  # rows to read from data_path (0 = all)
    test_path: str = ""  # Sudoku-Extreme CSV as the test set
    test_size: int = 512
    test_seed: int = 1234
    holdout: int = 2  # 2: the reserved-class rule (module doc); 1: runs made before it


class SudokuTask(Task):
    name = "sudoku"
    Options = SudokuOptions
    headline = "exact"
    has_verifier = True
    options_before_holdout = {"holdout": 1}

    def __init__(self, options=None, **overrides):
        super().__init__(options, **overrides)
        o = self.options
        if o.grid not in GRIDS:
            raise TaskError(f"sudoku grid must be one of {sorted(GRIDS)}, got {o.grid!r}")
        self.spec = GRIDS[o.grid]
        if not 0 < o.num_blanks < self.spec.cells:
            raise TaskError(
                f"sudoku num_blanks must be in 1..{self.spec.cells - 1} for {o.grid}, "
                f"got {o.num_blanks}"
            )
        if o.test_size < 1:
            raise TaskError(f"sudoku test_size must be >= 1, got {o.test_size}")
        if o.holdout not in (1, 2):
            raise TaskError(
                f"sudoku holdout must be 2 (the held-out rule) or 1 (checkpoints made before "
                f"it), got {o.holdout}"
            )

    @property
    def meta(self) -> TaskMeta:
        return TaskMeta(vocab_size=self.spec.vocab_size, seq_len=self.spec.cells)

    @cached_property
    def _test(self):
        o = self.options
        if o.test_path:
            return load_test_file(o.test_path, self.spec, limit=o.test_size or None)
        make = make_test_split if o.holdout == 2 else make_test_set
        return make(self.spec, o.num_blanks, o.test_size, o.test_seed)

    @property
    def _reserves(self) -> bool:
        """Whether the stream keeps clear of every test-side puzzle (the held-out rule)."""
        return self.options.holdout == 2 and not self.options.test_path

    def test_split(self) -> Split:
        t = self._test
        ids = torch.zeros(len(t.inputs), dtype=torch.long)
        return Split("test", t.inputs, t.labels, ids)

    def stream(self, seed: int) -> _Stream:
        o = self.options
        puzzles = solutions = None
        if o.data_path:
            rows = sd.read_sudoku_extreme(o.data_path, self.spec, limit=o.data_limit or None)
            puzzles, solutions = rows.questions, rows.answers
        inner = SudokuStream(
            self.spec,
            o.num_blanks,
            seed,
            pool=o.pool,
            puzzles=puzzles,
            solutions=solutions,
            augment=o.augment,
            exclude=None if self._reserves else self._test.inputs,
            reserve=self._reserves,
        )
        return _Stream(inner)

    def holdout_note(self, trained: Task) -> str:
        o, t = self.options, trained.options
        whose = self.whose_split(trained)
        if o.test_path:
            if whose == OWN_SPLIT:
                return f"from the file {o.test_path}, {whose}: training skipped its rows"
            return (
                f"WARNING: from the file {o.test_path}, {whose}: training skipped only the rows "
                f"of {t.test_path or 'its generated split'}, so some rows may be trained on"
            )
        if trained._reserves and o.holdout == 2:
            return (
                f"generated from the reserved puzzles (holdout rule 2), {whose}: no row, nor a "
                "symmetric copy of one, can be drawn by the run's training stream"
            )
        if whose == OWN_SPLIT:
            return f"generated (holdout=1, before the rule), {whose}: training skipped its rows"
        if trained._reserves:
            skipped = "only the reserved puzzles, and this split (holdout=1) is not made of them"
        elif t.test_path:
            skipped = f"only the rows of its test file {t.test_path}"
        else:
            skipped = f"only its own {t.test_size}-row split (holdout=1, before the rule)"
        return (
            f"WARNING: generated, {whose}; the run's stream skipped {skipped}, so some rows may "
            "be puzzles it trained on"
        )

    def score(self, split: Split, predictions: torch.Tensor, q_halt=None) -> dict[str, float]:
        right = predictions == split.labels  # (N, C)
        blank = split.inputs == sd.BLANK
        return {
            "exact": right.all(-1).double().mean().item(),
            "cell": right.double().mean().item(),
            "blank": (right & blank).sum().item() / max(int(blank.sum()), 1),
        }

    def verify(self, inputs: torch.Tensor, predictions: torch.Tensor) -> torch.Tensor:
        """(N,) defects: duplicate pairs per unit + blank/PAD cells + changed givens."""
        spec = self.spec
        if predictions.shape != inputs.shape or predictions.shape[-1] != spec.cells:
            raise TaskError(
                f"sudoku verify: inputs {tuple(inputs.shape)} and predictions "
                f"{tuple(predictions.shape)} must both be (N, {spec.cells})"
            )
        units = torch.as_tensor(spec.units.copy(), device=predictions.device)  # (3n, n)
        digits = predictions - 1  # PAD -> -1, blank -> 0, digits 1..n
        vals = digits[:, units]  # (N, 3n, n)
        onehot = torch.nn.functional.one_hot(vals.clamp(min=0), spec.n + 1)[..., 1:]  # (N,3n,n,n)
        counts = onehot.sum(-2)  # (N, 3n, n): how often each digit occurs per unit
        duplicates = (counts * (counts - 1) // 2).sum((-1, -2))  # duplicate pairs
        empty = (digits < 1).sum(-1)
        changed = ((inputs != sd.BLANK) & (inputs != predictions)).sum(-1)
        return duplicates + empty + changed


class _Stream:
    def __init__(self, inner: SudokuStream):
        self.inner = inner

    def draw(self, n: int, step: int, rank: int = 0) -> Batch:
        x, y = self.inner.draw(n, step, rank)
        return Batch(x, y, torch.zeros(n, dtype=torch.long))
