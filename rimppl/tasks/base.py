"""What a task is, as the training stack sees it: metadata, a resumable training stream, a
held-out split, its metrics, and (where it has them) a verifier and a report.

A task knows nothing of networks or Machines. The trainer shapes the network from
:class:`TaskMeta`, draws training rows with ``stream(seed).draw(n, step, rank)`` (the rows of
optimizer step ``step`` are a pure function of (seed, step): a resumed run draws what the
uninterrupted one would), and scores the predictions of every supervision step with
``score``. A task is rebuilt from its name and its options alone (``TASKS.build(name,
**options)``), which is what a checkpoint records.

Tokens are ``long`` tensors (N, L); every row of a split or batch carries a puzzle identifier
(N,) into ``[0, meta.num_puzzle_identifiers)``.

>>> from rimppl.tasks import TASKS
>>> task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=8)
>>> task.meta.vocab_size, task.meta.seq_len, task.meta.num_puzzle_identifiers
(6, 16, 1)
>>> batch = task.stream(seed=0).draw(4, step=1)
>>> batch.inputs.shape, batch.labels.shape, batch.puzzle_ids.shape
(torch.Size([4, 16]), torch.Size([4, 16]), torch.Size([4]))
>>> split = task.test_split()
>>> scores = task.score(split, split.labels, q_halt=None)    # a perfect predictor
>>> scores["exact"], task.headline
(1.0, 'exact')
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, Protocol

import torch

from rimppl.errors import RimError

OWN_SPLIT = "the run's own split"  # Task.whose_split: the options are the run's


class TaskError(RimError, ValueError):
    """Bad task input: a malformed file, a row out of range, an option that makes no sense."""


@dataclass(frozen=True)
class TaskMeta:
    """What the network needs to know of a task.

    vocab_size: tokens 0..vocab_size-1 (inputs and labels).
    seq_len: tokens per row.
    num_puzzle_identifiers: rows of the learned puzzle embedding.
    ignore_label: a label token excluded from the loss and from token accuracy (ARC's PAD);
        None: every label token is supervised.
    """

    vocab_size: int
    seq_len: int
    num_puzzle_identifiers: int = 1
    ignore_label: int | None = None


class Batch(NamedTuple):
    """Training rows: tokens and the puzzle identifier of each row."""

    inputs: torch.Tensor  # (n, L) long
    labels: torch.Tensor  # (n, L) long
    puzzle_ids: torch.Tensor  # (n,) long


@dataclass
class Split:
    """A held-out split: rows and whatever the task needs to score them (``info``)."""

    name: str
    inputs: torch.Tensor  # (N, L) long
    labels: torch.Tensor  # (N, L) long
    puzzle_ids: torch.Tensor  # (N,) long
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return self.inputs.shape[0]

    def rows(self, index: slice, name: str | None = None, **info: Any) -> Split:
        """The rows ``index`` as a split of their own: every per-row tensor of ``info`` (a
        tensor with one entry per row, e.g. a maze's shortest distances) is cut with them,
        so a score on the slice never pairs a row with another row's facts; ``info``
        entries given here are added.

        >>> s = Split("test", torch.zeros(4, 2), torch.ones(4, 2), torch.arange(4),
        ...           {"shortest": torch.arange(4), "provenance": "made"})
        >>> part = s.rows(slice(1, 3), provenance="rows 1..2")
        >>> len(part), part.info["shortest"].tolist(), part.info["provenance"]
        (2, [1, 2], 'rows 1..2')
        """
        n = len(self)
        cut = {k: v[index] if torch.is_tensor(v) and v.dim() and v.shape[0] == n else v
               for k, v in self.info.items()}  # fmt: skip
        return Split(name or self.name, self.inputs[index], self.labels[index],
                     self.puzzle_ids[index], {**cut, **info})  # fmt: skip


class Stream(Protocol):
    def draw(self, n: int, step: int, rank: int = 0) -> Batch: ...


class Task:
    """Base class of tasks. Subclasses set ``name``, ``Options`` (a frozen dataclass whose
    fields are the task's options, with defaults) and implement the methods below.

    ``headline`` names the metric of ``score`` that progress bars and tables show first.
    """

    name: ClassVar[str] = "task"
    Options: ClassVar[type] = object
    headline: ClassVar[str] = "exact"

    def __init__(self, options: Any = None, **overrides: Any):
        self.options = make_options(self.Options, options, overrides, self.name)

    # -- what subclasses provide -----------------------------------------------------------
    @property
    def meta(self) -> TaskMeta:
        raise NotImplementedError

    def stream(self, seed: int) -> Stream:
        """The training rows, drawn by (step, rank) from ``seed``; never a test row."""
        raise NotImplementedError

    def test_split(self) -> Split:
        """The held-out split (built once and cached by the task)."""
        raise NotImplementedError

    def score(
        self, split: Split, predictions: torch.Tensor, q_halt: torch.Tensor | None
    ) -> dict[str, float]:
        """Metrics of ``predictions`` (N, L) tokens for ``split``, each in [0, 1].

        ``q_halt`` (N,) is the halting logit of each row (tasks that vote use it to break
        ties; None when there is none).
        """
        raise NotImplementedError

    # -- optional --------------------------------------------------------------------------
    has_verifier: ClassVar[bool] = False

    def verify(self, inputs: torch.Tensor, predictions: torch.Tensor) -> torch.Tensor:
        """(N,) defects of each predicted answer (0: passes the verifier); tasks without a
        verifier raise."""
        raise TaskError(f"task {self.name!r} has no verifier")

    # The names of the files ``report`` writes into its folder: an evaluation folder that
    # holds one already is refused without --overwrite, as its results.json is.
    report_files: ClassVar[tuple[str, ...]] = ()

    def report(
        self, split: Split, predictions: torch.Tensor, q_halt: torch.Tensor | None, out_dir: Path
    ) -> list[Path]:
        """Write task-specific files for a final evaluation (e.g. ARC's submission.json)."""
        return []

    # Options that a checkpoint written before the held-out rules (format rimppl-train-2 and
    # older) gets where its config names none: what that run's stream and split were.
    options_before_holdout: ClassVar[dict[str, Any]] = {}

    def whose_split(self, trained: Task) -> str:
        """``OWN_SPLIT`` when this task's options are those ``trained`` (the task a run trained,
        rebuilt from its checkpoint) has, else which options differ."""
        a, b = trained.options_dict(), self.options_dict()
        changed = [
            f"{k} {a.get(k)!r} -> {b.get(k)!r}" for k in sorted(a | b) if a.get(k) != b.get(k)
        ]
        return OWN_SPLIT if not changed else f"not the run's own split ({', '.join(changed)})"

    def holdout_note(self, trained: Task) -> str:
        """One line for an evaluation header: where this task's held-out split comes from and
        whether it is the split of the run that trained ``trained``. Tasks that generate
        their splits say whether the run's stream could have drawn any of its rows."""
        return self.whose_split(trained)

    def data_note(self) -> str:
        """One line for run and evaluation headers on what the task's data left out (e.g.
        ARC tasks too large for the canvas); "" when there is nothing to say."""
        return ""

    def describe_split(self, split: Split) -> str:
        """What an evaluation header says the held-out split holds."""
        return f"{len(split)} held-out rows"

    def options_dict(self) -> dict[str, Any]:
        """The options as JSON-able values: what a run's config records."""
        return dataclasses.asdict(self.options)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.options})"


def make_options(cls: type, options: Any, overrides: dict[str, Any], task: str) -> Any:
    """``cls`` built from a dataclass instance or a dict, plus keyword overrides; unknown keys
    and values of the wrong type fail with a message naming the key."""
    if options is None:
        values: dict[str, Any] = {}
    elif isinstance(options, cls):
        values = dataclasses.asdict(options)
    elif isinstance(options, dict):
        values = dict(options)
    else:
        raise TaskError(f"task {task!r}: options must be a dict or {cls.__name__}")
    values.update(overrides)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise TaskError(f"task {task!r} has no option(s) {unknown}; its options: {sorted(known)}")
    hints = typing.get_type_hints(cls)
    for key, value in values.items():
        values[key] = coerce(value, hints[key], f"task {task!r} option {key!r}")
    return cls(**values)


def coerce(value: Any, kind: Any, what: str) -> Any:
    """``value`` as type ``kind`` (bool, int, float, str, tuples of those, or Optional);
    strings from the command line are parsed; anything else of the wrong type fails."""
    origin = typing.get_origin(kind)
    args = typing.get_args(kind)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if value is None or (isinstance(value, str) and value.lower() in ("none", "null")):
            if type(None) in args:
                return None
        others = [a for a in args if a is not type(None)]
        errors = []
        for a in others:
            try:
                return coerce(value, a, what)
            except TaskError as err:
                errors.append(str(err))
        raise TaskError(errors[0] if errors else f"{what}: bad value {value!r}")
    if origin is tuple:
        if isinstance(value, str):
            value = [v for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            raise TaskError(f"{what} must be a list, got {value!r}")
        inner = args[0] if args else str
        return tuple(coerce(v, inner, what) for v in value)
    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("1", "0", "true", "false", "yes", "no"):
            return value.lower() in ("1", "true", "yes")
        raise TaskError(f"{what} must be true or false, got {value!r}")
    if kind is int:
        if isinstance(value, bool):
            raise TaskError(f"{what} must be an integer, got {value!r}")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                pass
        raise TaskError(f"{what} must be an integer, got {value!r}")
    if kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise TaskError(f"{what} must be a number, got {value!r}")
    if kind is str:
        if isinstance(value, str):
            return value
        raise TaskError(f"{what} must be a string, got {value!r}")
    return value
