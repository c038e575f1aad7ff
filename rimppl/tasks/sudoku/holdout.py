"""Which generated Sudoku puzzles are held out: one fixed rule on the puzzle space.

A puzzle is *test-side* when a hash of its symmetry class lands in the reserved share
(one class in ``TEST_SHARE``); every other puzzle is *train-side*. Test splits of any size,
seed or blank count draw only test-side puzzles and training streams only train-side ones, so
no test row can ever be drawn in training, whatever evaluation asks for.

The hash is invariant under every symmetry :mod:`augment` applies (digit relabelling, band,
row, stack and column shuffles, transposing square boxes), so an augmented copy of a test
puzzle is test-side too and training never sees one. It refines per-cell colours the way
Weisfeiler-Leman refines a graph: a clue starts as the count of its digit among the clues, a
blank as its number of candidates; two rounds then mix in the multisets of colours of the
cell's row with its band, its column with its stack (row and column added, so a transpose
cannot tell them apart), its box, and the cells holding its digit. The final hash is a sum
over cells, so it does not depend on their order. Puzzles in one symmetry class always
share a side; distinct classes may collide, which only makes the partition coarser.

>>> import numpy as np
>>> from rimppl.tasks.sudoku import SUDOKU_4, augment, make_puzzles
>>> p, _ = make_puzzles(64, 10, rng=0, spec=SUDOKU_4, unique=True)
>>> same = [symmetry_hash(augment(p, None, k, SUDOKU_4)[0], SUDOKU_4) for k in range(3)]
>>> bool((same[0] == symmetry_hash(p, SUDOKU_4)).all() and (same[1] == same[2]).all())
True
>>> 0 < int(reserved(p, SUDOKU_4).sum()) < 64      # about one in TEST_SHARE
True
"""

from __future__ import annotations

import numpy as np

from rimppl.tasks.sudoku.grid import SUDOKU_9, SudokuSpec

TEST_SHARE = 4  # one symmetry class in TEST_SHARE is reserved for test splits
ROUNDS = 2  # refinement rounds of the colours (module docstring)

_U = np.uint64
_K = [
    _U(k)
    for k in (
        0x9E3779B97F4A7C15,
        0xC2B2AE3D27D4EB4F,
        0x165667B19E3779F9,
        0xD6E8FEB86659FD93,
        0x27D4EB2F165667C5,
    )
]


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser, elementwise on uint64 (arithmetic wraps modulo 2**64)."""
    x = x ^ (x >> _U(30))
    x = x * _U(0xBF58476D1CE4E5B9)
    x = x ^ (x >> _U(27))
    x = x * _U(0x94D049BB133111EB)
    return x ^ (x >> _U(31))


def symmetry_hash(puzzles: np.ndarray, spec: SudokuSpec = SUDOKU_9) -> np.ndarray:
    """(B,) uint64: the same for every puzzle (B, C) of one symmetry class (module doc)."""
    p = np.asarray(puzzles).astype(np.intp)
    if p.ndim != 2 or p.shape[1] != spec.cells:
        raise ValueError(f"expected puzzles of shape (B, {spec.cells}), got {p.shape}")
    b, n = len(p), spec.n
    r, c = np.divmod(np.arange(spec.cells), n)
    box = (r // spec.box_rows) * spec.stacks + c // spec.box_cols
    cell_units = np.stack([r, n + c, 2 * n + box], 1)  # (C, 3) indices into spec.units
    onehot = p[..., None] == np.arange(1, n + 1)  # (B, C, n)
    present = onehot[:, spec.units].any(2)  # (B, 3n, n): digits present in each unit
    candidates = n - present[:, cell_units].any(2).sum(-1)  # (B, C) for blanks
    freq = np.concatenate([np.zeros((b, 1), np.intp), onehot.sum(1)], 1)  # (B, n+1)
    clue = p > 0
    start = np.where(clue, 1 + np.take_along_axis(freq, p, 1), 1000 + candidates)
    with np.errstate(over="ignore"):
        color = _mix(start.astype(_U))  # (B, C)
        for _ in range(ROUNDS):
            h = _mix(color ^ _K[0])
            unit = h[:, spec.units].sum(2, dtype=_U)  # (B, 3n)
            band = h.reshape(b, spec.bands, -1).sum(2, dtype=_U)  # (B, bands)
            stack = h.reshape(b, n, spec.stacks, spec.box_cols).sum((1, 3), dtype=_U)
            row_key = _mix(unit[:, r] ^ _mix(band[:, r // spec.box_rows] ^ _K[1]))
            col_key = _mix(unit[:, n + c] ^ _mix(stack[:, c // spec.box_cols] ^ _K[1]))
            box_key = _mix(unit[:, 2 * n + box] ^ _K[2])
            digit = (onehot * h[..., None]).sum(1, dtype=_U)  # (B, n): per digit class
            digit = np.concatenate([np.zeros((b, 1), _U), digit], 1)
            digit_key = _mix(np.take_along_axis(digit, p, 1) ^ _K[3]) * clue.astype(_U)
            color = _mix(color * _K[4] + row_key + col_key + box_key + digit_key)
        return _mix(_mix(color).sum(1, dtype=_U) ^ _K[0])


def reserved(puzzles: np.ndarray, spec: SudokuSpec = SUDOKU_9) -> np.ndarray:
    """(B,) bool: the puzzles reserved for test splits (one symmetry class in TEST_SHARE)."""
    return symmetry_hash(puzzles, spec) % _U(TEST_SHARE) == 0
