"""The reference Maze-Hard encoding: characters ``# SGo`` as tokens 1..5, PAD 0.

A maze is an S x S grid flattened row by row (row 0 at the top) into S*S cells. The input
(``q``) shows walls ``#``, open cells `` ``, the start ``S`` and the goal ``G``; the label
(``a``) is the same grid with ``o`` on the cells of the path between S and G (S and G kept).
Every cell is supervised and every row has puzzle identifier 0 (one identifier in all).

====  =====  ==========
char  token  meaning
====  =====  ==========
      0      PAD (never in a maze)
``#`` 1      wall
`` `` 2      open
``S`` 3      start
``G`` 4      goal
``o`` 5      path
====  =====  ==========

>>> tokens = encode(["S #G", "So#G"])
>>> tokens.tolist()
[[3, 2, 1, 4], [3, 5, 1, 4]]
>>> decode(tokens)
['S #G', 'So#G']
>>> grid_size(900), VOCAB_SIZE
(30, 6)
>>> open_, start, goal = maze_parts(tokens[:1])
>>> open_.tolist(), start.tolist(), goal.tolist()     # (N, S, S) open cells, flat S and G
([[[True, True], [False, True]]], [0], [3])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from rimppl.tasks.base import TaskError

CHARSET = "# SGo"
PAD, WALL, OPEN, START, GOAL, PATH = 0, 1, 2, 3, 4, 5
VOCAB_SIZE = 6

# byte value -> token (0 for characters outside the charset: PAD never occurs in a maze)
_TOKEN_OF_BYTE = np.zeros(256, dtype=np.uint8)
for _i, _c in enumerate(CHARSET):
    _TOKEN_OF_BYTE[ord(_c)] = _i + 1
_BYTE_OF_TOKEN = np.frombuffer(("?" + CHARSET).encode(), dtype=np.uint8)


@dataclass(frozen=True)
class Mazes:
    """Rows of a maze data set: input and label tokens (N, S*S) uint8, the shortest-path
    length in moves of each row (N,) and where each row came from (the CSV's ``source``)."""

    inputs: np.ndarray
    labels: np.ndarray
    ratings: np.ndarray
    sources: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.inputs)

    @property
    def size(self) -> int:
        return grid_size(self.inputs.shape[1])

    def layouts(self) -> list[bytes]:
        """One key per row: its wall layout (equal keys, equal walls)."""
        return layout_keys(self.inputs)


def layout_keys(tokens: np.ndarray | torch.Tensor) -> list[bytes]:
    """One key per row of (N, L) tokens: the bit-packed wall layout."""
    walls = np.asarray(tokens.cpu() if isinstance(tokens, torch.Tensor) else tokens) == WALL
    return [row.tobytes() for row in np.packbits(walls, axis=1)]


def grid_size(length: int) -> int:
    """S of a maze of ``length`` = S*S cells; a length that is not a square fails."""
    size = math.isqrt(length)
    if size * size != length or size < 1:
        raise TaskError(f"a maze has S*S cells; {length} is not a square")
    return size


def encode(rows: Sequence[str]) -> torch.Tensor:
    """(N, L) long tokens of N equally long strings over ``# SGo``."""
    if not rows:
        return torch.zeros(0, 0, dtype=torch.long)
    length = len(rows[0])
    for i, row in enumerate(rows):
        if len(row) != length:
            raise TaskError(f"maze row {i} has {len(row)} characters, row 0 has {length}")
        bad = set(row) - set(CHARSET)
        if bad:
            raise TaskError(f"maze row {i} has characters {sorted(bad)} outside {CHARSET!r}")
    data = np.frombuffer("".join(rows).encode("ascii"), dtype=np.uint8).reshape(len(rows), -1)
    return torch.from_numpy(_TOKEN_OF_BYTE[data].astype(np.int64))


def decode(tokens: torch.Tensor | np.ndarray) -> list[str]:
    """The strings of (N, L) tokens; a token outside 1..5 (PAD included) fails."""
    arr = np.asarray(tokens.cpu() if isinstance(tokens, torch.Tensor) else tokens)
    if arr.ndim != 2:
        raise TaskError(f"decode needs (N, L) tokens, got shape {arr.shape}")
    bad = (arr < WALL) | (arr > PATH)
    if bad.any():
        i, j = (int(v) for v in np.argwhere(bad)[0])
        raise TaskError(f"token {arr[i, j]} at row {i}, cell {j} is not a maze character (1..5)")
    chars = _BYTE_OF_TOKEN[arr.astype(np.int64)]
    return [row.tobytes().decode("ascii") for row in chars]


def maze_parts(tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Open cells (N, S, S) bool (open, S, G and path cells), flat start (N,) and goal (N,).

    Each row must hold exactly one ``S`` and one ``G``.
    """
    if tokens.ndim != 2:
        raise TaskError(f"maze tokens must be (N, L), got shape {tuple(tokens.shape)}")
    n, length = tokens.shape
    size = grid_size(length)
    for token, name in ((START, "S"), (GOAL, "G")):
        count = (tokens == token).sum(-1)  # (N,)
        if n and not bool((count == 1).all()):
            i = int(torch.nonzero(count != 1)[0])
            raise TaskError(f"maze row {i} has {int(count[i])} {name!r} cells; it needs exactly 1")
    start = (tokens == START).long().argmax(-1)
    goal = (tokens == GOAL).long().argmax(-1)
    open_ = ((tokens >= OPEN) & (tokens <= PATH)).reshape(n, size, size)
    return open_, start, goal
