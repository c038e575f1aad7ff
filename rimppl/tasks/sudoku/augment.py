"""Batched Sudoku symmetries: digit relabelling and row/column shuffles as index gathers.

Every transform here maps valid grids to valid grids: relabelling the digits 1..n; permuting
the bands (groups of box_rows rows) and the rows inside each band; the same for stacks and the
columns inside each stack; and transposing, which is a symmetry only when boxes are square.
A 2x3-box grid transposed has 3x2 boxes, a different puzzle, so ``augment`` skips transpose
for non-square boxes and ``transpose`` refuses them.

A sampled augmentation is a cell index (B, C) and a digit map (B, n+1); ``apply_augmentation``
gathers with both, so puzzles and their solutions get the same transform (one per row, drawn
independently) and no Python loop runs over rows.

>>> import numpy as np
>>> from rimppl.tasks.sudoku.grid import SUDOKU_4, has_conflict
>>> sol = np.array([[1, 2, 3, 4, 3, 4, 1, 2, 2, 1, 4, 3, 4, 3, 2, 1]] * 3)
>>> puz = np.where(np.arange(16) % 3 == 0, 0, sol)
>>> p, s = augment(puz, sol, np.random.default_rng(0), SUDOKU_4)
>>> bool(has_conflict(s, SUDOKU_4).any()), bool(((p == 0) | (p == s)).all())
(False, True)
"""

from __future__ import annotations

import numpy as np

from rimppl.tasks.sudoku.grid import SUDOKU_9, SudokuSpec

RngLike = np.random.Generator | int | None


def _random_perms(rng: np.random.Generator, shape: tuple[int, ...], k: int) -> np.ndarray:
    """Independent uniform permutations of range(k) along the last axis: shape + (k,)."""
    return rng.random(shape + (k,)).argsort(axis=-1)


def _line_index(
    rng: np.random.Generator,
    batch: int,
    groups: int,
    size: int,
    shuffle_groups: bool,
    shuffle_within: bool,
) -> np.ndarray:
    """Source line (row or column) for each output line: (B, groups * size)."""
    group = _random_perms(rng, (batch,), groups) if shuffle_groups else np.arange(groups)
    within = _random_perms(rng, (batch, groups), size) if shuffle_within else np.arange(size)
    src = np.broadcast_to(group, (batch, groups))[:, :, None] * size + within  # (B, G, size)
    return src.reshape(batch, groups * size)


