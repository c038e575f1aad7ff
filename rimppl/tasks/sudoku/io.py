"""Readers for Sudoku files: the Sudoku-Extreme CSV and tdoku's puzzle lists.

- Sudoku-Extreme (sapientinc/sudoku-extreme): CSV with header ``source,question,answer,rating``;
  questions and answers are 81-character strings, ratings integers.
- tdoku collections: one puzzle per line; ``#`` comments and blank lines are skipped, CRLF is
  fine. tdoku's ``test_puzzles`` lines read ``puzzle:num_solutions[:solution]``.

Errors are SudokuFormatError naming the file and line.

>>> import os, tempfile
>>> path = os.path.join(tempfile.mkdtemp(), "toy.csv")
>>> _ = open(path, "w").write("source,question,answer,rating\\n"
...     "toy,12..34....4....3,1234341223414123,0\\n")
>>> from rimppl.tasks.sudoku.grid import SUDOKU_4
>>> read_sudoku_extreme(path, SUDOKU_4).answers.shape
(1, 16)
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass

import numpy as np

from rimppl.tasks.sudoku.grid import SUDOKU_9, SudokuFormatError, SudokuSpec, parse_batch

SUDOKU_EXTREME_HEADER = ["source", "question", "answer", "rating"]


@dataclass(frozen=True)
class SudokuExtreme:
    """The rows of a Sudoku-Extreme CSV: questions and answers (B, C) int8 digits."""

    sources: list[str]
    questions: np.ndarray
    answers: np.ndarray
    ratings: np.ndarray  # (B,) int64

    def __len__(self) -> int:
        return len(self.sources)


@dataclass(frozen=True)
class TdokuTests:
    """tdoku's test_puzzles: puzzles (B, C), solution counts (B,), solutions (B, C).

    A row of ``solutions`` is all zeros where the file gives no solution (puzzles with 0 or
    several solutions); ``has_solution`` marks the others.
    """

    puzzles: np.ndarray
    num_solutions: np.ndarray
    solutions: np.ndarray

    @property
    def has_solution(self) -> np.ndarray:
        return self.solutions.any(axis=1)

    def __len__(self) -> int:
        return len(self.puzzles)


def check_answers_agree(
    questions: np.ndarray, answers: np.ndarray, spec: SudokuSpec, locate
) -> None:
    """Raise SudokuFormatError at the first answer (B, C) that changes a clue of its question."""
    clash = (questions != 0) & (questions != answers)  # (B, C)
    if clash.any():
        i, cell = (int(v) for v in np.argwhere(clash)[0])
        raise SudokuFormatError(
            f"{locate(i)}: answer disagrees with the question at {spec.cell_name(cell)} "
            f"(clue {questions[i, cell]}, answer {answers[i, cell]})"
        )


def _parse_rows(rows: list, spec: SudokuSpec, path) -> tuple[np.ndarray, np.ndarray]:
    """Questions and answers (B, C) of (line, question, answer) rows, checked together."""
    lines = [r[0] for r in rows]
    q = parse_batch([r[1] for r in rows], spec, locate=lambda i: f"{path}:{lines[i]}: question")
    a = parse_batch(
        [r[2] for r in rows], spec, solved=True, locate=lambda i: f"{path}:{lines[i]}: answer"
    )
    check_answers_agree(q, a, spec, lambda i: f"{path}:{lines[i]}")
    return q, a


def read_sudoku_extreme(
    path: str | os.PathLike,
    spec: SudokuSpec = SUDOKU_9,
    *,
    limit: int | None = None,
    chunk: int = 1 << 16,
) -> SudokuExtreme:
    """Read and validate a Sudoku-Extreme CSV (optionally only its first ``limit`` rows).

    Every question must be a well-formed puzzle, every answer a complete valid grid that keeps
    the question's clues, every rating an integer. Rows are parsed ``chunk`` at a time, so the
    3.8M-row train.csv never sits in memory as Python strings.
    """
    sources, ratings, pending, parts = [], [], [], []
    with open(path, newline="", encoding="utf-8-sig") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or [h.strip() for h in header] != SUDOKU_EXTREME_HEADER:
            raise SudokuFormatError(
                f"{path}:1: expected the header {','.join(SUDOKU_EXTREME_HEADER)}, got "
                f"{','.join(header or []) or 'an empty file'}"
            )
        for row in reader:
            if limit is not None and len(sources) >= limit:
                break
            if not row:
                continue
            if len(row) != 4:
                raise SudokuFormatError(
                    f"{path}:{reader.line_num}: expected 4 fields, got {len(row)}: {row!r}"
                )
            source, question, answer, rating = row
            try:
                ratings.append(int(rating))
            except ValueError:
                raise SudokuFormatError(
                    f"{path}:{reader.line_num}: rating must be an integer, got {rating!r}"
                ) from None
            sources.append(source)
            pending.append((reader.line_num, question, answer))
            if len(pending) == chunk:
                parts.append(_parse_rows(pending, spec, path))
                pending = []
    if not sources:  # an empty split would score NaN (and blank 0) as if evaluated
        raise SudokuFormatError(
            f"{path}: no puzzles after the header: give the file at least one "
            "source,question,answer,rating row"
        )
    parts.append(_parse_rows(pending, spec, path))
    questions = np.concatenate([q for q, _ in parts])  # (B, C)
    answers = np.concatenate([a for _, a in parts])  # (B, C)
    return SudokuExtreme(sources, questions, answers, np.asarray(ratings, dtype=np.int64))


def _puzzle_lines(path: str | os.PathLike, limit: int | None):
    """(line number, text) of each non-comment, non-blank line, at most ``limit`` of them."""
    out = []
    with open(path, encoding="utf-8", errors="replace") as f:  # universal newlines: CRLF ok
        for num, line in enumerate(f, start=1):
            if limit is not None and len(out) >= limit:
                break
            text = line.strip()
            if text and not text.startswith("#"):
                out.append((num, text))
    return out


def read_tdoku(
    path: str | os.PathLike, spec: SudokuSpec = SUDOKU_9, *, limit: int | None = None
) -> np.ndarray:
    """Read a tdoku puzzle list -> puzzles (B, C) int8 (first ``limit`` puzzles if given).

    >>> import os, tempfile
    >>> path = os.path.join(tempfile.mkdtemp(), "toy")
    >>> _ = open(path, "w").write("# a comment\\r\\n\\r\\n12..34....4....3\\r\\n")
    >>> from rimppl.tasks.sudoku.grid import SUDOKU_4
    >>> read_tdoku(path, SUDOKU_4).shape
    (1, 16)
    """
    lines = _puzzle_lines(path, limit)
    if not lines:
        raise SudokuFormatError(
            f"{path}: no puzzles (only blank or '#' lines): give it one puzzle a line"
        )
    if lines and ":" in lines[0][1]:
        raise SudokuFormatError(
            f"{path}:{lines[0][0]}: a ':' separated line; this looks like tdoku's test_puzzles "
            f"format, read it with read_tdoku_tests"
        )
    return parse_batch([t for _, t in lines], spec, locate=lambda i: f"{path}:{lines[i][0]}")


def read_tdoku_tests(path: str | os.PathLike, spec: SudokuSpec = SUDOKU_9) -> TdokuTests:
    """Read tdoku's test_puzzles (``puzzle:num_solutions[:solution]`` per line).

    A solution is checked to be a complete valid grid keeping the puzzle's clues, and may only
    be given when num_solutions is 1.
    """
    lines = _puzzle_lines(path, None)
    if not lines:
        raise SudokuFormatError(
            f"{path}: no puzzles (only blank or '#' lines): give it one puzzle:num_solutions a line"
        )
    puzzles, counts, sols = [], [], []
    for num, text in lines:
        fields = text.split(":")
        if len(fields) not in (2, 3):
            raise SudokuFormatError(
                f"{path}:{num}: expected puzzle:num_solutions[:solution], got {len(fields)} "
                f"':'-separated fields"
            )
        if not fields[1].isdigit():
            raise SudokuFormatError(
                f"{path}:{num}: num_solutions must be a non-negative integer, got {fields[1]!r}"
            )
        if len(fields) == 3 and int(fields[1]) != 1:
            raise SudokuFormatError(
                f"{path}:{num}: a solution is given but num_solutions is {fields[1]}, not 1"
            )
        puzzles.append(fields[0])
        counts.append(int(fields[1]))
        sols.append(fields[2] if len(fields) == 3 else None)
    locate = lambda i: f"{path}:{lines[i][0]}"  # noqa: E731
    p = parse_batch(puzzles, spec, locate=locate)
    given = [i for i, s in enumerate(sols) if s is not None]
    s = np.zeros_like(p)
    where = lambda j: f"{locate(given[j])}: solution"  # noqa: E731
    s[given] = parse_batch([sols[i] for i in given], spec, solved=True, locate=where)
    check_answers_agree(p[given], s[given], spec, lambda j: locate(given[j]))
    return TdokuTests(p, np.asarray(counts, dtype=np.int64), s)
