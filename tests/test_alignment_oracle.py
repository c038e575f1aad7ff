"""The halting/value head's AUROC against sklearn.metrics.roc_auc_score (ties, constant
scores, infinities), and ``rimppl eval``'s alignment figures on the cases sklearn refuses: one
class, NaN scores (n/a and said why, never a crash or a made-up 0.5)."""

from __future__ import annotations

import math

import pytest
import torch

from rimppl.cli.eval import _alignment
from rimppl.evaluation.alignment import auroc
from rimppl.tasks import TASKS

metrics = pytest.importorskip("sklearn.metrics")


@pytest.mark.parametrize("kind", ["normal", "ties", "constant", "infinite", "bfloat16"])
def test_auroc_equals_sklearn(kind):
    g = torch.Generator().manual_seed(len(kind))
    for _ in range(20):
        n = int(torch.randint(2, 80, (1,), generator=g))
        scores = torch.randn(n, generator=g)
        if kind == "ties":
            scores = torch.randint(0, 3, (n,), generator=g).float()
        elif kind == "constant":
            scores = torch.full((n,), 0.7)
        elif kind == "infinite":
            scores = torch.where(torch.rand(n, generator=g) < 0.3, math.inf, scores)
            scores[0] = -math.inf
        elif kind == "bfloat16":
            scores = scores.bfloat16()  # coarse: many ties
        labels = torch.rand(n, generator=g) < 0.4
        labels[0], labels[-1] = True, False
        want = metrics.roc_auc_score(labels.numpy(), scores.double().clamp(-1e300, 1e300).numpy())
        assert auroc(scores, labels) == pytest.approx(want, abs=1e-12)


TASK = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=4)


def test_eval_alignment_is_na_and_says_why_for_one_class_and_for_nan_scores():
    split = TASK.test_split()
    right = split.labels.clone()
    wrong = right.clone()
    wrong[:, 0] = (wrong[:, 0] + 1) % TASK.meta.vocab_size
    preds = torch.stack([right, torch.stack([right[0], right[1], wrong[2], wrong[3]])])
    q = torch.tensor([[0.1, 0.2, 0.3, 0.4], [2.0, 1.0, math.nan, -1.0]])  # step 2: one NaN
    al = _alignment(TASK, split, preds, q, None)
    assert al["final_exact_rows"] == 2
    want = metrics.roc_auc_score([1, 1, 0, 0], [0.1, 0.2, 0.3, 0.4])
    assert al["q_halt_auroc"][0] == pytest.approx(want)  # a finite step keeps its figure
    assert al["q_halt_auroc"][1] is None  # NaN: no ranking, and said
    assert "q_halt is NaN on 1 of 4 rows at step 2" in al["na"]
    every = _alignment(TASK, split, torch.stack([right, right]), q.nan_to_num(), None)
    assert every["q_halt_auroc"] == [None, None] and "every row's is right" in every["na"]
