"""Every final-answer decoder of :func:`rimppl.evaluation.decoders.decode` against a plain
Python loop over each problem's particles: hand-built cases where the right pick is obvious
(ties, all wrong, all right, K=1, NaN and -inf weights, NaN halting logits) and random ones.

The oracle's reading of the module docstring: a NaN weight or logit ranks below every number
(-inf included: it ties with -inf), ties go to the lowest particle index unless the decoder
names another tie-break."""

from __future__ import annotations

import math
import random

import pytest
import torch

from rimppl.evaluation import decoders as D

FINAL = ("best", "verified", "vote", "verifier", "qhalt", "top1", "halt_first")


def _rank(x: float) -> float:
    return -math.inf if math.isnan(x) else x


def _argmax(items, key) -> int:
    """The first index with the largest key (a plain loop)."""
    best = None
    for i in items:
        if best is None or key(i) > key(best):
            best = i
    return best


def _oracle(d, answers, q, lw, defects, record, p, independent) -> tuple[list, float]:
    """Problem p's (answer, q_halt) under decoder d, by loops."""
    K = len(answers[p])
    ks = range(K)
    w = [_rank(lw[p][k]) for k in ks]
    if d == "best":
        k = _argmax(ks, lambda k: w[k])
    elif d == "verified":
        ok = [k for k in ks if defects[p][k] == 0]
        k = _argmax(ok or ks, lambda k: w[k])
    elif d == "vote":
        mass: dict[tuple, float] = {}
        own = [1.0 if independent else (0.0 if math.isnan(lw[p][k]) else math.exp(lw[p][k]))
               for k in ks]  # fmt: skip
        for k in ks:
            mass[tuple(answers[p][k])] = mass.get(tuple(answers[p][k]), 0.0) + own[k]
        top = max(mass.values())
        k = _argmax([k for k in ks if mass[tuple(answers[p][k])] == top], lambda k: own[k])
    elif d == "verifier":
        k = _argmax(ks, lambda k: (-defects[p][k], _rank(q[p][k])))
    elif d == "qhalt":
        k = _argmax(ks, lambda k: _rank(q[p][k]))
    elif d == "top1":
        steps = len(record["top1"])
        mean = [sum(float(record["top1"][s][p * K + k]) for s in range(steps)) / steps for k in ks]
        k = _argmax(ks, lambda k: _rank(mean[k]))
    elif d == "halt_first":
        qs = [
            [float(record["q_halt"][s][p * K + k]) for k in ks]
            for s in range(len(record["q_halt"]))
        ]
        S = len(qs)
        first = [next((s for s in range(S) if qs[s][k] > 0), S) for k in ks]
        k = _argmax(ks, lambda k: (-first[k], _rank(qs[min(first[k], S - 1)][k])))
        s = min(first[k], S - 1)
        return record["answers"][s][p * K + k].tolist(), qs[s][k]
    else:
        raise AssertionError(d)
    return list(answers[p][k]), q[p][k]


def _check(answers, q, lw, defects, record=None, independent=False):
    b, K, _ = answers.shape
    record = record if record is not None else _record(answers, q)
    out = D.decode(FINAL, answers, q, lw, defects, record, b, K, independent=independent)
    A, Q, W, F = answers.tolist(), q.tolist(), lw.tolist(), defects.tolist()
    for d in FINAL:
        chosen, q_chosen = out[d]
        for p in range(b):
            want, want_q = _oracle(d, A, Q, W, F, record, p, independent)
            assert chosen[p].tolist() == want, (d, p)
            got_q = float(q_chosen[p])
            assert (math.isnan(got_q) and math.isnan(want_q)) or got_q == want_q, (d, p)


def _record(answers, q, steps: int = 1) -> dict:
    b, K, L = answers.shape
    flat = answers.reshape(b * K, L)
    return {"answers": [flat] * steps, "q_halt": [q.reshape(-1)] * steps,
            "top1": [torch.linspace(0.1, 0.9, b * K)] * steps}  # fmt: skip


ANS = torch.tensor([[[1], [2], [2], [3]]])  # b=1, K=4: answer [2] held twice


def test_ties_go_to_the_lowest_index_or_the_named_tie_break():
    lw = torch.full((1, 4), math.log(0.25))
    q = torch.tensor([[0.5, 0.5, 0.5, 0.5]])
    _check(ANS, q, lw, torch.tensor([[1, 1, 1, 1]]))  # all wrong: everything ties
    _check(ANS, q, lw, torch.tensor([[0, 0, 0, 0]]))  # all right
    _check(ANS, torch.tensor([[0.0, 1.0, 2.0, 2.0]]), lw, torch.tensor([[0, 1, 0, 0]]))


