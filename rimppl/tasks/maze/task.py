"""Maze-Hard as a :class:`~rimppl.tasks.base.Task`: S*S tokens over ``# SGo``, exact match
as the headline, and a verifier that accepts any valid optimal path.

**Data.** ``data_dir`` names a folder with ``train.csv`` and ``test.csv`` (written by
``rimppl data maze``, whose manifest they must match, or copies of the published Maze-Hard
files, which have none); ``train_size`` / ``test_size`` then take the first rows of each
file (0: all of them). Without ``data_dir``
the splits are generated from ``data_seed`` (deterministic, see :mod:`generate`; a progress
bar shows it) and cached as the same two CSV files under
``$XDG_CACHE_HOME/rimppl/maze/<parameters>/`` (``~/.cache`` by default), written atomically,
so a second run reads them. Training and test wall layouts are disjoint (checked for files).

**Held-out rows.** Generated data follows the held-out rule (``holdout=2``, see
:mod:`generate`): test mazes have even wall counts and training mazes odd ones, so no test
split ``rimppl eval`` can build (any ``test_size``, ``data_seed`` or ``min_path``) shares a
layout, or a turned or mirrored copy of one, with the run's training mazes.
``holdout=1`` is the data of checkpoints made before the rule (rimppl-train-2 and older):
their training set skipped only their own test split's layouts (a larger or otherwise
different test split can share layouts with it on small grids); they keep that data.

**Training rows** are drawn with replacement, by (seed, step, rank) through
``numpy.random.default_rng([seed, step, rank])``: a resumed run draws what the uninterrupted
one would.

**Augmentation** (``augment=True``) applies one of the 8 dihedral transforms of
:mod:`rimppl.tasks.grids` to each drawn training row. It is off by default, as in HRM's
paper and both reference build scripts: the label is the path one fixed tie rule picks among
several shortest paths (BFS scanning Down, Left, Right, Up), and a rotated or mirrored maze's
transformed label is generally *not* the path that rule picks on the transformed maze (the
scan order does not rotate with it). Exact-match targets would then be inconsistent: the
same kind of maze would be labelled by different rules depending on its orientation, while
the test labels follow the untransformed rule. (Transformed labels remain valid optimal
paths, so ``valid_optimal`` is unaffected.) Transformed rows whose layout is a test layout
are never drawn.

**Metrics** (``score``): ``exact`` (all S*S tokens right: the reference metric, headline),
``valid_optimal`` (the verifier passes: any shortest path), ``valid`` (a valid S-G path of
any length), ``cell`` (token accuracy).

>>> task = MazeTask(size=5, min_path=7, train_size=8, test_size=4, data_dir="", cache=False)
>>> task.meta.vocab_size, task.meta.seq_len, task.meta.num_puzzle_identifiers
(6, 25, 1)
>>> split = task.test_split()
>>> task.score(split, split.labels, q_halt=None)
{'exact': 1.0, 'valid_optimal': 1.0, 'valid': 1.0, 'cell': 1.0}
>>> task.verify(split.inputs, split.inputs).tolist()     # no path at all: defects
[3, 3, 3, 3]
>>> batch = task.stream(seed=0).draw(3, step=1)
>>> batch.inputs.shape, batch.puzzle_ids.tolist()
(torch.Size([3, 25]), [0, 0, 0])
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from rimppl.tasks.base import OWN_SPLIT, Batch, Split, Task, TaskError, TaskMeta
from rimppl.tasks.grids import NUM_DIHEDRAL, dihedral_batch
from rimppl.tasks.maze.bfs import shortest_distance
from rimppl.tasks.maze.encoding import VOCAB_SIZE, Mazes, layout_keys, maze_parts
from rimppl.tasks.maze.folder import check_folder
from rimppl.tasks.maze.generate import (
    GENERATOR_VERSION,
    check_parameters,
    generate_dataset,
    generate_test_split,
)
from rimppl.tasks.maze.io import read_maze_csv, write_maze_csv
from rimppl.tasks.maze.verifier import defects


@dataclass(frozen=True)
class MazeOptions:
    size: int = 30  # S: S x S grids (with data_dir: must match the files)
    min_path: int = 110  # generated mazes' shortest paths are longer than this (moves)
    train_size: int = 1000  # training mazes (with data_dir: first rows, 0 = all)
    test_size: int = 1000  # held-out mazes (with data_dir: first rows, 0 = all)
    data_seed: int = 0  # seed of the generated data
    data_dir: str = ""  # folder with train.csv and test.csv; "" = generate (and cache)
    augment: bool = False  # a random dihedral transform per drawn training row
    workers: int = 1  # processes generating data (the data does not depend on it)
    cache: bool = True  # keep generated data under ~/.cache/rimppl/maze
    check_rating: bool = True  # files: the rating must be the path length
    holdout: int = 2  # generated data: 2 the held-out rule (module doc); 1 runs made before it
    # generated data: stop in one line when the acceptance rate shows the mazes cannot come in
    # this many minutes (0: no bound), so a hopeless min_path does not hang a training run
    max_minutes: float = 60.0


def cache_root() -> Path:
    """``$XDG_CACHE_HOME/rimppl/maze`` (``~/.cache/rimppl/maze`` by default)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
    return Path(base) / "rimppl" / "maze"


