"""Sudoku geometry and parsing: a spec for n x n grids, strings <-> digit arrays.

A grid is a flat int8 array of n*n digits in row-major order, 0 for a blank and 1..n for a
digit; a batch is a (B, n*n) array. ``SudokuSpec(box_rows, box_cols)`` carries the geometry
(n = box_rows * box_cols) and the index tables every other module uses: ``units`` (the 3n
rows, columns and boxes) and ``peers`` (the cells sharing a unit with each cell).

>>> from rimppl.tasks.sudoku.grid import SUDOKU_4, parse_grid, format_grid
>>> g = parse_grid("12..34..........", SUDOKU_4)
>>> g.reshape(4, 4)[0].tolist()
[1, 2, 0, 0]
>>> format_grid(g, SUDOKU_4)
'12..34..........'
>>> parse_grid("11..............", SUDOKU_4)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
rimppl.tasks.sudoku.grid.SudokuFormatError: contradictory clues: digit 1 appears twice in row 1 ...
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rimppl.errors import RimError

BLANK_CHARS = ".0"


class SudokuFormatError(RimError, ValueError):
    """A puzzle or solution text that is not a well-formed grid (the message says why)."""


@dataclass(frozen=True)
class SudokuSpec:
    """Geometry of an n x n Sudoku whose boxes are box_rows tall and box_cols wide.

    Rows come in ``bands`` of box_rows rows, columns in ``stacks`` of box_cols columns. Cells
    are written one character each, so n is at most 9.

    >>> s = SudokuSpec(2, 3)
    >>> s.n, s.cells, s.vocab_size, s.bands, s.stacks
    (6, 36, 8, 3, 2)
    >>> s.units.shape, s.peers.shape
    ((18, 6), (36, 12))
    """

    box_rows: int
    box_cols: int

    def __post_init__(self):
        for name in ("box_rows", "box_cols"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"SudokuSpec.{name} must be a positive int, got {v!r}")
        if self.n < 2 or self.n > 9:
            raise ValueError(
                f"SudokuSpec supports 2 <= n <= 9 (one character per cell), got "
                f"{self.box_rows}x{self.box_cols} boxes, n = {self.n}"
            )

    @property
    def n(self) -> int:
        """Side length and number of digits."""
        return self.box_rows * self.box_cols

    @property
    def cells(self) -> int:
        return self.n * self.n

    @property
    def vocab_size(self) -> int:
        """Token vocabulary: PAD, blank and the n digits."""
        return self.n + 2

    @property
    def bands(self) -> int:
        """Number of horizontal bands (groups of box_rows rows)."""
        return self.n // self.box_rows

    @property
    def stacks(self) -> int:
        """Number of vertical stacks (groups of box_cols columns)."""
        return self.n // self.box_cols

    @cached_property
    def units(self) -> np.ndarray:
        """Cell indices of the n rows, then n columns, then n boxes: (3n, n)."""
        n, br, bc = self.n, self.box_rows, self.box_cols
        grid = np.arange(self.cells).reshape(n, n)
        # (bands, br, stacks, bc) -> (bands, stacks, br, bc): one box per (band, stack).
        boxes = grid.reshape(self.bands, br, self.stacks, bc).transpose(0, 2, 1, 3)
        units = np.concatenate([grid, grid.T, boxes.reshape(n, n)])
        units.flags.writeable = False
        return units

    @cached_property
    def peers(self) -> np.ndarray:
        """For each cell, the other cells sharing a row, column or box: (cells, num_peers)."""
        member = np.zeros((self.cells, self.cells), dtype=bool)
        for unit in self.units:
            member[np.ix_(unit, unit)] = True
        np.fill_diagonal(member, False)
        peers = np.nonzero(member)[1].reshape(self.cells, -1)
        peers.flags.writeable = False
        return peers

    def cell_name(self, i: int) -> str:
        """1-based row/column name of flat cell i, e.g. 'r3c7'."""
        return f"r{i // self.n + 1}c{i % self.n + 1}"

    def unit_name(self, u: int) -> str:
        """Human name of unit u (an index into ``units``), e.g. 'row 3' or 'box 5'."""
        kind = ("row", "column", "box")[u // self.n]
        return f"{kind} {u % self.n + 1}"


SUDOKU_4 = SudokuSpec(2, 2)
SUDOKU_6 = SudokuSpec(2, 3)
SUDOKU_9 = SudokuSpec(3, 3)
STANDARD_SPECS = {4: SUDOKU_4, 6: SUDOKU_6, 9: SUDOKU_9}


def _lookup_table(spec: SudokuSpec) -> np.ndarray:
    """Byte -> digit (0 blank, 1..n), -1 for characters that are not allowed."""
    lut = np.full(256, -1, dtype=np.int8)
    for ch in BLANK_CHARS:
        lut[ord(ch)] = 0
    lut[ord("1") : ord("1") + spec.n] = np.arange(1, spec.n + 1)
    return lut


def find_conflict(grid: np.ndarray, spec: SudokuSpec = SUDOKU_9) -> str | None:
    """Describe the first digit repeated in a row, column or box of grid (C,), or None.

    >>> g = np.zeros(16, dtype=np.int8); g[[0, 4]] = 3
    >>> find_conflict(g, SUDOKU_4)
    'digit 3 appears twice in column 1 (r1c1 and r2c1)'
    """
    for u, unit in enumerate(spec.units):
        seen: dict[int, int] = {}
        for cell in unit.tolist():
            d = int(grid[cell])
            if d and d in seen:
                where = f"{spec.cell_name(seen[d])} and {spec.cell_name(cell)}"
                return f"digit {d} appears twice in {spec.unit_name(u)} ({where})"
            seen[d] = cell
    return None


def has_conflict(grids: np.ndarray, spec: SudokuSpec = SUDOKU_9) -> np.ndarray:
    """Batched check: does any unit of each grid (B, C) repeat a non-blank digit? -> (B,) bool.

    >>> g = np.zeros((2, 16), dtype=np.int8); g[1, [0, 5]] = 2
    >>> has_conflict(g, SUDOKU_4).tolist()
    [False, True]
    """
    vals = np.sort(grids[:, spec.units], axis=-1)  # (B, 3n, n), blanks sort first
    dup = (vals[..., 1:] == vals[..., :-1]) & (vals[..., 1:] > 0)  # (B, 3n, n-1)
    return dup.any(axis=(1, 2))


def _check_text(text: str, spec: SudokuSpec, solved: bool) -> np.ndarray:
    """Parse one grid with a precise error message; the slow path of every parser."""
    s = text.strip()
    if len(s) != spec.cells:
        raise SudokuFormatError(
            f"wrong length: expected {spec.cells} characters for a {spec.n}x{spec.n} grid, "
            f"got {len(s)}"
        )
    lut = _lookup_table(spec)
    digits = np.empty(spec.cells, dtype=np.int8)
    for i, ch in enumerate(s):
        d = lut[ord(ch)] if ord(ch) < 256 else -1
        if d < 0:
            raise SudokuFormatError(
                f"bad character {ch!r} at index {i} ({spec.cell_name(i)}); use '.' or '0' for "
                f"a blank and 1..{spec.n} for a digit"
            )
        digits[i] = d
    conflict = find_conflict(digits, spec)
    if conflict is not None:
        kind = "invalid solution" if solved else "contradictory clues"
        raise SudokuFormatError(f"{kind}: {conflict}")
    if solved and (digits == 0).any():
        first = int(np.argmax(digits == 0))
        raise SudokuFormatError(
            f"incomplete solution: {int((digits == 0).sum())} blank cells, first at "
            f"{spec.cell_name(first)}"
        )
    return digits


def parse_grid(text: str, spec: SudokuSpec = SUDOKU_9) -> np.ndarray:
    """Parse a puzzle string ('.' or '0' blank, 1..n digits) into digits (C,) int8.

    Surrounding whitespace is ignored. Raises SudokuFormatError for a wrong length, a bad
    character or two equal clues in one row, column or box.

    >>> parse_grid("1234341221434321", SUDOKU_4)[:4]
    array([1, 2, 3, 4], dtype=int8)
    >>> parse_grid("123", SUDOKU_4)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rimppl.tasks.sudoku.grid.SudokuFormatError: wrong length: expected 16 characters ... got 3
    """
    return _check_text(text, spec, solved=False)


def parse_solution(text: str, spec: SudokuSpec = SUDOKU_9) -> np.ndarray:
    """Parse a solution string: like parse_grid, but every cell must be filled.

    >>> parse_solution("1234341221434321", SUDOKU_4).reshape(4, 4)[:, 0].tolist()
    [1, 3, 2, 4]
    >>> parse_solution("123434122143432.", SUDOKU_4)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rimppl.tasks.sudoku.grid.SudokuFormatError: incomplete solution: 1 blank cells, ... r4c4
    """
    return _check_text(text, spec, solved=True)


def parse_batch(
    texts: Sequence[str],
    spec: SudokuSpec = SUDOKU_9,
    *,
    solved: bool = False,
    locate: Callable[[int], str] | None = None,
) -> np.ndarray:
    """Parse many grid strings at once into (B, C) int8; errors name the failing entry.

    Well-formed input takes a vectorised path; on any problem the first bad entry is parsed
    again one character at a time to produce the message, prefixed with ``locate(i)``
    (default ``'grid i'``). ``solved=True`` asks for complete grids, as parse_solution.

    >>> parse_batch(["12..34..........", "....34.......... "], SUDOKU_4).shape
    (2, 16)
    >>> bad = ["." * 16, "x" * 16]
    >>> parse_batch(bad, SUDOKU_4, locate=lambda i: f"line {i}")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rimppl.tasks.sudoku.grid.SudokuFormatError: line 1: bad character 'x' at index 0 (r1c1); ...
    """
    stripped = [t.strip() for t in texts]
    if not stripped:
        return np.zeros((0, spec.cells), dtype=np.int8)
    ok = all(len(s) == spec.cells for s in stripped)
    if ok:
        # Non-ASCII characters become '?', which the table rejects, so the slow path reports them.
        buf = np.frombuffer("".join(stripped).encode("ascii", errors="replace"), np.uint8)
        grids = _lookup_table(spec)[buf].reshape(len(stripped), spec.cells)  # (B, C)
        bad = (grids < 0).any(axis=1) | has_conflict(grids, spec)
        if solved:
            bad |= (grids == 0).any(axis=1)
        if not bad.any():
            return grids
        order = np.flatnonzero(bad)
    else:
        order = range(len(stripped))
    locate = locate or (lambda i: f"grid {i}")
    for i in order:
        try:
            _check_text(stripped[i], spec, solved)
        except SudokuFormatError as e:
            raise SudokuFormatError(f"{locate(int(i))}: {e}") from None
    raise AssertionError("unreachable: the fast path flagged a grid the slow path accepts")


def format_grid(grid: np.ndarray, spec: SudokuSpec = SUDOKU_9) -> str:
    """Digits (C,) -> the one-line string form, '.' for blanks.

    >>> format_grid(np.array([1, 0, 0, 2] + [0] * 12), SUDOKU_4)
    '1..2............'
    """
    grid = np.asarray(grid)
    if grid.shape != (spec.cells,):
        raise ValueError(f"expected a grid of shape ({spec.cells},), got {grid.shape}")
    return "".join(".123456789"[d] for d in grid.tolist())
