"""The decoders over every supervision step's answers (first_verified, best_weight_any_step,
vote_all_steps) against a plain per-problem oracle, on hand-built and random recordings; a
decoder that cannot apply is refused in one line; a run records every step for SMC too."""

import random

import pytest
import torch

from rimppl.evaluation import decoders as D
from rimppl.evaluation import particles as P
from rimppl.evaluation.unroll import predict
from rimppl.models.trm import TRMConfig
from rimppl.tasks import TASKS
from rimppl.training.reasoner import Reasoner

TASK = TASKS.build("sudoku", grid="4x4", num_blanks=2, test_size=6)  # easy: some verify


def _reasoner():
    torch.manual_seed(0)
    meta = TASK.meta
    net = TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16, layers=1, heads=2,
                    puzzle_emb_len=1)  # fmt: skip
    r = Reasoner("trm", net, cycles=2, steps=2).eval()
    with torch.no_grad():  # a halting head past its -5 start, so q_halt varies
        r.trm.q_head.weight.normal_(0, 0.5)
    return r


def _oracle(steps: D.Steps, p: int) -> dict[str, tuple[list[int], float]]:
    """Problem p's answer per decoder, written as loops over (step, particle)."""
    S, _, K = steps.q.shape
    cells = [(t, k) for t in range(S) for k in range(K)]
    ans = lambda t, k: steps.answers[t, p, k].tolist()  # noqa: E731
    val = lambda x, t, k: float(x[t, p, k])  # noqa: E731
    key = lambda c: (val(steps.potential, *c), val(steps.weights, *c), val(steps.q, *c), c[0])  # noqa: E731
    best = max(cells, key=lambda c: (key(c), -cells.index(c)))
    out = {"best_weight_any_step": (ans(*best), val(steps.q, *best))}
    fv = out["best_weight_any_step"]
    for t in range(S):
        ok = [k for k in range(K) if int(steps.defects[t, p, k]) == 0]
        if ok:
            k = max(ok, key=lambda k: (val(steps.weights, t, k), val(steps.q, t, k), -k))
            fv = (ans(t, k), val(steps.q, t, k))
            break
    out["first_verified"] = fv
    mass: dict[tuple, float] = {}
    for t, k in cells:
        mass[tuple(ans(t, k))] = mass.get(tuple(ans(t, k)), 0.0) + val(steps.weights, t, k)
    top = max(mass.values())
    holders = [c for c in cells if mass[tuple(ans(*c))] >= top - 1e-12]
    v = max(holders, key=lambda c: (val(steps.weights, *c), -cells.index(c)))
    out["vote_all_steps"] = (ans(*v), val(steps.q, *v))
    return out


def _check(steps: D.Steps) -> None:
    for name, fn in D.ALL_STEP.items():
        chosen, q = fn(steps)
        for p in range(steps.q.shape[1]):
            want, want_q = _oracle(steps, p)[name]
            assert chosen[p].tolist() == want, (name, p)
            assert float(q[p]) == pytest.approx(want_q), (name, p)


def test_hand_built_recording_where_the_right_answer_is_known_per_step():
    # b=2 problems, K=2 particles, S=3 steps, answers of length 1; answer 7 is right.
    answers = torch.tensor([[[1], [2]], [[3], [4]]])[None].repeat(3, 1, 1, 1)
    answers[1, 0, 1] = 7  # problem 0: particle 1 verifies at step 1 (and particle 0 at 2)
    answers[2, 0, 0] = 7
    defects = (answers[..., 0] != 7).long()
    weights = torch.tensor([[0.5, 0.5], [0.5, 0.5]])[None].repeat(3, 1, 1)
    weights[2, 1] = torch.tensor([0.9, 0.1])  # problem 1 never verifies: its heaviest at 2
    q = torch.zeros(3, 2, 2)
    steps = D.Steps(answers, q, defects, weights, -defects.float())
    fv, _ = D.first_verified(steps)
    assert fv[:, 0].tolist() == [7, 3]  # problem 1 falls back to best_weight_any_step
    bw, _ = D.best_weight_any_step(steps)
    assert bw[0, 0] == 7  # potential 0 beats -1
    _check(steps)


