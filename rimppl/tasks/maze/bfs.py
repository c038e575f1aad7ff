"""Breadth-first search on batches of mazes, and the one tie rule that labels a shortest path.

Moves go to the 4 neighbours; outside the grid counts as wall. Grids are (N, S, S) bool
tensors of open cells (S, G and path cells are open); start and goal are flat cell indices
(N,) (row-major, row 0 at the top). Everything is batched over mazes; the only Python loop
runs over BFS levels (or path steps).

**The tie rule.** A maze usually has several shortest S-G paths; exact-match training needs
one fixed choice. Ours is a first-in-first-out BFS from S that scans each cell's neighbours
in the order Down (row + 1), Left (column - 1), Right (column + 1), Up (row - 1) and keeps
each cell's *first discoverer* as its parent; the labelled path is the parent chain from G
back to S. A third-party analysis reports that this rule reproduces the published
Maze-Hard labels 2000/2000; we could not check that here (we do not have the files):
``tests/test_maze_io.py`` checks it whenever a copy sits in ``shared/data/maze-30x30-hard-1k``.

:func:`tie_rule_paths` runs that queue level-synchronously and batched: a cell found at level
d was discovered by its level-(d-1) neighbour that the queue served first, and the queue order
within level d is the order of (queue rank of the parent, direction index of the move).

>>> import torch
>>> open_ = torch.tensor([[[1, 1, 1],
...                        [1, 0, 1],
...                        [1, 1, 1]]], dtype=torch.bool)
>>> start, goal = torch.tensor([0]), torch.tensor([8])       # top-left to bottom-right
>>> distances(open_, start)[0].tolist()
[[0, 1, 2], [1, -1, 3], [2, 3, 4]]
>>> path, length = tie_rule_paths(open_, start, goal)         # Down is scanned first
>>> path[0].int().tolist(), length.tolist()
([[0, 0, 0], [1, 0, 0], [1, 1, 0]], [4])
"""

from __future__ import annotations

import torch

from rimppl.tasks.base import TaskError

DIRECTIONS = ("down", "left", "right", "up")  # the scan order of the tie rule


def neighbour(x: torch.Tensor, direction: str, fill) -> torch.Tensor:
    """(N, S, S): at every cell, the value of ``x`` at its neighbour in ``direction``
    (``fill`` beyond the edge). ``neighbour(x, "down")[r, c] == x[r + 1, c]``."""
    y = torch.full_like(x, fill)
    if direction == "down":
        y[:, :-1, :] = x[:, 1:, :]
    elif direction == "up":
        y[:, 1:, :] = x[:, :-1, :]
    elif direction == "left":
        y[:, :, 1:] = x[:, :, :-1]
    elif direction == "right":
        y[:, :, :-1] = x[:, :, 1:]
    else:
        raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}")
    return y


def adjacent(cells: torch.Tensor) -> torch.Tensor:
    """(N, S, S) bool: cells with at least one 4-neighbour in ``cells``."""
    return (
        neighbour(cells, "down", False)
        | neighbour(cells, "left", False)
        | neighbour(cells, "right", False)
        | neighbour(cells, "up", False)
    )


def _check(open_: torch.Tensor, *cells: torch.Tensor) -> None:
    if open_.ndim != 3 or open_.shape[1] != open_.shape[2] or open_.dtype != torch.bool:
        raise TaskError(f"open cells must be a bool (N, S, S) tensor, got {tuple(open_.shape)}")
    n, size = open_.shape[0], open_.shape[1]
    for c in cells:
        if c.shape != (n,) or (n and (int(c.min()) < 0 or int(c.max()) >= size * size)):
            raise TaskError(f"cell indices must be (N,) = ({n},) in 0..{size * size - 1}")


