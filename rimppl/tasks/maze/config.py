"""The settings of a maze data set, each described once (:mod:`rimppl.settings`): the
generator's checks (:func:`~rimppl.tasks.maze.generate.check_parameters`) and the flags of
``rimppl data maze`` are built from these fields, so both refuse the same values.

The one check that spans fields, ``min_path`` against the longest path a ``size`` grid can
hold, is :func:`~rimppl.tasks.maze.generate.check_parameters`'s.

>>> MazeDataConfig(size=6, min_path=9).train
1000
>>> MazeDataConfig(size=1)
Traceback (most recent call last):
...
rimppl.tasks.maze.config.MazeSettingError: size: must be an integer >= 2, got 1
>>> check_setting("workers", 0, "maze workers")
Traceback (most recent call last):
...
rimppl.tasks.maze.config.MazeSettingError: maze workers: must be an integer >= 1, got 0
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rimppl.settings import SettingError, problem, setting, specs, validate
from rimppl.tasks.base import TaskError


class MazeSettingError(SettingError, TaskError):
    """A maze data set setting with a value it cannot take (names the setting)."""


@dataclass(frozen=True)
class MazeDataConfig:
    """What ``rimppl data maze`` makes: ``train`` and ``test`` mazes of ``size`` x ``size``
    whose shortest path is longer than ``min_path`` moves."""

    size: int = setting(30, low=2, help="S: S x S grids")
    min_path: int = setting(
        110,
        low=0,
        help="keep mazes whose shortest path is LONGER than this many moves "
        "(110: the Maze-Hard filter). Rare lengths take long: the progress "
        "bar counts the candidates drawn",
    )
    train: int = setting(1000, low=0, help="training mazes (rimppl data maze: at least 1)")
    test: int = setting(1000, low=0, help="test mazes (rimppl data maze: at least 1)")
    # numpy's seed sequences take no negative entries
    seed: int = setting(0, low=0, help="the data seed")
    workers: int = setting(1, low=1, help="generating processes (the output does not depend on it)")
    max_minutes: float = setting(
        60.0,
        low=0.0,
        help="stop at once (one line) when the acceptance rate of the first seconds shows that "
        "the mazes cannot all come within this many minutes (0: no bound, wait)",
    )

    def __post_init__(self) -> None:
        validate(self, error=MazeSettingError)


def check_setting(name: str, value: Any, label: str | None = None) -> None:
    """Refuse ``value`` where the field ``name`` of :class:`MazeDataConfig` would; the error
    names ``label`` (default: the field)."""
    spec, kind = specs(MazeDataConfig)[name]
    why = problem(value, spec, kind)
    if why is not None:
        raise MazeSettingError(label or name, why)


__all__ = ["MazeDataConfig", "MazeSettingError", "check_setting"]