class MazeTask(Task):
    name = "maze"
    Options = MazeOptions
    headline = "exact"
    has_verifier = True
    options_before_holdout = {"holdout": 1}

    def __init__(self, options=None, **overrides):
        super().__init__(options, **overrides)
        o = self.options
        if o.data_dir:
            for key in ("train_size", "test_size"):
                if getattr(o, key) < 0:
                    raise TaskError(
                        f"maze {key} must be >= 0 (0: every row), got {getattr(o, key)}"
                    )
        else:
            check_parameters(o.size, o.min_path, o.train_size, o.test_size)
            if o.train_size < 1 or o.test_size < 1:
                raise TaskError("maze train_size and test_size must be >= 1 to generate data")
        if o.workers < 1:
            raise TaskError(f"maze workers must be >= 1, got {o.workers}")
        if o.holdout not in (1, 2):
            raise TaskError(
                f"maze holdout must be 2 (the held-out rule) or 1 (checkpoints made before it), "
                f"got {o.holdout}"
            )

    @property
    def meta(self) -> TaskMeta:
        return TaskMeta(vocab_size=VOCAB_SIZE, seq_len=self.options.size**2)

    # -- data ------------------------------------------------------------------------------
    @property
    def cache_dir(self) -> Path:
        o = self.options
        rule = "-holdout2" if o.holdout == 2 else ""  # holdout=1 keeps the older folders
        name = (
            f"v{GENERATOR_VERSION}{rule}-size{o.size}-minpath{o.min_path}-train{o.train_size}"
            f"-test{o.test_size}-seed{o.data_seed}"
        )
        return cache_root() / name

    @cached_property
    def _data(self) -> tuple[Mazes, Mazes]:
        """(train, test) rows, read or generated, checked for disjoint layouts."""
        o = self.options
        folder = Path(o.data_dir) if o.data_dir else self.cache_dir
        files = folder / "train.csv", folder / "test.csv"
        if o.data_dir or (o.cache and all(f.exists() for f in files)):
            if o.data_dir:
                check_folder(folder)  # a manifest, when present, must match both files
            train, test = self._read(files[0], o.train_size), self._read(files[1], o.test_size)
        else:
            test, train = generate_dataset(
                o.size,
                o.min_path,
                o.train_size,
                o.test_size,
                seed=o.data_seed,
                workers=o.workers,
                progress=True,
                holdout=o.holdout == 2,
                max_minutes=o.max_minutes,
            )
            if o.cache:
                self._write_cache(folder, {files[1]: test, files[0]: train})
        shared = set(train.layouts()) & set(test.layouts())
        if shared:
            raise TaskError(
                f"{folder}: {len(shared)} wall layouts are in both train.csv and test.csv; a "
                "test maze must never be trained on: use files with disjoint layouts"
            )
        return train, test

    def _read(self, path: Path, limit: int) -> Mazes:
        o = self.options
        if not path.exists():
            raise TaskError(f"maze data_dir {o.data_dir}: no {path.name} (expected {path})")
        mazes = read_maze_csv(path, limit=limit or None, check_rating=o.check_rating)
        if len(mazes) and mazes.size != o.size:
            raise TaskError(
                f"{path} holds {mazes.size}x{mazes.size} mazes but the task's size is {o.size}: "
                f"pass size={mazes.size}"
            )
        if len(mazes) == 0 or (limit and len(mazes) < limit):
            raise TaskError(
                f"{path} has {len(mazes)} rows; the task asks for {limit or 'at least 1'} "
                f"({'train' if 'train' in path.name else 'test'}_size; 0 takes every row)"
            )
        return mazes

    @staticmethod
    def _write_cache(folder: Path, files: dict[Path, Mazes]) -> None:
        """Write each file of ``files`` (path -> mazes) in order into ``folder``."""
        try:
            folder.mkdir(parents=True, exist_ok=True)
            for path, mazes in files.items():
                write_maze_csv(path, mazes)
        except OSError as err:  # a cache is a convenience: warn, do not fail the run
            warnings.warn(f"could not cache maze data in {folder}: {err}", stacklevel=3)

    @staticmethod
    def _tensors(mazes: Mazes) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.from_numpy(mazes.inputs.astype(np.int64))
        return x, torch.from_numpy(mazes.labels.astype(np.int64))

    @property
    def test_cache_dir(self) -> Path:
        """Where a test split generated alone is kept (held-out rule 2 only)."""
        o = self.options
        name = f"v{GENERATOR_VERSION}-holdout2-size{o.size}-minpath{o.min_path}"
        return cache_root() / f"{name}-test{o.test_size}-seed{o.data_seed}-testonly"

    def _test_mazes(self) -> Mazes:
        """The test rows; under held-out rule 2 without the training mazes when those are
        neither cached nor loaded (the test split does not depend on them)."""
        o = self.options
        full = self.cache_dir / "train.csv", self.cache_dir / "test.csv"
        cached = o.cache and all(f.exists() for f in full)
        if o.data_dir or o.holdout != 2 or cached or "_data" in self.__dict__:
            return self._data[1]
        path = self.test_cache_dir / "test.csv"
        if o.cache and path.exists():
            return self._read(path, o.test_size)
        test = generate_test_split(
            o.size,
            o.min_path,
            o.test_size,
            seed=o.data_seed,
            workers=o.workers,
            progress=True,
            max_minutes=o.max_minutes,
        )
        if o.cache:
            self._write_cache(path.parent, {path: test})
        return test

    @cached_property
    def _test(self) -> Split:
        x, y = self._tensors(self._test_mazes())
        split = Split("test", x, y, torch.zeros(len(x), dtype=torch.long))
        split.info["shortest"] = shortest_distance(*maze_parts(x))
        return split

    def test_split(self) -> Split:
        return self._test

    def stream(self, seed: int) -> _Stream:
        train, test = self._data
        x, y = self._tensors(train)
        transforms = NUM_DIHEDRAL if self.options.augment else 1
        held_out = set(test.layouts())
        size = self.options.size
        allowed = []  # (row, transform) pairs whose transformed layout is not a test layout
        for k in range(transforms):
            turned = dihedral_batch(x.view(-1, size, size), np.full(len(x), k)).flatten(1)
            keys = layout_keys(turned)
            allowed += [(i, k) for i, key in enumerate(keys) if key not in held_out]
        return _Stream(x, y, size, np.array(allowed, dtype=np.int64), seed)

    def holdout_note(self, trained: Task) -> str:
        o, t = self.options, trained.options
        whose = self.whose_split(trained)
        if o.data_dir:
            same_train = (t.data_dir, t.train_size) == (o.data_dir, o.train_size)
            if same_train:  # _data checked these test layouts against the run's training rows
                return f"from {o.data_dir}/test.csv, {whose}: no layout is in the run's train.csv"
            return (
                f"WARNING: from {o.data_dir}/test.csv, {whose}: the run trained on other rows "
                f"({t.data_dir or 'generated'}), not checked against this split"
            )
        if not t.data_dir and t.holdout == 2 and o.holdout == 2:
            return (
                f"generated with even wall counts (holdout rule 2), {whose}: the run's training "
                "mazes all have odd wall counts, so none shares a layout with it"
            )
        if whose == OWN_SPLIT:
            return f"generated (holdout={o.holdout}), {whose}: training skipped its layouts"
        return (
            f"WARNING: generated, {whose}; the run's training mazes skipped only the layouts "
            f"of its own test split (holdout={t.holdout}), so some rows may share a layout "
            "with one it trained on"
        )

    # -- metrics ---------------------------------------------------------------------------
    def score(self, split: Split, predictions: torch.Tensor, q_halt=None) -> dict[str, float]:
        predictions = predictions.to(split.labels.device)
        right = predictions == split.labels  # (N, L)
        d = defects(split.inputs, predictions, split.info.get("shortest"))
        valid = (d.changed == 0) & (d.degree == 0) & (d.pieces == 0)
        return {
            "exact": right.all(-1).double().mean().item(),
            "valid_optimal": (valid & (d.excess == 0)).double().mean().item(),
            "valid": valid.double().mean().item(),
            "cell": right.double().mean().item(),
        }

    def verify(self, inputs: torch.Tensor, predictions: torch.Tensor) -> torch.Tensor:
        """(N,) defects: changed cells + bad path degrees + extra pieces + excess moves."""
        if inputs.shape[-1] != self.meta.seq_len:
            raise TaskError(
                f"maze verify: rows of {inputs.shape[-1]} tokens, the task has {self.meta.seq_len}"
            )
        return defects(inputs, predictions).total


class _Stream:
    """Training rows with replacement by (seed, step, rank); see the module docstring."""

    def __init__(self, inputs, labels, size: int, allowed: np.ndarray, seed: int):
        self.inputs, self.labels, self.size = inputs, labels, size
        self.allowed, self.seed = allowed, seed  # (M, 2) (row, dihedral transform)

    def draw(self, n: int, step: int, rank: int = 0) -> Batch:
        rng = np.random.default_rng([self.seed, step, rank])
        row, k = self.allowed[rng.integers(0, len(self.allowed), n)].T
        s = self.size
        x = dihedral_batch(self.inputs[row].view(n, s, s), k).reshape(n, s * s)
        y = dihedral_batch(self.labels[row].view(n, s, s), k).reshape(n, s * s)
        return Batch(x, y, torch.zeros(n, dtype=torch.long))
