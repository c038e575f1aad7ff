"""Random solved grids and puzzles of a chosen difficulty, deterministic under a seed.

Solved grids come from the exact solver run with random digit order on a grid whose first
row is a random permutation (``method="search"``; varied, though not exactly uniform over
all grids), or from one fixed pattern grid under random symmetries (``method="pattern"``;
batched and instant, but only grids equivalent to that pattern). Puzzles blank a stated number
of cells; with ``unique=True`` a cell is blanked only if the solution stays unique, so fewer
cells may end up blank when the grid runs out of removable cells.

Difficulty for CPU training is set by the size and by the number of blanks: a 4x4 with 6
blanks is trivial, a 9x9 with 55 unique-solution blanks needs search.

>>> from rimppl.tasks.sudoku.grid import SUDOKU_6, has_conflict
>>> puzzles, solutions = make_puzzles(3, 20, rng=0, spec=SUDOKU_6, unique=True)
>>> puzzles.shape, bool(has_conflict(solutions, SUDOKU_6).any())
((3, 36), False)
"""

from __future__ import annotations

import numpy as np
from tqdm.auto import tqdm

from rimppl.tasks.sudoku.augment import augment
from rimppl.tasks.sudoku.grid import SUDOKU_9, SudokuSpec
from rimppl.tasks.sudoku.solver import count_solutions, find_solutions

RngLike = np.random.Generator | int | None


def pattern_grid(spec: SudokuSpec = SUDOKU_9) -> np.ndarray:
    """A fixed valid grid (C,): row r is 1..n shifted by box_cols * (r % box_rows) + r // box_rows.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> pattern_grid(SUDOKU_4).reshape(4, 4).tolist()
    [[1, 2, 3, 4], [3, 4, 1, 2], [2, 3, 4, 1], [4, 1, 2, 3]]
    """
    n, br, bc = spec.n, spec.box_rows, spec.box_cols
    r, c = np.divmod(np.arange(spec.cells), n)
    return ((bc * (r % br) + r // br + c) % n + 1).astype(np.int8)


def random_solution(rng: RngLike = None, spec: SudokuSpec = SUDOKU_9) -> np.ndarray:
    """One random solved grid (C,) from the randomised exact solver.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> g = random_solution(0, SUDOKU_4)
    >>> sorted(g[:4].tolist()), g.dtype
    ([1, 2, 3, 4], dtype('int8'))
    """
    rng = np.random.default_rng(rng)
    seed = np.zeros(spec.cells, dtype=np.int8)
    # A random first row is always completable and saves the search its most branchy level.
    seed[: spec.n] = rng.permutation(spec.n) + 1
    return find_solutions(seed, spec, limit=1, rng=rng)[0]


def random_solutions(
    count: int, rng: RngLike = None, spec: SudokuSpec = SUDOKU_9, *, method: str = "search"
) -> np.ndarray:
    """``count`` random solved grids (count, C) by "search" or "pattern" (see module doc).

    >>> random_solutions(2, 0, method="pattern").shape
    (2, 81)
    """
    rng = np.random.default_rng(rng)
    if method == "search":
        grids = [random_solution(rng, spec) for _ in range(count)]
        return np.stack(grids) if grids else np.zeros((0, spec.cells), dtype=np.int8)
    if method == "pattern":
        base = np.broadcast_to(pattern_grid(spec), (count, spec.cells))
        return augment(base, None, rng, spec)[0]
    raise ValueError(f"unknown method {method!r}; use 'search' or 'pattern'")


def make_puzzle(
    solution: np.ndarray,
    num_blanks: int,
    rng: RngLike = None,
    spec: SudokuSpec = SUDOKU_9,
    *,
    unique: bool = False,
) -> np.ndarray:
    """Blank ``num_blanks`` random cells of a solved grid (C,) -> puzzle (C,).

    With ``unique=True`` cells are tried in random order and a blank is kept only while the
    puzzle still has exactly one solution, so the result may have fewer blanks than asked.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> from rimppl.tasks.sudoku.generate import pattern_grid
    >>> p = make_puzzle(pattern_grid(SUDOKU_4), 10, 0, SUDOKU_4, unique=True)
    >>> int((p == 0).sum()) <= 10, count_solutions(p, SUDOKU_4)
    (True, 1)
    """
    if not 0 <= num_blanks <= spec.cells:
        raise ValueError(f"num_blanks must be in 0..{spec.cells}, got {num_blanks}")
    rng = np.random.default_rng(rng)
    puzzle = np.array(solution, dtype=np.int8)
    order = rng.permutation(spec.cells)
    if not unique:
        puzzle[order[:num_blanks]] = 0
        return puzzle
    blanks = 0
    for cell in order.tolist():
        if blanks == num_blanks:
            break
        digit = puzzle[cell]
        puzzle[cell] = 0
        if count_solutions(puzzle, spec, limit=2) == 1:
            blanks += 1
        else:
            puzzle[cell] = digit  # this clue is needed for uniqueness
    return puzzle


def make_puzzles(
    count: int,
    num_blanks: int,
    rng: RngLike = None,
    spec: SudokuSpec = SUDOKU_9,
    *,
    unique: bool = False,
    method: str = "search",
    progress: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` random (puzzles, solutions), each (count, C), with ``num_blanks`` blanks.

    >>> p, s = make_puzzles(4, 30, rng=1)
    >>> (p == 0).sum(axis=1).tolist(), bool(((p == 0) | (p == s)).all())
    ([30, 30, 30, 30], True)
    """
    if not 0 <= num_blanks <= spec.cells:
        raise ValueError(f"num_blanks must be in 0..{spec.cells}, got {num_blanks}")
    rng = np.random.default_rng(rng)
    sols = random_solutions(count, rng, spec, method=method)  # (B, C)
    if not unique:
        # Batched: the num_blanks smallest of C random keys pick each row's blanks.
        blank = rng.random(sols.shape).argsort(axis=1)[:, :num_blanks]  # (B, num_blanks)
        puzzles = sols.copy()
        np.put_along_axis(puzzles, blank, 0, axis=1)
        return puzzles, sols
    puzzles = sols.copy()
    rows = tqdm(range(count), desc="making puzzles", unit="puzzle", disable=not progress)
    for i in rows:
        puzzles[i] = make_puzzle(sols[i], num_blanks, rng, spec, unique=True)
    return puzzles, sols
