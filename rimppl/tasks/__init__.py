"""Tasks: what a problem is (data, encodings, metrics, verifiers), with no nn and no Machine.

``TASKS`` builds a task by name from its options (see :mod:`rimppl.tasks.base` for the
protocol); adding a task is one ``TASKS.register`` call.

>>> from rimppl.tasks import TASKS
>>> "sudoku" in TASKS.names()
True
"""

from rimppl.registry import Registry
from rimppl.tasks.base import Batch, Split, Task, TaskError, TaskMeta

TASKS = Registry("task")
TASKS.register("sudoku", "rimppl.tasks.sudoku.task:SudokuTask", help="n x n Sudoku (4, 6, 9)")
TASKS.register("arc", "rimppl.tasks.arc.task:ARCTask", help="ARC-AGI-1 / ARC-AGI-2 (arc1, arc2)")
TASKS.register("maze", "rimppl.tasks.maze.task:MazeTask", help="S x S Maze-Hard (shortest paths)")


def task_options(name: str) -> type:
    """The options dataclass of task ``name`` (its fields, types and defaults)."""
    return TASKS.get(name).Options


__all__ = ["TASKS", "Batch", "Split", "Task", "TaskError", "TaskMeta", "task_options"]
