"""The ARC evaluation as TRM's ``evaluators/arc.py`` does it: crop every prediction, undo its
augmentation, vote per (task, test input), score pass@K.

1. crop each predicted row to its largest top-left rectangle of colours, 2. undo the
augmentation (inverse dihedral, inverse colour permutation), 3. group by (task, test input):
each distinct answer gets its count and the mean sigmoid(q_halt) of the rows that gave it;
answers rank by count, then mean confidence, then first occurrence (the identity
augmentation comes first), 4. an input is solved at K when its answer is among the top K.

An empty crop (PAD or EOS at the top-left cell) is no answer: it takes no rank (the reference
ranks it like any grid; an empty grid is never an ARC answer, so this only frees a slot).

Three aggregations, named: ``pass@K`` (TRM's, and the ARC Prize benchmarking harness's
``scoring.py``) scores each task by the fraction of its test inputs solved and averages over
tasks; ``all_pass@K`` (HRM's notebook) counts a task only if all its test inputs are solved;
``output_pass@K`` scores each test output separately (the Kaggle competition's stated rule:
the fraction of all test outputs solved, so a task with three test inputs weighs three times
one with one).

>>> import numpy as np
>>> from rimppl.tasks.arc.encoding import encode
>>> a, b = np.array([[1, 2]], np.uint8), np.array([[3]], np.uint8)
>>> rows = np.stack([encode(a, 4), encode(b, 4), encode(b, 4), encode(a, 4)])
>>> ident = np.tile(np.arange(10), (4, 1))
>>> votes = vote(rows, group=np.zeros(4, int), k=np.zeros(4, int), perm=ident,
...              q_halt=np.array([3.0, -1.0, -1.0, 0.0]), num_groups=1)
>>> [g.tolist() for g in votes.ranked(0)]       # a 2-2 tie: the more confident answer first
[[[1, 2]], [[3]]]
>>> pass_at_k(votes, [b], group_task=np.array([0]), ks=(1, 2))
{'pass@1': 0.0, 'pass@2': 1.0, 'all_pass@1': 0.0, 'all_pass@2': 1.0, 'output_pass@1': 0.0, 'output_pass@2': 1.0}
"""  # noqa: E501

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rimppl.tasks.arc.render import BLANK, unrender
from rimppl.tasks.base import TaskError

KS = (1, 2, 5, 10)


@dataclass(frozen=True, eq=False)
class Votes:
    """The ranked candidate answers of every (task, test input) group, sorted by group then
    rank: candidate c answers group ``group[c]`` at rank ``rank[c]`` (0 = first)."""

    group: np.ndarray  # (C,) int64
    rank: np.ndarray  # (C,) int64
    count: np.ndarray  # (C,) int64 rows that gave the answer
    confidence: np.ndarray  # (C,) float64 their mean sigmoid(q_halt)
    grids: np.ndarray  # (C, S, S) uint8, BLANK outside the answer
    shapes: np.ndarray  # (C, 2) int64
    num_groups: int

    def ranked(self, g: int, top: int | None = None) -> list[np.ndarray]:
        """Group g's answers as (h, w) grids, best first (at most ``top``)."""
        lo, hi = np.searchsorted(self.group, [g, g + 1])
        hi = hi if top is None else min(hi, lo + top)
        return [self.grids[c, : self.shapes[c, 0], : self.shapes[c, 1]] for c in range(lo, hi)]


def _keys(canvases: np.ndarray, shapes: np.ndarray, group: np.ndarray | None = None):
    """One void (bytes) key per row: (group,) shape and canvas."""
    parts = [] if group is None else [np.asarray(group, ">i8").view(np.uint8).reshape(-1, 8)]
    parts += [np.asarray(shapes, ">i8").view(np.uint8).reshape(-1, 16)]
    parts += [canvases.reshape(len(canvases), int(np.prod(canvases.shape[1:])))]
    raw = np.ascontiguousarray(np.concatenate(parts, axis=1))
    return raw.view(np.dtype((np.void, raw.shape[1])))[:, 0]