def test_one_particle():
    one = torch.tensor([[[4, 5]], [[6, 7]]])  # b=2, K=1
    _check(one, torch.tensor([[1.0], [-1.0]]), torch.zeros(2, 1), torch.tensor([[2], [0]]))


def test_a_verified_particle_of_weight_zero_is_still_the_verified_pick():
    """The only verified particle has weight 0 (log-weight -inf): `verified` must return
    it, not the heaviest unverified one."""
    lw = torch.tensor([[0.0, -math.inf, -math.inf, -math.inf]])
    defects = torch.tensor([[2, 1, 0, 3]])
    out = D.decode(("verified",), ANS, torch.zeros(1, 4), lw, defects, None, 1, 4)
    assert out["verified"][0].tolist() == [[2]]
    _check(ANS, torch.zeros(1, 4), lw, defects)


def test_a_nan_halting_logit_ranks_last():
    """A particle whose q_halt came out NaN must not win qhalt, verifier or halt_first."""
    q = torch.tensor([[0.3, math.nan, -0.2, 0.1]])
    defects = torch.tensor([[0, 0, 1, 0]])
    out = D.decode(("qhalt", "verifier", "halt_first"), ANS, q, torch.zeros(1, 4), defects,
                   _record(ANS, q), 1, 4)  # fmt: skip
    assert out["qhalt"][0].tolist() == [[1]]
    assert out["verifier"][0].tolist() == [[1]]
    assert out["halt_first"][0].tolist() == [[1]]
    _check(ANS, q, torch.zeros(1, 4), defects)


def test_a_failed_problem_decodes_without_nan_weights_winning():
    """SMC marks a failed problem's log-weights NaN: every decoder still returns a particle."""
    lw = torch.tensor([[math.nan] * 4, [math.log(0.5), math.log(0.5), -math.inf, -math.inf]])
    answers = torch.cat([ANS, torch.tensor([[[9], [8], [7], [7]]])])
    _check(answers, torch.zeros(2, 4), lw, torch.tensor([[1, 1, 1, 1], [1, 2, 0, 0]]))


def test_halt_first_takes_the_answer_of_the_step_it_halted_at():
    # K=3, S=3: particle 2 halts at step 0 only ("one right only at step 1"); particle 0 at 1
    q_steps = [torch.tensor([-1.0, -1.0, 0.5]), torch.tensor([2.0, -1.0, -1.0]),
               torch.tensor([3.0, 3.0, -1.0])]  # fmt: skip
    answers = [torch.tensor([[s * 10 + k] for k in range(3)]) for s in range(3)]
    record = {"q_halt": q_steps, "answers": answers, "top1": [torch.zeros(3)] * 3}
    final = answers[-1][None]  # (1, 3, 1)
    q = q_steps[-1][None]
    out = D.decode(("halt_first",), final, q, torch.zeros(1, 3), torch.zeros(1, 3), record, 1, 3)
    assert out["halt_first"][0].tolist() == [[2]] and out["halt_first"][1].tolist() == [0.5]
    _check(final, q, torch.zeros(1, 3), torch.zeros(1, 3, dtype=torch.long), record)


@pytest.mark.parametrize("independent", [False, True])
def test_every_final_decoder_equals_the_loop_on_random_cases(independent):
    rng = random.Random(1)
    specials = [math.nan, -math.inf]
    for _ in range(30):
        b, K, L, S = rng.randint(1, 3), rng.randint(1, 6), rng.randint(1, 2), rng.randint(1, 3)
        answers = torch.tensor([[[rng.randint(0, 2) for _ in range(L)] for _ in range(K)]
                                for _ in range(b)])  # fmt: skip
        q = torch.tensor([[rng.choice([-1.0, 0.0, 1.0, 2.0]) for _ in range(K)] for _ in range(b)])
        raw = [[rng.choice([0.0, 1.0, 2.0, -1.0]) for _ in range(K)] for _ in range(b)]
        lw = torch.log_softmax(torch.tensor(raw), -1)
        for p in range(b):  # a weight 0 here and there
            if K > 1 and rng.random() < 0.3:
                lw[p, rng.randrange(K)] = -math.inf
        if rng.random() < 0.2:
            q[rng.randrange(b), rng.randrange(K)] = rng.choice(specials)
        defects = torch.tensor([[rng.choice([0, 0, 1, 3]) for _ in range(K)] for _ in range(b)])
        g = torch.Generator().manual_seed(rng.randint(0, 10**6))
        record = {
            "answers": [torch.randint(0, 3, (b * K, L), generator=g) for _ in range(S)],
            "q_halt": [torch.randint(-2, 3, (b * K,), generator=g).float() for _ in range(S)],
            "top1": [torch.randint(0, 3, (b * K,), generator=g).float() for _ in range(S)],
        }
        _check(answers, q, lw, defects, record, independent)
