"""The held-out ARC split: every test input of the test subset under every augmentation of its
puzzle (never translated), with what the vote needs per row.

Rows are ordered by task, augmentation (the identity first), test input. A row's puzzle
identifier is its augmented puzzle's, the one its demonstrations are trained with. Labels
are the augmented test outputs (all PAD where the subset has no solutions).

``split.info`` holds: ``task_ids`` (the test tasks in order), ``task`` (N,) and
``test_index`` (N,) of every row, ``dihedral`` (N,) and ``perm`` (N, 10) its augmentation,
``group`` (N,) its (task, test input) group, ``group_task`` (groups,) the task of each
group, ``answers`` (one original output grid per group, or None) and ``canvas``.

Memory: 16 N S^2 bytes for the two long tensors the protocol asks for; N = test inputs x
augmentations: ARC-AGI-1 at ``num_aug=1000`` has N = 386k, 5.6 GB at S = 30 (built in ~30 s
on one core; ARC-AGI-2: 165k, 2.4 GB); ``test_aug`` keeps the first few augmentations of
each task instead.

>>> import numpy as np
>>> from rimppl.tasks.arc.io import Pair, Puzzle
>>> from rimppl.tasks.arc.build import ARCBuild
>>> from rimppl.tasks.arc.dataset import AugmentedPuzzles
>>> g = lambda rows: np.array(rows, dtype=np.uint8)
>>> p = Puzzle("p", (Pair(g([[1, 2]]), g([[2, 1]])),), (Pair(g([[3, 4]]), g([[4, 3]])),), "-")
>>> build = ARCBuild((p,), ("s",), (True,), "s", {})
>>> split = make_test_split(build, AugmentedPuzzles.of(build, num_aug=3), canvas=4)
>>> len(split), split.puzzle_ids.tolist(), split.info["task_ids"]
(4, [1, 2, 3, 4], ['p'])
"""

from __future__ import annotations

import numpy as np
import torch

from rimppl.tasks.arc.build import ARCBuild
from rimppl.tasks.arc.dataset import AugmentedPuzzles, PairCanvases
from rimppl.tasks.arc.render import CHUNK, render
from rimppl.tasks.base import Split


def make_test_split(
    build: ARCBuild, groups: AugmentedPuzzles, canvas: int, test_aug: int = 0
) -> Split:
    """The test split of ``build`` (``test_aug`` > 0: only the first ``test_aug``
    augmentations of each task, the identity first)."""
    tests = build.test_indices
    pairs = [t for i in tests for t in build.puzzles[i].test]
    counts = np.array([len(build.puzzles[i].test) for i in tests], dtype=np.int64)
    group_start = np.concatenate([[0], np.cumsum(counts)])  # (tasks + 1,)
    table = PairCanvases.of(pairs, canvas)
    rows_group, rows_aug = [], []
    for t, i in enumerate(tests):
        augs = np.arange(groups.start[i], groups.start[i + 1])
        if test_aug > 0:
            augs = augs[:test_aug]
        # rows (augmentation, test input), augmentation-major
        rows_aug.append(np.repeat(augs, counts[t]))
        rows_group.append(np.tile(np.arange(group_start[t], group_start[t + 1]), len(augs)))
    aug = np.concatenate(rows_aug)
    group = np.concatenate(rows_group)
    k, perm = groups.k[aug], groups.perm[aug]
    n = len(aug)
    x = torch.empty((n, canvas * canvas), dtype=torch.long)
    y = torch.empty((n, canvas * canvas), dtype=torch.long)
    for lo in range(0, n, CHUNK):  # fill the long tensors a chunk at a time: no uint8 copy
        sl = slice(lo, lo + CHUNK)
        g, zero = group[sl], np.zeros((len(group[sl]), 2), dtype=np.int64)
        args = (k[sl], perm[sl], zero)
        x[sl] = torch.from_numpy(render(table.inputs[g], table.input_shapes[g], *args))
        y[sl] = torch.from_numpy(render(table.outputs[g], table.output_shapes[g], *args))
    task = np.repeat(np.arange(len(tests)), counts)[group]
    info = {
        "task_ids": [build.puzzles[i].id for i in tests],
        "task": task,
        "test_index": group - group_start[task],
        "dihedral": k.astype(np.int64),
        "perm": perm.astype(np.int64),
        "group": group,
        "group_task": np.repeat(np.arange(len(tests)), counts),
        "answers": [t.output for t in pairs],
        "canvas": canvas,
        "subset": build.test_subset,
    }
    ids = torch.as_tensor(aug + 1, dtype=torch.long)
    return Split("test", x, y, ids, info)
