"""``rimppl data``: write data sets to disk.

rimppl data maze --size 30 --min-path 110 --train 1000 --test 1000 --seed 0 --out DIR
rimppl data maze --size 10 --min-path 26 --train 2000 --test 500 --workers 2 --out data/m10

``maze`` writes DIR/train.csv and DIR/test.csv in the reference format (``source,q,a,rating``;
see :mod:`rimppl.tasks.maze.io`): mazes whose shortest path is longer than ``--min-path``
moves, sampled exactly (:mod:`rimppl.tasks.maze.generate`), with disjoint train and test wall
layouts. The output depends on (size, min-path, counts, seed) only, not on ``--workers``.
Flags are checked and DIR is checked writable before any work; existing files are kept
unless ``--overwrite``, which never replaces another command's output (a training run's
train.csv). The data set is one unit: both files and, last, a manifest (``rimppl-folder.json``:
parameters and sha256 of each; see :mod:`rimppl.tasks.maze.folder`) that readers check. A
second ``rimppl data maze`` into DIR while one runs is refused (a folder lock); a full disk
replaces nothing. A request that cannot finish within ``--max-minutes`` (judged from the
acceptance rate of the first seconds) stops in one line.

>>> import argparse
>>> sub = argparse.ArgumentParser().add_subparsers(dest="command")
>>> args = add_parser(sub).parse_args(["maze", "--size", "10", "--min-path", "26", "--out", "d"])
>>> args.dataset, args.size, args.min_path, args.train, args.test
('maze', 10, 26, 1000, 1000)
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

from rimppl.cli.app import UsageError
from rimppl.files import DiskFullError, FolderLock, check_writable, is_disk_full
from rimppl.folderkind import refuse_foreign
from rimppl.settings import add_arguments, from_args
from rimppl.tasks.base import TaskError
from rimppl.tasks.maze.config import MazeDataConfig
from rimppl.tasks.maze.folder import KIND, write_folder
from rimppl.tasks.maze.generate import check_parameters, generate_dataset
from rimppl.tasks.maze.pace import TooSlow


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "data", help="write data sets (maze) to disk", description="Write a data set to disk."
    )
    kinds = p.add_subparsers(dest="dataset", required=True, metavar="DATASET")
    m = kinds.add_parser(
        "maze",
        help="Maze-Hard style mazes: train.csv and test.csv",
        description="Random mazes (30-50% walls) whose shortest start-goal path is longer than "
        "--min-path moves, in the reference CSV format (source,q,a,rating).",
    )
    add_arguments(m, MazeDataConfig)
    m.add_argument("--out", required=True, help="the folder for train.csv and test.csv")
    m.add_argument("--overwrite", action="store_true", help="replace existing files")
    return p


def run(args: argparse.Namespace) -> None:
    if args.dataset == "maze":
        write_maze(args)


def write_maze(args: argparse.Namespace) -> None:
    config = maze_config(args)
    folder = Path(args.out)
    check_writable(folder, "--out")
    with FolderLock(folder):  # a second rimppl data maze into this folder is refused
        refuse_foreign(folder, KIND)  # a run's train.csv is not maze data
        files = {"train": folder / "train.csv", "test": folder / "test.csv"}
        existing = [str(f) for f in files.values() if f.exists()]
        if existing and not args.overwrite:
            raise UsageError(f"{', '.join(existing)} already exist(s); pass --overwrite to replace")
        try:
            test, train = generate_dataset(**asdict(config), progress=True)
        except TooSlow as err:
            raise UsageError(
                f"{err.problem} (--max-minutes): ask for fewer (--train, --test), a lower "
                "--min-path or a larger --size, or pass --max-minutes 0 to wait anyway"
            ) from None
        try:
            write_folder(
                folder, train, test, size=config.size, min_path=config.min_path, seed=config.seed
            )
        except OSError as err:
            if not is_disk_full(err):
                raise
            kept = "the old files are unchanged" if existing else "no data set was written"
            raise DiskFullError(
                f"{folder}: the disk is full (writing {err.filename or 'the data'}); nothing was "
                f"replaced, {kept}: free space, then run rimppl data maze again"
            ) from None
    lengths = [int(r) for r in (*train.ratings, *test.ratings)]
    span = f"{min(lengths)}..{max(lengths)}" if lengths else "-"
    print(
        f"wrote {files['train']} ({len(train)} mazes) and {files['test']} ({len(test)} mazes); "
        f"shortest paths {span} moves"
    )


def maze_config(args: argparse.Namespace) -> MazeDataConfig:
    """The flags' config (each flag's type refused what its field refuses), one line naming
    --train or --test when it is 0, and one naming --min-path when no maze of --size can
    have so long a path."""
    config = from_args(MazeDataConfig, args)
    # the generator makes 0 mazes of a split (a test split alone), but the maze task refuses
    # an empty train.csv or test.csv, so a data set written with one would be unusable
    for flag, count, what in (
        ("--train", config.train, "training"),
        ("--test", config.test, "test"),
    ):
        if count < 1:
            raise UsageError(
                f"{flag} {count}: a data set needs at least 1 {what} maze (the maze task "
                f"refuses an empty {flag[2:]}.csv): pass {flag} 1 or more"
            )
    try:
        check_parameters(config.size, config.min_path, config.train, config.test)
    except TaskError as err:
        raise UsageError(f"--min-path {config.min_path}: {err}") from None
    return config
