"""How well a learned signal foresees the final answer's correctness: AUROC per step.

A value head (or the halting head) is useful as a particle weight only if, at step t, it
ranks the trajectories whose *final* answer will be right above those whose final answer
will be wrong. The AUROC of the signal at step t against final correctness is that
probability (ties count one half): 1 is a perfect ranking, 0.5 chance, below 0.5 misranks.

:func:`auroc` is the rank form (Mann-Whitney U with mid-ranks for ties), O(N log N) and a
batched tensor computation; :func:`alignment` is one AUROC per supervision step.

>>> import torch
>>> auroc(torch.tensor([0.1, 0.4, 0.35, 0.8]), torch.tensor([0, 0, 1, 1]))
0.75
>>> auroc(torch.tensor([1.0, 1.0]), torch.tensor([0, 1]))        # a tie: one half
0.5
>>> import math; math.isnan(auroc(torch.tensor([1.0, 2.0]), torch.tensor([1, 1])))
True
"""

from __future__ import annotations

import math

import torch


def midranks(x: torch.Tensor) -> torch.Tensor:
    """(N,) ranks 1..N of ``x``, tied values sharing the mean of their ranks (float64).

    >>> midranks(torch.tensor([3.0, 1.0, 3.0])).tolist()
    [2.5, 1.0, 2.5]
    """
    x = x.double().flatten()
    _, inverse, counts = torch.unique(x, sorted=True, return_inverse=True, return_counts=True)
    ends = counts.cumsum(0).double()  # rank of the last member of each distinct value
    mid = ends - (counts.double() - 1) / 2
    return mid[inverse]


def auroc(scores: torch.Tensor, labels: torch.Tensor) -> float:
    """P(score of a random positive > score of a random negative) + P(tie) / 2, from ranks;
    NaN when ``labels`` (N,) hold only one class (no pair to rank)."""
    labels = labels.flatten().bool()
    scores = scores.flatten()
    if scores.shape != labels.shape:
        raise ValueError(f"scores {tuple(scores.shape)} and labels {tuple(labels.shape)} differ")
    if torch.isnan(scores.double()).any():
        raise ValueError("auroc: a score is NaN; rank finite scores")
    pos = int(labels.sum())
    neg = labels.numel() - pos
    if pos == 0 or neg == 0:
        return math.nan
    rank_sum = midranks(scores)[labels].sum().item()
    return (rank_sum - pos * (pos + 1) / 2) / (pos * neg)


def exact_rows(split, predictions: torch.Tensor, ignore_label: int | None = None) -> torch.Tensor:
    """(N,) bool: every supervised token of the row predicted right (training's halting and
    value target); ``ignore_label`` tokens (ARC's PAD) are not supervised."""
    labels = split.labels
    supervised = labels != ignore_label if ignore_label is not None else torch.ones_like(
        labels, dtype=torch.bool
    )  # fmt: skip
    right = (predictions.to(labels.device) == labels) | ~supervised
    return right.all(-1) & supervised.any(-1)


def alignment(signals: dict[str, torch.Tensor], correct: torch.Tensor) -> dict[str, list[float]]:
    """{name + "_auroc": [AUROC at step 1, 2, ...]} of each signal (S, N) against the final
    correctness (N,) of the same rows."""
    return {
        f"{name}_auroc": [auroc(per_step[s], correct) for s in range(per_step.shape[0])]
        for name, per_step in signals.items()
    }


__all__ = ["alignment", "auroc", "exact_rows", "midranks"]
