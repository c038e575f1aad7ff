"""Maze CSV files in the reference format: ``source,q,a,rating``.

One row per maze: ``q`` and ``a`` are S*S-character strings over ``# SGo`` (row-major, row 0
at the top); ``q`` is the maze (walls ``#``, open `` ``, start ``S``, goal ``G``), ``a`` the
same string with ``o`` on the cells of a shortest S-G path (S and G kept); ``rating`` is
the path's length in moves. ``rimppl data maze`` writes such files (atomically: a temporary
file, fsync, replace), the published Maze-Hard copies have the same header, and the reader
takes any S (inferred from the string length, the same for every row).

The reader checks everything and drops nothing: a bad row fails with the file, the line and
the problem (a byte that is not UTF-8, a wrong header, a ragged or non-square length,
characters outside ``# SGo``, not exactly one S and one G, ``o`` in q, an ``a`` that differs
from q anywhere but ``o`` on open cells, an ``a`` that is not a shortest S-G path, a rating
that is not the path length).

>>> import os, tempfile
>>> from rimppl.tasks.maze.encoding import Mazes, encode
>>> path = os.path.join(tempfile.mkdtemp(), "mazes.csv")
>>> _ = open(path, "w").write("source,q,a,rating\\nme,S G#,SoG #,2\\n")
>>> read_maze_csv(path)
Traceback (most recent call last):
...
rimppl.tasks.maze.io.MazeFormatError: ...mazes.csv:2: q has 4 characters, a has 5
>>> q, a = encode(["S #G"]).numpy(), encode(["So#G"]).numpy()  # 2x2: rows "S ", "#G"
>>> write_maze_csv(path, Mazes(q, a, [2], ("toy",)))
>>> print(open(path).read(), end="")
source,q,a,rating
toy,S #G,So#G,2
>>> m = read_maze_csv(path)
>>> m.size, m.ratings.tolist(), m.sources
(2, [2], ('toy',))
"""

from __future__ import annotations

import csv
import io
import os

import numpy as np
import torch

from rimppl.files import atomic_write
from rimppl.tasks.base import TaskError
from rimppl.tasks.maze.encoding import CHARSET, PATH, Mazes, decode, encode, grid_size
from rimppl.tasks.maze.verifier import defects

HEADER = ["source", "q", "a", "rating"]


class MazeFormatError(TaskError):
    """A maze file that does not follow the format (the message names file, line, problem)."""


