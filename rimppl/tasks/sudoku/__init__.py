"""Sudoku as a task: n x n grids, parsing, files, an exact solver, generators, tokens,
augmentations, metrics and token tensors. The pieces live in this package (``grid``, ``io``,
``solver``, ``generate``, ``augment``, ``tokens``, ``metrics``, ``stream``, ``task``, ...);
import them from here.

A grid is a flat array of n*n digits (0 blank); a batch is (B, n*n). Sizes 4x4 (2x2 boxes),
6x6 (2x3) and 9x9 (3x3) are ``SUDOKU_4``, ``SUDOKU_6`` and ``SUDOKU_9`` (the default).

>>> from rimppl.tasks import sudoku as sd
>>> puzzles, solutions = sd.make_puzzles(8, 8, rng=0, spec=sd.SUDOKU_4, unique=True)
>>> p, s = sd.augment(puzzles, solutions, 0, sd.SUDOKU_4)   # one random symmetry each
>>> x, y = sd.sudoku_tensors(p, s, sd.SUDOKU_4)  # (8, 16) token tensors
>>> bool(sd.valid_solutions(y, x, sd.SUDOKU_4).all()), sd.exact_match_accuracy(y, y).item()
(True, 1.0)
>>> first = sd.decode(x, sd.SUDOKU_4)[0]  # augmented puzzles keep their unique solution
>>> bool((sd.solve_unique(first, sd.SUDOKU_4) == sd.decode(y, sd.SUDOKU_4)[0]).all())
True
"""

from __future__ import annotations

from rimppl.tasks.sudoku.augment import (
    apply_augmentation,
    augment,
    permute_digits,
    sample_augmentation,
    shuffle_bands,
    shuffle_columns_within_stacks,
    shuffle_rows_within_bands,
    shuffle_stacks,
    transpose,
)
from rimppl.tasks.sudoku.dataset import sudoku_tensors
from rimppl.tasks.sudoku.generate import (
    make_puzzle,
    make_puzzles,
    pattern_grid,
    random_solution,
    random_solutions,
)
from rimppl.tasks.sudoku.grid import (
    STANDARD_SPECS,
    SUDOKU_4,
    SUDOKU_6,
    SUDOKU_9,
    SudokuFormatError,
    SudokuSpec,
    find_conflict,
    format_grid,
    has_conflict,
    parse_batch,
    parse_grid,
    parse_solution,
)
from rimppl.tasks.sudoku.io import (
    SudokuExtreme,
    TdokuTests,
    read_sudoku_extreme,
    read_tdoku,
    read_tdoku_tests,
)
from rimppl.tasks.sudoku.metrics import blank_cell_accuracy, exact_match_accuracy, valid_solutions
from rimppl.tasks.sudoku.solver import (
    MultipleSolutionsError,
    NoSolutionError,
    SudokuSolveError,
    count_solutions,
    find_solutions,
    label_puzzles,
    solve_unique,
)
from rimppl.tasks.sudoku.tokens import BLANK, PAD, as_digits, decode, encode

__all__ = [
    "BLANK",
    "PAD",
    "STANDARD_SPECS",
    "SUDOKU_4",
    "SUDOKU_6",
    "SUDOKU_9",
    "MultipleSolutionsError",
    "NoSolutionError",
    "SudokuExtreme",
    "SudokuFormatError",
    "SudokuSolveError",
    "SudokuSpec",
    "TdokuTests",
    "apply_augmentation",
    "as_digits",
    "augment",
    "blank_cell_accuracy",
    "count_solutions",
    "decode",
    "encode",
    "exact_match_accuracy",
    "find_conflict",
    "find_solutions",
    "format_grid",
    "has_conflict",
    "label_puzzles",
    "make_puzzle",
    "make_puzzles",
    "parse_batch",
    "parse_grid",
    "parse_solution",
    "pattern_grid",
    "permute_digits",
    "random_solution",
    "random_solutions",
    "read_sudoku_extreme",
    "read_tdoku",
    "read_tdoku_tests",
    "sample_augmentation",
    "shuffle_bands",
    "shuffle_columns_within_stacks",
    "shuffle_rows_within_bands",
    "shuffle_stacks",
    "solve_unique",
    "sudoku_tensors",
    "transpose",
    "valid_solutions",
]
