"""Maze-Hard: S x S grid mazes whose shortest start-goal path is long.

The pieces, one concept per module: :mod:`~rimppl.tasks.maze.encoding` (``# SGo`` as tokens
1..5), :mod:`~rimppl.tasks.maze.bfs` (batched BFS and the tie rule of the labelled path),
:mod:`~rimppl.tasks.maze.bitboard` (bit-packed BFS for the generator),
:mod:`~rimppl.tasks.maze.generate` (Lehnert et al.'s mazes conditioned on the path length,
sampled exactly), :mod:`~rimppl.tasks.maze.pace` (its acceptance rate, the time bound and the
timed progress bar), :mod:`~rimppl.tasks.maze.io` (the reference CSV format),
:mod:`~rimppl.tasks.maze.verifier` (valid / optimal path checks) and
:mod:`~rimppl.tasks.maze.task` (``MazeTask``, registered as ``"maze"``).

>>> from rimppl.tasks import maze
>>> test, train = maze.generate_dataset(size=5, min_path=7, train=4, test=4, seed=1)
>>> x, y = torch.as_tensor(test.inputs).long(), torch.as_tensor(test.labels).long()
>>> maze.verify(x, y).tolist(), maze.valid_path(x, x).tolist()   # labels pass; bare mazes do not
([0, 0, 0, 0], [False, False, False, False])
"""

from __future__ import annotations

import torch  # noqa: F401  (the doctest above uses it)

from rimppl.tasks.maze.bfs import distances, shortest_distance, tie_rule_paths
from rimppl.tasks.maze.encoding import (
    CHARSET,
    GOAL,
    OPEN,
    PAD,
    PATH,
    START,
    VOCAB_SIZE,
    WALL,
    Mazes,
    decode,
    encode,
    grid_size,
    maze_parts,
)
from rimppl.tasks.maze.generate import (
    check_parameters,
    generate_dataset,
    generate_split,
    label_mazes,
    longest_possible_path,
)
from rimppl.tasks.maze.io import MazeFormatError, format_maze_csv, read_maze_csv, write_maze_csv
from rimppl.tasks.maze.verifier import Defects, defects, valid_path, verify

__all__ = [
    "CHARSET",
    "GOAL",
    "OPEN",
    "PAD",
    "PATH",
    "START",
    "VOCAB_SIZE",
    "WALL",
    "Defects",
    "MazeFormatError",
    "Mazes",
    "check_parameters",
    "decode",
    "defects",
    "distances",
    "encode",
    "format_maze_csv",
    "generate_split",
    "generate_dataset",
    "grid_size",
    "label_mazes",
    "longest_possible_path",
    "maze_parts",
    "read_maze_csv",
    "shortest_distance",
    "tie_rule_paths",
    "valid_path",
    "verify",
    "write_maze_csv",
]
