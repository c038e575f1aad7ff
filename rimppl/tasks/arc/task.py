"""ARC-AGI-1 / ARC-AGI-2 as a :class:`~rimppl.tasks.base.Task`: the reference composition
(or a CPU-sized cut of it), augmented training rows drawn by (seed, step, rank), the test
split of every test input under every augmentation, and the vote.

Options (``ARCTask.Options``): ``version`` arc1 | arc2 picks the reference subsets and test
set (``subsets`` and ``test_subset`` override them; see :mod:`rimppl.tasks.arc.build`);
``data_root`` the folder with arc-agi-1/, arc-agi-2/, conceptarc/ ("" = ../shared/data beside
the repository); ``num_aug`` augmentations per puzzle besides the identity (1000 in the
paper); ``canvas`` the side of the token canvas (30; 10 or 12 for small-task CPU presets);
``max_size`` keep the tasks whose every grid fits max_size x max_size (0 = the canvas);
``max_tasks`` at most this many tasks per subset (0 = all), chosen by a hash of the id;
``translate`` random offsets on training rows; ``aug_seed`` the augmentations' seed;
``test_aug`` augmentations per test task in the test split (0 = all); ``leaks`` what to do
with a training pair equal to a held-out test pair (drop | keep | error).

ARC has no verifier: nothing checks a test output without its label.

>>> import json, os, tempfile
>>> root = tempfile.mkdtemp()
>>> for sub, colour in (("a", 2), ("b", 3)):
...     task = {"train": [{"input": [[1, 0]], "output": [[0, 1]]}],
...             "test": [{"input": [[colour, 0]], "output": [[0, colour]]}]}
...     os.makedirs(os.path.join(root, sub))
...     _ = open(os.path.join(root, sub, f"{sub}1.json"), "w").write(json.dumps(task))
>>> arc = ARCTask(subsets=(f"{root}/a", f"{root}/b"), test_subset=f"{root}/b", num_aug=3,
...               canvas=4)
>>> arc.meta
TaskMeta(vocab_size=12, seq_len=16, num_puzzle_identifiers=9, ignore_label=0)
>>> split = arc.test_split()
>>> arc.score(split, split.labels, q_halt=None)["pass@2"]           # a perfect predictor
1.0
>>> arc.describe_split(split)
'4 held-out rows (1 task, 1 test input x their augmentations)'
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from rimppl.tasks.arc import build as B
from rimppl.tasks.arc.dataset import ARCStream, ARCTrainingSet, AugmentedPuzzles
from rimppl.tasks.arc.encoding import PAD, VOCAB_SIZE
from rimppl.tasks.arc.io import MAX_SIDE
from rimppl.tasks.arc.submission import make_submission, write_submission
from rimppl.tasks.arc.testset import make_test_split
from rimppl.tasks.arc.vote import Votes, pass_at_k, vote
from rimppl.tasks.base import Split, Task, TaskError, TaskMeta


@dataclass(frozen=True)
class ARCOptions:
    version: str = "arc1"  # arc1 | arc2: the reference subsets and test set
    data_root: str = ""  # "" = ../shared/data beside the repository
    subsets: tuple[str, ...] = ()  # every subset, the test one included ("" = the version's)
    test_subset: str = ""  # "" = the version's
    num_aug: int = 1000  # augmentations per puzzle besides the identity
    canvas: int = 30
    max_size: int = 0  # keep tasks whose grids all fit max_size x max_size (0 = canvas)
    max_tasks: int = 0  # per subset, chosen by a hash of the id (0 = all)
    translate: bool = True
    aug_seed: int = 0
    test_aug: int = 0  # augmentations per test task in the test split (0 = all)
    leaks: str = "drop"  # drop | keep | error: training pairs equal to held-out test pairs


class ARCTask(Task):
    name = "arc"
    Options = ARCOptions
    headline = "pass@2"
    has_verifier = False
    report_files = ("submission.json",)

    def __init__(self, options=None, **overrides):
        super().__init__(options, **overrides)
        o = self.options
        if o.version not in B.VERSIONS:
            raise TaskError(f"arc version must be one of {sorted(B.VERSIONS)}, got {o.version!r}")
        if not 1 <= o.canvas <= MAX_SIDE:
            raise TaskError(f"arc canvas must be in 1..{MAX_SIDE}, got {o.canvas}")
        if not 0 <= o.max_size <= o.canvas:
            raise TaskError(
                f"arc max_size must be in 0..canvas ({o.canvas}), got {o.max_size}: a grid "
                "must fit the canvas"
            )
        for key in ("num_aug", "max_tasks", "test_aug"):
            if getattr(o, key) < 0:
                raise TaskError(f"arc {key} must be >= 0, got {getattr(o, key)}")
        if o.leaks not in B.LEAK_RULES:
            raise TaskError(f"arc leaks must be one of {B.LEAK_RULES}, got {o.leaks!r}")
        subsets, test = B.VERSIONS[o.version]
        self.subset_names = o.subsets or subsets
        self.test_name = o.test_subset or test
        if self.test_name not in self.subset_names:
            raise TaskError(
                f"arc test_subset {self.test_name!r} must be one of the subsets "
                f"{list(self.subset_names)}"
            )

    # -- the data, built on first use -------------------------------------------------------
    @cached_property
    def build(self) -> B.ARCBuild:
        o = self.options
        root = Path(o.data_root) if o.data_root else B.default_data_root()
        subsets = [
            B.load_subset(name, root, need_solutions=name != self.test_name)
            for name in self.subset_names
        ]
        return B.compose(subsets, self.test_name, o.max_size or o.canvas, o.max_tasks, o.leaks)

    @cached_property
    def groups(self) -> AugmentedPuzzles:
        return AugmentedPuzzles.of(self.build, self.options.num_aug, self.options.aug_seed)

    @cached_property
    def training_set(self) -> ARCTrainingSet:
        o = self.options
        return ARCTrainingSet(self.build, self.groups, o.canvas, o.translate, o.aug_seed)

    @cached_property
    def _test(self) -> Split:
        return make_test_split(self.build, self.groups, self.options.canvas, self.options.test_aug)

    # -- the protocol -----------------------------------------------------------------------
    @property
    def meta(self) -> TaskMeta:
        return TaskMeta(
            vocab_size=VOCAB_SIZE,
            seq_len=self.options.canvas**2,
            num_puzzle_identifiers=self.groups.num_identifiers,
            ignore_label=PAD,
        )

    def stream(self, seed: int) -> ARCStream:
        return ARCStream(self.training_set, seed)

    def test_split(self) -> Split:
        return self._test

    def describe_split(self, split: Split) -> str:
        """Rows, and the tasks and test inputs they are augmentations of."""
        tasks, inputs = len(split.info["task_ids"]), len(split.info["answers"])
        return (
            f"{len(split)} held-out rows ({tasks} task{'s' * (tasks != 1)}, {inputs} test "
            f"input{'s' * (inputs != 1)} x their augmentations)"
        )

    def data_note(self) -> str:
        """Which tasks of each subset the selection (max_size, max_tasks) kept, and why it
        left the others out ("" when it keeps them all)."""
        o = self.options
        return B.selection_note(self.build, o.max_size or o.canvas, o.max_tasks)

    def votes(self, split: Split, predictions: torch.Tensor, q_halt=None) -> Votes:
        """The ranked answers of every (task, test input) of ``split``."""
        if predictions.shape != split.labels.shape:
            raise TaskError(
                f"arc: predictions {tuple(predictions.shape)} must match the split's "
                f"{tuple(split.labels.shape)}"
            )
        info = split.info
        return vote(
            predictions,
            info["group"],
            info["dihedral"],
            info["perm"],
            q_halt,
            num_groups=len(info["answers"]),
        )

    def score(self, split: Split, predictions: torch.Tensor, q_halt=None) -> dict[str, float]:
        """pass@1/2/5/10, all_pass@1/2 and output_pass@1/2 (see :mod:`rimppl.tasks.arc.vote`),
        and ``cell``:
        the mean over rows of the fraction of non-PAD label tokens predicted right."""
        info = split.info
        scores = pass_at_k(
            self.votes(split, predictions, q_halt), info["answers"], info["group_task"]
        )
        labels = split.labels
        supervised = labels != PAD  # (N, L)
        right = (predictions.to(labels.device) == labels) & supervised
        per_row = right.sum(-1).double() / supervised.sum(-1).clamp(min=1).double()
        keys = ("pass@1", "pass@2", "pass@5", "pass@10", "all_pass@1", "all_pass@2",
                "output_pass@1", "output_pass@2")  # fmt: skip
        out = {key: scores[key] for key in keys}
        out["cell"] = per_row.mean().item()
        return out

    def report(self, split: Split, predictions: torch.Tensor, q_halt, out_dir: Path) -> list[Path]:
        """Write ``out_dir/submission.json`` (ARC Prize format, see
        :mod:`rimppl.tasks.arc.submission`); returns [its path]."""
        info = split.info
        votes = self.votes(split, predictions, q_halt)
        submission = make_submission(votes, info["task_ids"], info["group_task"])
        return [write_submission(submission, Path(out_dir) / "submission.json")]

    def solutions(self) -> dict[str, list[list[list[int]]]]:
        """The test subset's solutions in the Kaggle layout (for ``score_submission``)."""
        b = self.build
        if not all(t.output is not None for i in b.test_indices for t in b.puzzles[i].test):
            raise TaskError(f"arc test subset {b.test_subset!r} has no solutions")
        return {
            b.puzzles[i].id: [np.asarray(t.output).tolist() for t in b.puzzles[i].test]
            for i in b.test_indices
        }