def test_all_step_decoders_equal_the_oracle_on_random_recordings():
    rng = random.Random(0)
    for _ in range(30):
        S, b, K, L = rng.randint(1, 4), rng.randint(1, 3), rng.randint(1, 5), rng.randint(1, 2)
        g = torch.Generator().manual_seed(rng.randint(0, 10**6))
        answers = torch.randint(0, 3, (S, b, K, L), generator=g)
        defects = torch.randint(0, 3, (S, b, K), generator=g) * (answers.sum(-1) % 2)
        weights = torch.rand(S, b, K, generator=g)
        weights = weights / weights.sum(-1, keepdim=True)
        q = torch.randint(-2, 3, (S, b, K), generator=g).float()  # ties happen
        potential = -defects.float() + 0.5 * torch.randint(0, 2, (S, b, K), generator=g)
        _check(D.Steps(answers, q, defects, weights, potential))


def test_a_decoder_that_needs_a_verifier_is_refused_in_one_line():
    class NoVerifier:
        name, has_verifier = "arc", False

    cfg = P.ParticleConfig(weight="qhalt", decoders="first_verified")
    with pytest.raises(P.ParticleError, match="decoders: first_verified needs a verifier"):
        cfg.validate(NoVerifier())
    with pytest.raises(P.ParticleError, match="'nope' is not one of"):
        P.ParticleConfig(decoders="vote,nope").validate(TASK)
    everything = P.ParticleConfig(weight="qhalt").chosen_decoders(NoVerifier(), independent=True)
    assert "first_verified" not in everything and "vote_all_steps" in everything
    some = P.ParticleConfig(decoders="vote_all_steps, best")
    assert some.chosen_decoders(TASK, independent=False) == ("best", "vote_all_steps")


class _Lenient(type(TASK)):
    """The 4x4 task with a verifier that an untrained network passes now and then: an answer
    verifies when its first cell is an even token (defects: its parity)."""

    def verify(self, inputs, predictions):
        return (predictions[:, 0] % 2).long()


def test_first_verified_of_one_deterministic_run_is_its_first_verified_step():
    """K = 1 without noise is the unroll: first_verified must be the unroll's answer at the
    first step whose answer verifies (where none does: every defect count ties, so the step
    with the highest q_halt)."""
    task = _Lenient(TASK.options)
    r, split = _reasoner(), task.test_split()
    preds, q = predict(r, split, sup_steps=4)  # (S, N, L), (S, N)
    cfg = P.ParticleConfig(particles=1, weight="none", noise=0.0, resample="never")
    res = P.run_particles(r, task, split, cfg, sup_steps=4)
    ok = torch.stack([task.verify(split.inputs, p.long()) == 0 for p in preds])  # (S, N)
    assert ok.any(0).any() and not ok.any(0).all()  # both cases occur
    for n in range(len(split)):
        t = int(ok[:, n].double().argmax()) if ok[:, n].any() else int(q[:, n].argmax())
        assert res.answers["first_verified"][n].tolist() == preds[t, n].tolist()


@pytest.mark.parametrize("resample", ["always", "never"])
def test_a_run_decodes_every_step_it_ran(resample):
    """SMC records every step (resampled or not): first_verified verifies on every problem
    where some final particle's answer does; one particle and one step leave every
    all-step decoder the final answer."""
    r, task = _reasoner(), _Lenient(TASK.options)
    split = task.test_split()
    cfg = P.ParticleConfig(particles=4, noise=0.3, resample=resample)
    res = P.run_particles(r, task, split, cfg, sup_steps=3)
    assert {"first_verified", "best_weight_any_step", "vote_all_steps"} <= set(res.answers)
    ok = task.verify(split.inputs, res.answers["first_verified"]) == 0
    assert res.any_verified.any() and bool((ok >= res.any_verified).all())
    one = P.run_particles(r, task, split, P.ParticleConfig(particles=1, noise=0.3), sup_steps=1)
    for d in ("first_verified", "best_weight_any_step", "vote_all_steps"):
        assert torch.equal(one.answers[d], one.answers["best"])