def format_maze_csv(mazes: Mazes) -> str:
    """The CSV text of ``mazes`` (header and one row each)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(HEADER)
    q, a = decode(mazes.inputs), decode(mazes.labels)
    for source, qi, ai, r in zip(mazes.sources, q, a, mazes.ratings, strict=True):
        writer.writerow([source, qi, ai, int(r)])
    return out.getvalue()


def write_maze_csv(path: str | os.PathLike, mazes: Mazes) -> None:
    """Write ``mazes`` to ``path`` atomically (temporary file, fsync, replace)."""
    atomic_write(path, format_maze_csv(mazes).encode("ascii"))


def _cell(index: int, size: int) -> str:
    r, c = divmod(index, size)
    return f"row {r}, column {c}"


def _check_row(q: str, a: str, length: int | None, where: str) -> None:
    """Structural checks of one row (cheap string operations)."""
    if len(q) != len(a):
        raise MazeFormatError(f"{where}: q has {len(q)} characters, a has {len(a)}")
    if length is not None and len(q) != length:
        raise MazeFormatError(
            f"{where}: ragged file: q has {len(q)} characters, the first row has {length}"
        )
    try:
        size = grid_size(len(q))
    except TaskError:
        raise MazeFormatError(
            f"{where}: q has {len(q)} characters, not S*S for any grid size S"
        ) from None
    for name, text in (("q", q), ("a", a)):
        bad = set(text) - set(CHARSET)
        if bad:
            first = min(text.index(ch) for ch in bad)
            raise MazeFormatError(
                f"{where}: {name} has {text[first]!r} at {_cell(first, size)}; "
                f"cells must be one of {CHARSET!r}"
            )
    if "o" in q:
        raise MazeFormatError(
            f"{where}: q has a path cell 'o' at {_cell(q.index('o'), size)}; q shows no path"
        )
    for ch in "SG":
        if q.count(ch) != 1:
            raise MazeFormatError(f"{where}: q has {q.count(ch)} {ch!r} cells, it needs exactly 1")
    for i, (x, y) in enumerate(zip(q, a, strict=True)):
        if x != y and not (x == " " and y == "o"):
            raise MazeFormatError(
                f"{where}: a differs from q at {_cell(i, size)} (q {x!r}, a {y!r}); a may only "
                "put 'o' on open cells"
            )


def read_maze_csv(
    path: str | os.PathLike, *, limit: int | None = None, check_rating: bool = True
) -> Mazes:
    """Read and check a maze CSV (at most ``limit`` rows: the first ones).

    ``check_rating=False`` accepts any integer rating (for copies of files whose rating
    means something else than the path length).
    """
    path = os.fspath(path)
    try:
        return _read_maze_csv(path, limit, check_rating)
    except UnicodeDecodeError:  # raised mid-stream: locate the byte in the file itself
        raise MazeFormatError(_not_utf8(path)) from None


def _not_utf8(path: str) -> str:
    """The message for a file that is not UTF-8: its first bad byte, by line and column."""
    with open(path, "rb") as f:
        raw = f.read()
    try:
        raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        before = raw[: err.start].decode("utf-8-sig")
        line, column = before.count("\n") + 1, len(before) - before.rfind("\n")
        return (
            f"{path}:{line}: is not UTF-8 text (byte {raw[err.start]:#04x} at column {column}: "
            f"{err.reason}): save the file as UTF-8"
        )
    return f"{path}: is not UTF-8 text"  # the file changed while it was read


def _read_maze_csv(path: str, limit: int | None, check_rating: bool) -> Mazes:
    sources, qs, as_, ratings, lines = [], [], [], [], []
    with open(path, newline="", encoding="utf-8-sig") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or [h.strip() for h in header] != HEADER:
            got = ",".join(header) if header else "an empty file"
            raise MazeFormatError(f"{path}:1: expected the header {','.join(HEADER)}, got {got}")
        for row in reader:
            if limit is not None and len(qs) >= limit:
                break
            where = f"{path}:{reader.line_num}"
            if not row:
                raise MazeFormatError(f"{where}: blank line (every line must be a maze)")
            if len(row) != 4:
                raise MazeFormatError(
                    f"{where}: expected 4 fields (source,q,a,rating), got {len(row)}"
                )
            source, q, a, rating = row
            _check_row(q, a, len(qs[0]) if qs else None, where)
            try:
                ratings.append(int(rating))
            except ValueError:
                raise MazeFormatError(f"{where}: rating {rating!r} is not an integer") from None
            sources.append(source)
            qs.append(q)
            as_.append(a)
            lines.append(reader.line_num)
    inputs, labels = encode(qs), encode(as_)
    if len(qs):
        _check_paths(inputs, labels, np.array(ratings), lines, path, check_rating)
    return Mazes(
        inputs.numpy().astype(np.uint8),
        labels.numpy().astype(np.uint8),
        np.array(ratings, dtype=np.int64),
        tuple(sources),
    )


def _check_paths(inputs: torch.Tensor, labels: torch.Tensor, ratings, lines, path, check_rating):
    """Every label must be a shortest S-G path, its length the rating (batched)."""
    d = defects(inputs, labels)
    total = d.total
    if bool((total > 0).any()):
        i = int(torch.nonzero(total > 0)[0])
        problems = []
        if d.degree[i] or d.pieces[i]:
            problems.append("the 'o' cells and S, G do not form one simple S-G path")
        if d.excess[i]:
            extra = int(d.excess[i])
            problems.append(f"{extra} move{'s' * (extra != 1)} longer than the shortest path")
        raise MazeFormatError(
            f"{path}:{lines[i]}: a is not a shortest path ({'; '.join(problems)})"
        )
    length = (labels == PATH).sum(1).numpy() + 1
    if check_rating and (length != ratings).any():
        i = int(np.nonzero(length != ratings)[0][0])
        raise MazeFormatError(
            f"{path}:{lines[i]}: rating {ratings[i]} is not the label's path length "
            f"({length[i]} moves); pass check_rating=False if the file's ratings mean something "
            "else"
        )
