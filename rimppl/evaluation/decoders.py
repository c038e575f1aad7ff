"""Decoders: one answer per problem out of its K particles.

- SMC: ``best`` (the highest final weight), ``vote`` (the weighted vote over distinct
  decoded answers), ``verified`` (the highest-weight particle whose answer passes the
  verifier; the best otherwise).
- independent runs: ``verifier`` (fewest defects: best-of-K by the verifier), ``qhalt``
  (highest final halting logit), ``vote`` (majority vote), ``top1`` (highest mean top-1
  probability over supervision steps: C-Voting), ``halt_first`` (the particle whose q_halt
  crosses 0 first, with its answer at that step: "speed is confidence").
- both, over every weighted step's answers (:class:`Steps`), at no extra network call:
  ``first_verified`` (the first step, in order, at which some particle's answer passes the
  verifier, and the heaviest such particle then; where no step verifies, the
  ``best_weight_any_step`` answer), ``best_weight_any_step`` (the answer with the highest
  potential under the run's ranking weight over all steps and particles: -lambda x defects,
  log sigmoid(q_halt), or both; ties by the particle's normalised weight at that step, then
  q_halt, then the later step), ``vote_all_steps`` (the weighted vote over all steps'
  answers, every step's normalised weights summing to 1: independent runs' are uniform),
  ``best_value`` (with a learned value head, no verifier: the answer whose step had the
  highest value logit over all steps and particles; ties by the later step, then q_halt).

Every decoder is a batched tensor selection over (problems b, particles K).

>>> import torch
>>> answers = torch.tensor([[[1, 2], [3, 4], [3, 4]]])        # b=1 problem, K=3 particles
>>> vote(answers, torch.tensor([[0.5, 0.3, 0.3]])).tolist()    # answer [3, 4] weighs 0.6
[1]
>>> count_distinct(answers).tolist()
[2]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

ALL_STEP_DECODERS = ("first_verified", "best_weight_any_step", "vote_all_steps")
VALUE_DECODERS = ("best_value",)  # over every step too, for a model with a value head
SMC_DECODERS = ("best", "vote", "verified", *ALL_STEP_DECODERS, *VALUE_DECODERS)
INDEPENDENT_DECODERS = (
    "verifier", "qhalt", "vote", "top1", "halt_first", *ALL_STEP_DECODERS, *VALUE_DECODERS
)  # fmt: skip
DECODERS = tuple(dict.fromkeys(SMC_DECODERS + INDEPENDENT_DECODERS))
NEEDS_VERIFIER = ("verified", "verifier", "first_verified")
NEEDS_VALUE = VALUE_DECODERS  # a model trained with a value head


@dataclass
class Steps:
    """Every weighted step's particles, in each step's own particle order (S steps).

    answers (S, b, K, L); q (S, b, K) halting logits; defects (S, b, K) or None without a
    verifier; weights (S, b, K) the normalised weights after the step's increment (before
    its resampling; uniform for unweighted runs); potential (S, b, K) the log-potential of
    each answer under the ranking weight; value (S, b, K) the value head's logits, or None
    without one.
    """

    answers: torch.Tensor
    q: torch.Tensor
    defects: torch.Tensor | None
    weights: torch.Tensor
    potential: torch.Tensor
    value: torch.Tensor | None = None

    def flat(self, t: torch.Tensor) -> torch.Tensor:
        """(S, b, K, ...) -> (b, S * K, ...), step-major within a problem."""
        s, b, k = t.shape[:3]
        return t.movedim(0, 1).reshape(b, s * k, *t.shape[3:])


def lex_argmax(keys, mask: torch.Tensor | None = None) -> torch.Tensor:
    """(b,) index of the lexicographic maximum of ``keys`` (each (b, M)) over M, among the
    ``mask`` (b, M) candidates (None: all; a row with none falls back to all); ties after
    the last key: the lowest index.

    >>> lex_argmax([torch.tensor([[1., 2., 2.]]), torch.tensor([[9., 0., 1.]])]).tolist()
    [2]
    """
    cand = torch.ones_like(keys[0], dtype=torch.bool) if mask is None else mask.clone()
    cand = torch.where(cand.any(1, keepdim=True), cand, torch.ones_like(cand))
    for key in keys:
        key = torch.nan_to_num(key.double(), nan=-math.inf)
        masked = torch.where(cand, key, -math.inf)
        cand = cand & (masked >= masked.max(1, keepdim=True).values)
    return cand.double().argmax(1)  # the first remaining candidate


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


def decode(decoders, answers, q, lw, defects, record, b, K, *, independent=None, steps=None):
    """{decoder: (answers (b, L), q_halt (b,))}. ``independent`` (None: ``record`` is not
    None) makes ``vote`` count particles instead of weights; ``steps`` (a :class:`Steps`)
    feeds the all-step decoders."""
    if independent is None:
        independent = record is not None
    out = {}
    weights = torch.nan_to_num(lw.exp(), nan=0.0)  # a failed problem: all weights 0
    # lex_argmax ranks NaN below every number (a failed problem's weights, a NaN logit)
    for d in decoders:
        if d == "best":
            idx = lex_argmax([lw])
        elif d == "verified":  # a verified particle of weight 0 is still verified
            idx = lex_argmax([lw], mask=defects == 0)
        elif d == "vote":
            w = torch.ones_like(weights) if independent else weights
            idx = vote(answers, w)
        elif d == "verifier":
            idx = lex_argmax([-defects.double(), q])  # fewest defects; ties by the halting head
        elif d == "qhalt":
            idx = lex_argmax([q])
        elif d == "top1":
            top1 = torch.stack(record["top1"]).mean(0).view(b, K)  # (b, K) mean over steps
            idx = lex_argmax([top1])
        elif d == "halt_first":
            out[d] = halt_first(record, answers, q, b, K)
            continue
        elif d in ALL_STEP_DECODERS:
            out[d] = ALL_STEP[d](steps)
            continue
        elif d == "best_value":
            out[d] = best_value(steps)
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
    idx = lex_argmax([-first.double(), q_at])  # (b,)
    step = first.gather(1, idx[:, None]).squeeze(1).clamp(max=steps_ - 1)  # (b,)
    all_answers = torch.stack(record["answers"]).view(steps_, b, K, -1)  # (S, b, K, L)
    rows = torch.arange(b, device=idx.device)
    chosen = all_answers[step, rows, idx]  # (b, L)
    return chosen, qs[step, rows, idx]


def best_weight_any_step(steps: Steps) -> tuple[torch.Tensor, torch.Tensor]:
    """The highest-potential answer over all steps and particles (module docstring)."""
    s = steps.potential.shape[0]
    later = torch.arange(s, device=steps.q.device, dtype=torch.float64)[:, None, None]
    keys = [steps.potential, steps.weights, steps.q, later.expand_as(steps.q)]
    idx = lex_argmax([steps.flat(k) for k in keys])
    return pick(steps.flat(steps.answers), idx), pick(steps.flat(steps.q), idx)


def first_verified(steps: Steps) -> tuple[torch.Tensor, torch.Tensor]:
    """The first step's heaviest verified answer; the best_weight_any_step one where no step
    verifies (module docstring)."""
    if steps.defects is None:
        raise ValueError("first_verified needs a verifier's defects")
    ok = steps.defects == 0  # (S, b, K)
    step_ok = ok.any(2)  # (S, b)
    first = step_ok.double().argmax(0)  # (b,) the first step with a verified answer
    rows = torch.arange(first.shape[0], device=first.device)
    at = lambda t: t[first, rows]  # noqa: E731  (b, K, ...) at each problem's first step
    idx = lex_argmax([at(steps.weights), at(steps.q)], mask=at(ok))
    found = step_ok.any(0)
    fallback, q_fallback = best_weight_any_step(steps)
    chosen = torch.where(found[:, None], pick(at(steps.answers), idx), fallback)
    return chosen, torch.where(found, pick(at(steps.q), idx), q_fallback)


def vote_all_steps(steps: Steps) -> tuple[torch.Tensor, torch.Tensor]:
    """The weighted vote over every step's answers (each step's weights sum to 1)."""
    idx = vote(steps.flat(steps.answers), steps.flat(steps.weights.double()))
    return pick(steps.flat(steps.answers), idx), pick(steps.flat(steps.q), idx)


def best_value(steps: Steps) -> tuple[torch.Tensor, torch.Tensor]:
    """The answer at the (step, particle) with the highest value logit over every step: a
    selector that needs no verifier (ties: the later step, then q_halt)."""
    if steps.value is None:
        raise ValueError("best_value needs the value head's logits (a model with value=true)")
    s = steps.value.shape[0]
    later = torch.arange(s, device=steps.q.device, dtype=torch.float64)[:, None, None]
    keys = [steps.value, later.expand_as(steps.q), steps.q]
    idx = lex_argmax([steps.flat(k) for k in keys])
    return pick(steps.flat(steps.answers), idx), pick(steps.flat(steps.q), idx)


ALL_STEP = {
    "first_verified": first_verified,
    "best_weight_any_step": best_weight_any_step,
    "vote_all_steps": vote_all_steps,
}


__all__ = [
    "ALL_STEP_DECODERS",
    "DECODERS",
    "INDEPENDENT_DECODERS",
    "NEEDS_VALUE",
    "VALUE_DECODERS",
    "NEEDS_VERIFIER",
    "Steps",
    "best_value",
    "best_weight_any_step",
    "first_verified",
    "lex_argmax",
    "vote_all_steps",
    "SMC_DECODERS",
    "count_distinct",
    "decode",
    "halt_first",
    "pick",
    "vote",
]