def sample_augmentation(
    batch: int,
    rng: RngLike = None,
    spec: SudokuSpec = SUDOKU_9,
    *,
    digits: bool = True,
    transpose: bool = True,
    bands: bool = True,
    rows: bool = True,
    stacks: bool = True,
    columns: bool = True,
    p_transpose: float = 0.5,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Draw ``batch`` independent augmentations -> (cell index (B, C), digit map (B, n+1)).

    Output cell i of row b takes input cell ``index[b, i]``, relabelled by ``digit_map[b]``
    (whose entry 0 is 0, so blanks stay blank; None when digits=False). Transpose (with
    probability p_transpose) is skipped for non-square boxes, where it is not a symmetry.

    >>> idx, dmap = sample_augmentation(2, 0, SudokuSpec(2, 3))
    >>> idx.shape, dmap.shape, dmap[:, 0].tolist()
    ((2, 36), (2, 7), [0, 0])
    """
    rng = np.random.default_rng(rng)
    n = spec.n
    row = _line_index(rng, batch, spec.bands, spec.box_rows, bands, rows)  # (B, n)
    col = _line_index(rng, batch, spec.stacks, spec.box_cols, stacks, columns)  # (B, n)
    index = row[:, :, None] * n + col[:, None, :]  # (B, n, n): out[r, c] = in[row[r], col[c]]
    if transpose and spec.box_rows == spec.box_cols:
        flip = rng.random(batch) < p_transpose  # (B,)
        index = np.where(flip[:, None, None], index.transpose(0, 2, 1), index)
    digit_map = None
    if digits:
        digit_map = np.zeros((batch, n + 1), dtype=np.intp)  # (B, n+1), blank -> blank
        digit_map[:, 1:] = _random_perms(rng, (batch,), n) + 1
    return index.reshape(batch, spec.cells), digit_map


def apply_augmentation(
    grids: np.ndarray, index: np.ndarray, digit_map: np.ndarray | None = None
) -> np.ndarray:
    """Gather cells by index (B, C), then relabel digits by digit_map (B, n+1): -> (B, C).

    >>> g = np.array([[1, 0, 0, 2]])
    >>> apply_augmentation(g, np.array([[3, 2, 1, 0]]), np.array([[0, 2, 1]])).tolist()
    [[1, 0, 0, 2]]
    """
    grids = np.asarray(grids)
    moved = np.take_along_axis(grids, index, axis=1)  # (B, C)
    if digit_map is None:
        return moved
    return np.take_along_axis(digit_map, moved.astype(np.intp), axis=1).astype(grids.dtype)


def _check(puzzles: np.ndarray, solutions: np.ndarray | None, spec: SudokuSpec) -> None:
    if puzzles.ndim != 2 or puzzles.shape[1] != spec.cells:
        raise ValueError(f"expected puzzles of shape (B, {spec.cells}), got {puzzles.shape}")
    if solutions is not None and solutions.shape != puzzles.shape:
        raise ValueError(
            f"solutions {solutions.shape} must have the same shape as puzzles {puzzles.shape}"
        )


def augment(
    puzzles: np.ndarray,
    solutions: np.ndarray | None = None,
    rng: RngLike = None,
    spec: SudokuSpec = SUDOKU_9,
    **which: bool,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Apply one random symmetry per row to puzzles (B, C) and, identically, to solutions.

    ``which`` switches single transforms off (digits, transpose, bands, rows, stacks, columns,
    all on by default); see sample_augmentation. Solutions may be None.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> g = np.array([[1, 2, 3, 4, 3, 4, 1, 2, 2, 1, 4, 3, 4, 3, 2, 1]])
    >>> augment(g, None, 3, SUDOKU_4)[0].shape
    (1, 16)
    """
    puzzles = np.asarray(puzzles)
    solutions = None if solutions is None else np.asarray(solutions)
    _check(puzzles, solutions, spec)
    index, digit_map = sample_augmentation(len(puzzles), rng, spec, **which)
    out = apply_augmentation(puzzles, index, digit_map)
    if solutions is None:
        return out, None
    return out, apply_augmentation(solutions, index, digit_map)


_ALL_OFF = dict(digits=False, transpose=False, bands=False, rows=False, stacks=False, columns=False)


def _only(name: str, puzzles, solutions, rng, spec, **extra):
    return augment(puzzles, solutions, rng, spec, **{**_ALL_OFF, name: True, **extra})


def permute_digits(puzzles, solutions=None, rng: RngLike = None, spec: SudokuSpec = SUDOKU_9):
    """Relabel digits 1..n by a random permutation per row; blanks stay blank.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> g = np.array([[1, 2, 3, 4, 0] + [0] * 11])
    >>> permute_digits(g, None, 0, SUDOKU_4)[0][0, :5].tolist()
    [4, 3, 2, 1, 0]
    """
    return _only("digits", puzzles, solutions, rng, spec)


def transpose(
    puzzles, solutions=None, rng: RngLike = None, spec: SudokuSpec = SUDOKU_9, p: float = 0.5
):
    """Transpose each row's grid with probability p (square boxes only).

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> cell_ids = np.arange(16)[None]
    >>> transpose(cell_ids, None, 0, SUDOKU_4, p=1.0)[0].reshape(4, 4)[0].tolist()
    [0, 4, 8, 12]
    """
    if spec.box_rows != spec.box_cols:
        raise ValueError(
            f"transpose is not a symmetry of {spec.box_rows}x{spec.box_cols} boxes: it turns "
            f"them into {spec.box_cols}x{spec.box_rows} boxes; leave it out for this size"
        )
    return _only("transpose", puzzles, solutions, rng, spec, p_transpose=p)


# The examples below fill each cell with its own grid row (or column) number, so the output
# shows where every row (or column) went.


def shuffle_bands(puzzles, solutions=None, rng: RngLike = None, spec: SudokuSpec = SUDOKU_9):
    """Permute the bands (groups of box_rows rows) at random, per row of the batch.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> row_ids = np.repeat(np.arange(4), 4)[None]
    >>> shuffle_bands(row_ids, None, 0, SUDOKU_4)[0].reshape(4, 4)[:, 0].tolist()
    [2, 3, 0, 1]
    """
    return _only("bands", puzzles, solutions, rng, spec)


def shuffle_rows_within_bands(
    puzzles, solutions=None, rng: RngLike = None, spec: SudokuSpec = SUDOKU_9
):
    """Permute the rows inside each band at random; rows never leave their band.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> row_ids = np.repeat(np.arange(4), 4)[None]
    >>> shuffle_rows_within_bands(row_ids, None, 0, SUDOKU_4)[0].reshape(4, 4)[:, 0].tolist()
    [1, 0, 3, 2]
    """
    return _only("rows", puzzles, solutions, rng, spec)


def shuffle_stacks(puzzles, solutions=None, rng: RngLike = None, spec: SudokuSpec = SUDOKU_9):
    """Permute the stacks (groups of box_cols columns) at random, per row of the batch.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> col_ids = np.tile(np.arange(4), 4)[None]
    >>> shuffle_stacks(col_ids, None, 0, SUDOKU_4)[0][0, :4].tolist()
    [2, 3, 0, 1]
    """
    return _only("stacks", puzzles, solutions, rng, spec)


def shuffle_columns_within_stacks(
    puzzles, solutions=None, rng: RngLike = None, spec: SudokuSpec = SUDOKU_9
):
    """Permute the columns inside each stack at random; columns never leave their stack.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> col_ids = np.tile(np.arange(4), 4)[None]
    >>> shuffle_columns_within_stacks(col_ids, None, 0, SUDOKU_4)[0][0, :4].tolist()
    [1, 0, 3, 2]
    """
    return _only("columns", puzzles, solutions, rng, spec)