def _one_hot(index: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    out = torch.zeros(
        like.shape[0], like.shape[1] * like.shape[2], dtype=torch.bool, device=like.device
    )
    out[torch.arange(len(index), device=like.device), index] = True
    return out.view_as(like)


def distances(
    open_: torch.Tensor, start: torch.Tensor, goal: torch.Tensor | None = None
) -> torch.Tensor:
    """(N, S, S) long BFS distance (moves) from ``start``; -1 where unreachable.

    With ``goal`` (N,), the search stops at the first level by which every row has found its
    goal or run out of cells (farther cells stay -1): :func:`shortest_distance` needs no more.
    """
    _check(open_, start, *([] if goal is None else [goal]))
    frontier = _one_hot(start, open_) & open_  # (N, S, S)
    seen = frontier.clone()
    dist = torch.where(frontier, 0, -1)
    goal_cell = None if goal is None else _one_hot(goal, open_)
    level = 0
    while True:
        alive = frontier.any((1, 2))  # (N,)
        if goal_cell is not None:
            alive &= ~(seen & goal_cell).any((1, 2))
        if not bool(alive.any()):
            return dist
        level += 1
        frontier = adjacent(frontier) & open_ & ~seen
        seen |= frontier
        dist = torch.where(frontier, level, dist)


def shortest_distance(open_: torch.Tensor, start: torch.Tensor, goal: torch.Tensor):
    """(N,) long shortest S-G distance in moves; -1 where G cannot be reached."""
    dist = distances(open_, start, goal).flatten(1)  # (N, C)
    return dist.gather(1, goal[:, None])[:, 0]


# Seen from a child, where its parent sits for each move of the scan order (Down from the
# parent means the parent is above the child, ...), and the flat offset to that parent.
_PARENT_SIDE = ("up", "right", "left", "down")


def tie_rule_paths(
    open_: torch.Tensor, start: torch.Tensor, goal: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The labelled shortest path of every maze under the tie rule (module docstring).

    Returns the path's intermediate cells (N, S, S) bool (S and G excluded) and its length
    (N,) in moves. A goal that cannot be reached fails (such a maze has no label).
    """
    _check(open_, start, goal)
    n, size = open_.shape[0], open_.shape[1]
    cells = size * size
    dev = open_.device
    rows = torch.arange(n, device=dev)
    none = 4 * cells  # a key no parent has: ranks are < cells, keys < 4 * cells
    offsets = torch.tensor([-size, 1, -1, size], device=dev)  # child -> parent, per move
    index = torch.arange(cells, device=dev).view(1, size, size).expand(n, -1, -1)
    rank = torch.full((n, size, size), cells, dtype=torch.long, device=dev)  # queue rank
    rank.view(n, cells)[rows, start] = 0
    seen = rank < cells
    parent = torch.full((n, cells), -1, dtype=torch.long, device=dev)
    dist = torch.where(seen, 0, -1).view(n, cells)
    goal_cell = _one_hot(goal, open_)
    level = 0
    while not bool((seen & goal_cell).any((1, 2)).all()):
        level += 1
        best = None  # least key rank * 4 + move over the candidate parents: the first served
        for move, side in enumerate(_PARENT_SIDE):
            key = neighbour(rank, side, cells) * 4 + move
            best = key if best is None else torch.minimum(best, key)
        move = best % 4
        new = open_ & ~seen & (best < none)
        if not bool(new.any()):
            lost = int(torch.nonzero(~(seen & goal_cell).any((1, 2)))[0])
            raise TaskError(f"maze {lost}: the goal cannot be reached from the start")
        parent.view(n, size, size)[new] = (index + offsets[move])[new]
        order = torch.where(new, best, none).view(n, cells).argsort(1)  # queue order of level
        positions = torch.arange(cells, device=dev).expand(n, -1)
        queue = torch.empty_like(order).scatter_(1, order, positions)  # rank of every cell
        rank = torch.where(new, queue.view(n, size, size), cells)
        seen |= new
        dist.view(n, size, size)[new] = level
    length = dist.gather(1, goal[:, None])[:, 0]  # (N,)
    path = torch.zeros(n, cells, dtype=torch.bool, device=dev)
    cur = goal.clone()
    for step in range(1, int(length.max()) if n else 0):  # walk back from G, one move a step
        inside = step < length  # rows whose path still has intermediate cells
        cur = torch.where(inside, parent.gather(1, cur[:, None])[:, 0], cur)
        path[rows[inside], cur[inside]] = True
    return path.view(n, size, size), length
