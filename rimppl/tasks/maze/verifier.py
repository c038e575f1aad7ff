"""The maze verifier: is a predicted grid a valid, optimal S-G path of its input maze?

A prediction (tokens, like a label) is **valid** when

- walls, S and G are unchanged and every open cell holds either `` `` or ``o`` (so no ``o``
  on a wall, no PAD, no second S or G);
- the path cells (``o`` cells plus S and G) form one simple 4-connected S-G path: S and G
  have exactly one path neighbour each, every ``o`` exactly two, and the path cells are one
  connected piece (a connected graph with those degrees is a path from S to G; a stray ``o``
  or a loop elsewhere makes a second piece);

and **optimal** when, in addition, its length (path cells - 1 moves) equals the BFS shortest
distance of the input maze. Any shortest path passes, not only the tie rule's label.

The graded count (:func:`verify`; 0 = valid and optimal) adds up: changed cells, path cells
with the wrong number of path neighbours, pieces beyond the first, and moves beyond the
shortest distance.

>>> from rimppl.tasks.maze.encoding import encode
>>> q = encode(["S  ", " # ", "  G"]).reshape(1, 9)              # one 3x3 maze, row by row
>>> good = encode(["Soo", " #o", "  G"]).reshape(1, 9)           # right, right, down, down
>>> other = encode(["S  ", "o# ", "ooG"]).reshape(1, 9)          # down, down, right, right
>>> verify(q, good).tolist(), verify(q, other).tolist()
([0], [0])
>>> broken = encode(["So ", " # ", "  G"]).reshape(1, 9)         # the path stops short
>>> defects(q, broken)
Defects(changed=tensor([0]), degree=tensor([2]), pieces=tensor([1]), excess=tensor([0]))
>>> valid_path(q, broken).tolist()
[False]
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from rimppl.tasks.base import TaskError
from rimppl.tasks.maze.bfs import neighbour, shortest_distance
from rimppl.tasks.maze.encoding import GOAL, OPEN, PAD, PATH, START, grid_size, maze_parts

_SIDES = ("down", "left", "right", "up")


class Defects(NamedTuple):
    """Defect counts of each prediction (N,) long."""

    changed: torch.Tensor  # cells other than the open ones changed, or an open cell not ' '/o
    degree: torch.Tensor  # path cells with the wrong number of path neighbours
    pieces: torch.Tensor  # connected pieces of path cells beyond the first
    excess: torch.Tensor  # moves beyond the shortest distance (path cells - 1 - shortest)

    @property
    def total(self) -> torch.Tensor:
        return self.changed + self.degree + self.pieces + self.excess


def _check(inputs: torch.Tensor, predictions: torch.Tensor) -> int:
    if inputs.ndim != 2 or predictions.shape != inputs.shape:
        raise TaskError(
            f"maze verify: inputs {tuple(inputs.shape)} and predictions "
            f"{tuple(predictions.shape)} must both be (N, S*S)"
        )
    bad = (inputs == PATH) | (inputs == PAD)
    if bool(bad.any()):
        i = int(torch.nonzero(bad.any(1))[0])
        raise TaskError(f"maze verify: input row {i} is not a question (it has 'o' or PAD)")
    return grid_size(inputs.shape[1])


def pieces(cells: torch.Tensor) -> torch.Tensor:
    """(N,) number of 4-connected pieces of ``cells`` (N, S, S) bool.

    Label propagation with hooking and pointer jumping (as in Shiloach-Vishkin): every cell
    points to a cell of its piece with an index no larger than its own (first: itself). Each
    round, the least pointer among a cell's neighbours is written into the cell *and* into
    the cell it points to, then pointers are followed (pointer = pointer's pointer) until
    they stop changing. Pointers only decrease and stay inside their piece; at the fixpoint
    every piece points to its first cell, after a few rounds (about log of its size) rather
    than one round per cell of its length.
    """
    n, size, _ = cells.shape
    none = size * size  # pointer of cells outside every piece: a sink column
    index = torch.arange(none + 1, device=cells.device).expand(n, -1)  # (N, C + 1)
    inside = torch.cat([cells.reshape(n, none), cells.new_zeros(n, 1)], 1)
    pointer = torch.where(inside, index, none)
    while True:
        grid = pointer[:, :none].view(n, size, size)
        least = grid
        for side in _SIDES:
            least = torch.minimum(least, neighbour(grid, side, none))
        least = torch.where(inside[:, :none], least.reshape(n, none), none)
        new = pointer.clone()
        new[:, :none] = torch.minimum(new[:, :none], least)
        new.scatter_reduce_(1, pointer[:, :none], least, reduce="amin")  # hook the pointee
        while True:  # pointer jumping
            jumped = new.gather(1, new)
            if torch.equal(jumped, new):
                break
            new = jumped
        if torch.equal(new, pointer):
            return (inside & (pointer == index)).sum(1)
        pointer = new


def defects(
    inputs: torch.Tensor, predictions: torch.Tensor, shortest: torch.Tensor | None = None
) -> Defects:
    """The defects of predictions (N, L) for question tokens (N, L) (module docstring).

    ``shortest`` (N,): the inputs' BFS distances, if known (a split can compute them once).
    """
    size = _check(inputs, predictions)
    n = inputs.shape[0]
    open_, start, goal = maze_parts(inputs)
    free = inputs == OPEN
    changed = torch.where(
        free, (predictions != OPEN) & (predictions != PATH), predictions != inputs
    ).sum(1)
    ends = (inputs == START) | (inputs == GOAL)
    cells = ((free & (predictions == PATH)) | ends).view(n, size, size)  # path cells
    degree = sum(neighbour(cells, side, False).long() for side in _SIDES)  # (N, S, S)
    wanted = torch.where(ends.view(n, size, size), 1, 2)
    bad_degree = (cells & (degree != wanted)).sum((1, 2))
    if shortest is None:
        shortest = shortest_distance(open_, start, goal)
    shortest = shortest.to(inputs.device)
    length = cells.sum((1, 2)) - 1
    excess = torch.where(shortest >= 0, (length - shortest).clamp(min=0), 0)
    return Defects(changed, bad_degree, pieces(cells) - 1, excess)


def verify(
    inputs: torch.Tensor, predictions: torch.Tensor, shortest: torch.Tensor | None = None
) -> torch.Tensor:
    """(N,) graded defects; 0 = a valid and optimal S-G path."""
    return defects(inputs, predictions, shortest).total


def valid_path(inputs: torch.Tensor, predictions: torch.Tensor) -> torch.Tensor:
    """(N,) bool: a valid simple S-G path of any length (unchanged maze, one piece)."""
    no_bfs = torch.zeros(inputs.shape[0], dtype=torch.long, device=inputs.device)
    d = defects(inputs, predictions, shortest=no_bfs)  # the length does not matter here
    return (d.changed == 0) & (d.degree == 0) & (d.pieces == 0)
