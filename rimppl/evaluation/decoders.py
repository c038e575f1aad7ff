"""Decoders: one answer per problem out of its K particles.

- SMC: ``best`` (the highest final weight), ``vote`` (the weighted vote over distinct
  decoded answers), ``verified`` (the highest-weight particle whose answer passes the
  verifier; the best otherwise).
- independent runs: ``verifier`` (fewest defects: best-of-K by the verifier), ``qhalt``
  (highest final halting logit), ``vote`` (majority vote), ``top1`` (highest mean top-1
  probability over supervision steps: C-Voting), ``halt_first`` (the particle whose q_halt
  crosses 0 first, with its answer at that step: "speed is confidence").

Every decoder is a batched tensor selection over (problems b, particles K).

>>> import torch
>>> answers = torch.tensor([[[1, 2], [3, 4], [3, 4]]])        # b=1 problem, K=3 particles
>>> vote(answers, torch.tensor([[0.5, 0.3, 0.3]])).tolist()    # answer [3, 4] weighs 0.6
[1]
>>> count_distinct(answers).tolist()
[2]
"""

from __future__ import annotations

import torch

SMC_DECODERS = ("best", "vote", "verified")
INDEPENDENT_DECODERS = ("verifier", "qhalt", "vote", "top1", "halt_first")


def pick(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """values (b, K, ...) at particle idx (b,) -> (b, ...)."""
    return values[torch.arange(values.shape[0], device=values.device), idx]


def count_distinct(answers: torch.Tensor) -> torch.Tensor:
    """(b,) number of distinct answers among each problem's K particles."""
    b, K, L = answers.shape
    _, inverse = torch.unique(answers.reshape(b * K, L), dim=0, return_inverse=True)
    ids = inverse.view(b, K).sort(1).values
    return 1 + (ids[:, 1:] != ids[:, :-1]).sum(1)


def vote(answers: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """(b,) the particle holding the answer with the largest total weight (ties: the
    heaviest single particle among the tied answers' holders, then the lowest index)."""
    b, K, L = answers.shape
    _, inverse = torch.unique(answers.reshape(b * K, L), dim=0, return_inverse=True)
    groups = inverse.view(b, K)  # (b, K) answer id of each particle
    totals = torch.zeros(b, int(inverse.max()) + 1, dtype=weights.dtype, device=weights.device)
    totals.scatter_add_(1, groups, weights)
    mass = totals.gather(1, groups)  # (b, K) total weight of each particle's answer
    # Lexicographic: answer mass first, then the particle's own weight.
    best = mass.max(1, keepdim=True).values
    candidate = torch.where(mass >= best, weights, torch.full_like(weights, -1.0))
    return candidate.argmax(1)


def decode(decoders, answers, q, lw, defects, record, b, K):
    """{decoder: (answers (b, L), q_halt (b,))}."""
    out = {}
    weights = torch.nan_to_num(lw.exp(), nan=0.0)  # a failed problem: all weights 0
    big = torch.finfo(torch.float32).max
    for d in decoders:
        if d == "best":
            idx = torch.nan_to_num(lw, nan=-big).argmax(1)
        elif d == "verified":
            ok = defects == 0
            score = torch.where(ok, torch.nan_to_num(lw, nan=-big), torch.full_like(lw, -big))
            idx = torch.where(ok.any(1), score.argmax(1), torch.nan_to_num(lw, nan=-big).argmax(1))
        elif d == "vote":
            w = weights if record is None else torch.ones_like(weights)
            idx = vote(answers, w)
        elif d == "verifier":
            # fewest defects; ties by the halting head
            key = -defects.double() * 1e6 + q.double().clamp(-1e5, 1e5)
            idx = key.argmax(1)
        elif d == "qhalt":
            idx = q.argmax(1)
        elif d == "top1":
            top1 = torch.stack(record["top1"]).mean(0).view(b, K)  # (b, K) mean over steps
            idx = top1.argmax(1)
        elif d == "halt_first":
            out[d] = halt_first(record, answers, q, b, K)
            continue
        else:  # pragma: no cover - the tuples above list every decoder
            raise ValueError(f"unknown decoder {d!r}")
        out[d] = (pick(answers, idx), pick(q, idx))
    return out


def halt_first(record, answers, q, b, K):
    """The particle whose q_halt crosses 0 at the earliest step, with its answer then."""
    qs = torch.stack(record["q_halt"]).view(-1, b, K)  # (S, b, K)
    steps_ = qs.shape[0]
    halted = qs > 0
    first = torch.where(halted.any(0), halted.float().argmax(0), steps_)  # (b, K)
    # earliest step, ties by the q_halt at that step
    q_at = qs.gather(0, first.clamp(max=steps_ - 1)[None]).squeeze(0)
    key = -first.double() * 1e6 + q_at.double().clamp(-1e5, 1e5)
    idx = key.argmax(1)  # (b,)
    step = first.gather(1, idx[:, None]).squeeze(1).clamp(max=steps_ - 1)  # (b,)
    all_answers = torch.stack(record["answers"]).view(steps_, b, K, -1)  # (S, b, K, L)
    rows = torch.arange(b, device=idx.device)
    chosen = all_answers[step, rows, idx]  # (b, L)
    return chosen, qs[step, rows, idx]


__all__ = [
    "INDEPENDENT_DECODERS",
    "SMC_DECODERS",
    "count_distinct",
    "decode",
    "halt_first",
    "pick",
    "vote",
]
