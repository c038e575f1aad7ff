"""An exact Sudoku solver: bitmask constraint propagation plus backtracking.

Each cell holds a bitmask of its candidate digits (bit d-1 for digit d). Propagation applies
naked singles (a cell with one candidate removes it from its peers) and hidden singles (a digit
with one place left in a unit goes there) until neither fires; search then branches on a cell
with the fewest candidates (minimum remaining values). Plain Python lists of ints and
precomputed peer tables keep it fast enough to label thousands of hard 9x9 puzzles.

>>> from rimppl.tasks.sudoku.solver import count_solutions, solve_unique
>>> from rimppl.tasks.sudoku.grid import SUDOKU_4, format_grid
>>> format_grid(solve_unique("12..34....4....3", SUDOKU_4), SUDOKU_4)
'1234341223414123'
>>> count_solutions("." * 16, SUDOKU_4, limit=1000)
288
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import cache

import numpy as np
from tqdm.auto import tqdm

from rimppl.errors import RimError
from rimppl.tasks.sudoku.grid import SUDOKU_9, SudokuSpec, parse_grid


class SudokuSolveError(RimError, ValueError):
    """A puzzle that does not have exactly one solution where one was required."""


class NoSolutionError(SudokuSolveError):
    """The clues admit no solution."""


class MultipleSolutionsError(SudokuSolveError):
    """The clues admit more than one solution."""


@cache
def _tables(spec: SudokuSpec) -> tuple[list[tuple[int, ...]], list[tuple[int, ...]], int]:
    """Peers and units as tuples of Python ints (fast to iterate), and the all-digits mask."""
    peers = [tuple(p) for p in spec.peers.tolist()]
    units = [tuple(u) for u in spec.units.tolist()]
    return peers, units, (1 << spec.n) - 1


# Popcount of every 9-bit mask (SudokuSpec caps n at 9); a list index is faster than
# int.bit_count() in the inner loop.
_POP = [bin(m).count("1") for m in range(1 << 9)]


def _propagate(cand: list[int], queue: list[int], peers, units, full: int) -> bool:
    """Apply naked and hidden singles in place; False if a contradiction appears.

    ``queue`` holds cells just reduced to one candidate whose digit is not yet removed from
    their peers.
    """
    while True:
        while queue:
            c = queue.pop()
            bit = cand[c]
            for p in peers[c]:
                m = cand[p]
                if m & bit:
                    m ^= bit
                    if not m:
                        return False
                    cand[p] = m
                    if not m & (m - 1):
                        queue.append(p)
        for unit in units:
            once = twice = 0
            for c in unit:
                m = cand[c]
                twice |= once & m
                once |= m
            if once != full:
                return False  # some digit has no place left in this unit
            hidden = once & ~twice  # digits with exactly one place in the unit
            if not hidden:
                continue
            for c in unit:
                m = cand[c]
                b = m & hidden
                # Solved cells also hold a digit that occurs once; only unsolved ones change.
                if b and m & (m - 1):
                    if b & (b - 1):
                        return False  # two digits both need this cell
                    cand[c] = b
                    queue.append(c)
        if not queue:
            return True


def _choose(cand: list[int]) -> int:
    """The unsolved cell with the fewest candidates, or -1 if every cell is solved."""
    best, best_count = -1, 99
    for c, m in enumerate(cand):
        if m & (m - 1):
            k = _POP[m]
            if k < best_count:
                best, best_count = c, k
                if k == 2:
                    break
    return best


def _search(cand, tables, limit: int, out: list, rng: np.random.Generator | None) -> None:
    """Depth-first search appending up to ``limit`` solved candidate lists to ``out``."""
    c = _choose(cand)
    if c < 0:
        out.append(cand)
        return
    m = cand[c]
    bits = [1 << d for d in range(m.bit_length()) if m >> d & 1]
    if rng is not None:
        bits = [bits[i] for i in rng.permutation(len(bits))]
    for bit in bits:
        child = cand.copy()
        child[c] = bit
        if _propagate(child, [c], *tables):
            _search(child, tables, limit, out, rng)
            if len(out) >= limit:
                return


def _initial(grid: np.ndarray, spec: SudokuSpec, tables) -> list[int] | None:
    """Candidate masks after placing and propagating the clues; None if they clash."""
    full = tables[2]
    cand = [full] * spec.cells
    queue = []
    for c, d in enumerate(grid.tolist()):
        if d:
            cand[c] = 1 << (d - 1)
            queue.append(c)
    # Two equal clues in a unit empty one of the two cells, which propagation reports.
    return cand if _propagate(cand, queue, *tables) else None


def _as_grid(grid, spec: SudokuSpec) -> np.ndarray:
    """Accept a puzzle string or an array of digits (C,); return digits (C,)."""
    if isinstance(grid, str):
        return parse_grid(grid, spec)
    g = np.asarray(grid)
    if g.shape != (spec.cells,) or g.dtype.kind not in "iu" or g.min() < 0 or g.max() > spec.n:
        raise ValueError(
            f"expected a puzzle string or {spec.cells} integer digits in 0..{spec.n}, got an "
            f"array of shape {g.shape} and dtype {g.dtype}"
        )
    return g


def _to_digits(cand: list[int]) -> np.ndarray:
    return np.array([m.bit_length() for m in cand], dtype=np.int8)  # single bit -> its digit


def find_solutions(
    grid,
    spec: SudokuSpec = SUDOKU_9,
    *,
    limit: int = 2,
    rng: np.random.Generator | None = None,
) -> list[np.ndarray]:
    """Up to ``limit`` solutions (C,) of a puzzle (string or digits); [] if there are none.

    With ``rng`` the search tries digits in random order, so the first solution of a puzzle
    with many is a random one (used to generate solved grids).

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4, format_grid
    >>> [format_grid(s, SUDOKU_4) for s in find_solutions("12..34....4.....", SUDOKU_4)]
    ['1234341221434321', '1234341223414123']
    """
    if limit < 1:
        raise ValueError(f"limit must be >= 1, got {limit}")
    tables = _tables(spec)
    cand = _initial(_as_grid(grid, spec), spec, tables)
    if cand is None:
        return []
    out: list[list[int]] = []
    _search(cand, tables, limit, out, rng)
    return [_to_digits(s) for s in out]


def count_solutions(grid, spec: SudokuSpec = SUDOKU_9, *, limit: int = 2) -> int:
    """Number of solutions, counted up to ``limit`` (so 2 means 'two or more').

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> count_solutions("12..34..........", SUDOKU_4, limit=10)
    10
    """
    return len(find_solutions(grid, spec, limit=limit))


def solve_unique(grid, spec: SudokuSpec = SUDOKU_9) -> np.ndarray:
    """The unique solution (C,); NoSolutionError or MultipleSolutionsError otherwise.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> solve_unique("1...............", SUDOKU_4)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rimppl.tasks.sudoku.solver.MultipleSolutionsError: puzzle has several solutions ...
    """
    found = find_solutions(grid, spec, limit=2)
    if not found:
        raise NoSolutionError("puzzle has no solution: its clues contradict each other")
    if len(found) > 1:
        raise MultipleSolutionsError(
            "puzzle has several solutions (at least 2); add clues to make it unique"
        )
    return found[0]


def label_puzzles(
    puzzles: Iterable,
    spec: SudokuSpec = SUDOKU_9,
    *,
    progress: bool = True,
) -> np.ndarray:
    """Solve each puzzle uniquely -> solutions (B, C) int8; errors name the puzzle's index.

    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> label_puzzles(["12..34....4....3"], SUDOKU_4, progress=False).shape
    (1, 16)
    """
    puzzles = list(puzzles)
    out = np.zeros((len(puzzles), spec.cells), dtype=np.int8)
    for i, p in enumerate(tqdm(puzzles, desc="solving", unit="puzzle", disable=not progress)):
        try:
            out[i] = solve_unique(p, spec)
        except SudokuSolveError as e:
            raise type(e)(f"puzzle {i}: {e}") from None
    return out