def vote(
    predictions: np.ndarray | torch.Tensor,  # (N, S*S) predicted tokens
    group: np.ndarray,  # (N,) (task, test input) group of each row
    k: np.ndarray,  # (N,) dihedral transform of each row
    perm: np.ndarray,  # (N, 10) colour permutation of each row
    q_halt: np.ndarray | torch.Tensor | None,  # (N,) halting logits, or None
    num_groups: int,
) -> Votes:
    """Candidates of every group, ranked (see the module docstring)."""
    n = len(predictions)
    group = np.asarray(group, dtype=np.int64)
    if group.shape != (n,) or np.asarray(k).shape != (n,) or np.asarray(perm).shape != (n, 10):
        raise TaskError(f"ARC vote: need one group, transform and permutation per row ({n})")
    if q_halt is None:
        conf = np.full(n, 0.5)
    else:
        q = q_halt.detach().float().cpu().numpy() if torch.is_tensor(q_halt) else q_halt
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if q.shape != (n,):
            raise TaskError(f"ARC vote: q_halt has {q.shape[0]} values for {n} rows")
        conf = 1.0 / (1.0 + np.exp(-q))
    canvases, shapes = unrender(predictions, k, perm)
    valid = np.nonzero(shapes[:, 0] > 0)[0]
    keys = _keys(canvases[valid], shapes[valid], group[valid])
    _, first, inverse, count = np.unique(
        keys, return_index=True, return_inverse=True, return_counts=True
    )
    inverse = inverse.reshape(-1)
    mean_conf = np.bincount(inverse, weights=conf[valid], minlength=len(first)) / count
    rows = valid[first]  # the first row giving each candidate
    cand_group = group[rows]
    order = np.lexsort((rows, -mean_conf, -count, cand_group))
    cand_group = cand_group[order]
    starts = np.searchsorted(cand_group, cand_group, side="left")
    return Votes(
        group=cand_group,
        rank=np.arange(len(order)) - starts,
        count=count[order],
        confidence=mean_conf[order],
        grids=canvases[rows[order]],
        shapes=shapes[rows[order]],
        num_groups=num_groups,
    )


def answer_canvases(answers: list[np.ndarray], side: int) -> tuple[np.ndarray, np.ndarray]:
    """(groups, S, S) canvases (BLANK outside) and (groups, 2) shapes of the answer grids."""
    out = np.full((len(answers), side, side), BLANK, dtype=np.uint8)
    shapes = np.zeros((len(answers), 2), dtype=np.int64)
    for g, a in enumerate(answers):
        if a is None:
            raise TaskError(
                f"ARC scoring needs the solution of every test input; group {g} has none "
                "(the test subset has no solutions file): write a submission instead"
            )
        h, w = a.shape
        if h <= side and w <= side:
            out[g, :h, :w] = a
        shapes[g] = h, w  # an answer larger than the canvas can never be matched
    return out, shapes


def correct(votes: Votes, answers: list[np.ndarray]) -> np.ndarray:
    """(C,) whether each candidate equals its group's answer."""
    side = votes.grids.shape[-1]
    canv, shapes = answer_canvases(answers, side)
    same_shape = (votes.shapes == shapes[votes.group]).all(-1)
    same_cells = (votes.grids == canv[votes.group]).all((-1, -2))
    return same_shape & same_cells


def solved_ranks(votes: Votes, answers: list[np.ndarray]) -> np.ndarray:
    """(groups,) the rank of each group's right answer (a large number where it is absent)."""
    if len(answers) != votes.num_groups:
        raise TaskError(f"ARC scoring: {len(answers)} answers for {votes.num_groups} groups")
    best = np.full(votes.num_groups, np.iinfo(np.int64).max)
    hit = correct(votes, answers)
    np.minimum.at(best, votes.group[hit], votes.rank[hit])
    return best


def aggregate(solved: np.ndarray, group_task: np.ndarray) -> tuple[float, float, float]:
    """(pass, all_pass, output_pass) of (groups,) booleans: mean over tasks of the fraction
    solved, the fraction of tasks with every input solved, and the fraction of all inputs
    solved."""
    group_task = np.asarray(group_task, dtype=np.int64)
    tasks = int(group_task.max()) + 1 if len(group_task) else 0
    if tasks == 0:
        return 0.0, 0.0, 0.0
    inputs = np.bincount(group_task, minlength=tasks)
    right = np.bincount(group_task, weights=solved.astype(np.float64), minlength=tasks)
    return (float((right / inputs).mean()), float((right == inputs).mean()),
            float(right.sum() / inputs.sum()))  # fmt: skip


def pass_at_k(
    votes: Votes, answers: list[np.ndarray], group_task: np.ndarray, ks=KS
) -> dict[str, float]:
    """``pass@K``, ``all_pass@K`` and ``output_pass@K`` for every K in ``ks`` (see the
    module docstring)."""
    ranks = solved_ranks(votes, answers)
    three = {K: aggregate(ranks < K, group_task) for K in ks}
    out = {f"pass@{K}": three[K][0] for K in ks}
    out.update({f"all_pass@{K}": three[K][1] for K in ks})
    out.update({f"output_pass@{K}": three[K][2] for K in ks})
    return out
