"""Particles over a trained reasoner: the episode program equals the training-time reasoner,
resampling keeps every particle on one deterministic trajectory, the answer weights telescope,
and the decoders pick what they say."""

import pytest
import torch

import rimppl as rim
from rimppl.evaluation import compare as C
from rimppl.evaluation import decoders as D
from rimppl.evaluation import particles as P
from rimppl.models.answer_weights import AnswerWeight
from rimppl.models.trm import TRMConfig
from rimppl.programs import PROGRAMS
from rimppl.programs.episode import deep_supervision
from rimppl.tasks import TASKS
from rimppl.training.reasoner import Reasoner

TASK = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=6)


def _reasoner(program="trm", **kw):
    torch.manual_seed(0)
    meta = TASK.meta
    net = TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16, layers=1, heads=2,
                    puzzle_emb_len=1)  # fmt: skip
    r = Reasoner(program, net, cycles=2, steps=2, **kw).eval()
    with torch.no_grad():  # a halting head past its -5 start, so q_halt varies
        r.trm.q_head.weight.normal_(0, 0.5)
    return r


@pytest.mark.parametrize("program", ["trm", "hrm", "rimformer"])
def test_noise_free_episode_equals_the_reasoner_step_by_step(program):
    r = _reasoner(program)
    split = TASK.test_split()
    cfg = P.ParticleConfig(particles=1, weight="none", noise=0.0, resample="never")
    machine = P.episode_machine(r, TASK, cfg)
    x = r.trm.embed(split.inputs, split.puzzle_ids)
    y0, z0 = r.initial_carry(len(split))
    kwargs = {"k": r.k} if r.history else {}
    inner = PROGRAMS.build(program).program
    with torch.no_grad():
        y, z = machine(x, y0, z0, split.inputs, inner=inner, sup_steps=3, cycles=2, steps=2,
                       **kwargs)  # fmt: skip
        ry, rz = y0, z0
        for _ in range(3):
            out = r(split.inputs, split.puzzle_ids, ry, rz)
            ry, rz = out.y, out.z
    assert torch.equal(y, ry) and torch.equal(z, rz)
    # K = 1 without noise under SMC: the unroll's answers exactly
    res = P.run_particles(r, TASK, split, cfg, sup_steps=3)
    assert torch.equal(res.answers["verifier"], r.trm.logits(ry).argmax(-1))


class _RowInit:
    """z0 made distinct per particle row, deterministically (so each row's trajectory is known)."""

    def __call__(self, z):
        rows = torch.arange(z.shape[0], dtype=z.dtype)[:, None, None]
        return z + 0.3 * torch.sin(rows * 1.7 + torch.arange(z.shape[-1], dtype=z.dtype))


def test_resampling_keeps_every_particle_on_one_trajectory():
    """Noise only in z0; after resampling at every step each final particle must be exactly
    the deterministic rollout of its ancestor's z0 (y, z and the RIMformer history moved as
    one)."""
    r = _reasoner("rimformer")
    split = TASK.test_split()
    b, K = len(split), 8
    answer = AnswerWeight(r.trm.logits, r.trm.q_logits, TASK, weight="both", lam=2.0)
    reweight = {**r.machine_reweighters(), "answer": answer}
    keep = lambda v: v  # noqa: E731
    machine = rim.Machine(deep_supervision, solve={"z": r.trm.net, "y0": keep, "z0": _RowInit()},
                          generate={"y": r.trm.net}, reweight=reweight)  # fmt: skip
    x = r.trm.embed(split.inputs, split.puzzle_ids)
    y0, z0 = r.initial_carry(b)
    inner = PROGRAMS.build("rimformer").program
    kw = dict(inner=inner, sup_steps=3, cycles=2, steps=2, k=r.k)
    with torch.no_grad():
        res = machine.run(rim.SMC(particles=K, resample="always", resampler="multinomial"),
                          x, y0, z0, split.inputs, **kw)  # fmt: skip
        y_final = res.values[0]  # (b, K, P + L, D)
        # every row's own deterministic rollout
        expand = lambda t: t.repeat_interleave(K, 0)  # noqa: E731
        ys, _ = rim.Machine(
            deep_supervision,
            solve={"z": r.trm.net, "y0": keep, "z0": _RowInit()},
            generate={"y": r.trm.net},
            reweight=r.machine_reweighters(),
        )(  # fmt: skip
            expand(x), expand(y0), expand(z0), expand(split.inputs), **kw
        )
    ys = ys.view(b, K, *ys.shape[1:])
    anc = res.ancestors  # (b, K) initial particle of each final particle
    assert (anc != torch.arange(K)).any(), "resampling never moved a particle"
    expected = ys[torch.arange(b)[:, None], anc]
    assert torch.allclose(y_final, expected, atol=1e-5)


def test_increment_weights_telescope_to_the_final_potential():
    r = _reasoner()
    split = TASK.test_split()
    cfg = P.ParticleConfig(particles=6, weight="verifier", noise=0.5, resample="never", lam=1.5)
    machine = P.episode_machine(r, TASK, cfg)
    x = r.trm.embed(split.inputs, split.puzzle_ids)
    y0, z0 = r.initial_carry(len(split))
    with torch.no_grad():
        trm = PROGRAMS.build("trm").program
        res = machine.run(rim.SMC(particles=6, resample="never"), x, y0, z0, split.inputs,
                          inner=trm, sup_steps=3, cycles=2, steps=2)  # fmt: skip
        y = res.values[0].reshape(-1, *res.values[0].shape[2:])
        answers = r.trm.logits(y).argmax(-1)
    v = TASK.verify(split.inputs.repeat_interleave(6, 0), answers).view(-1, 6).float()
    expected = torch.log_softmax(-1.5 * v, -1)  # V_0 is the same for every particle
    assert torch.allclose(res.log_weights, expected, atol=1e-5)


def test_decoders_pick_what_they_say():
    answers = torch.tensor([[[1, 1], [2, 2], [2, 2], [3, 3]]])  # (b=1, K=4, L=2)
    w = torch.tensor([[0.4, 0.25, 0.25, 0.1]])
    assert D.vote(answers, w).item() in (1, 2)  # [2, 2] holds 0.5 > 0.4
    assert D.vote(answers, torch.tensor([[0.6, 0.15, 0.15, 0.1]])).item() == 0
    assert D.count_distinct(answers).tolist() == [3]
    lw = w.log()
    q = torch.tensor([[0.0, 1.0, -1.0, 2.0]])
    defects = torch.tensor([[3, 0, 0, 1]])
    out = D.decode(("best", "verified", "vote"), answers, q, lw, defects, None, 1, 4)
    assert out["best"][0].tolist() == [[1, 1]]
    assert out["verified"][0].tolist() == [[2, 2]]  # the heaviest verified particle
    out = D.decode(("verifier", "qhalt"), answers, q, lw, defects, {}, 1, 4)
    assert out["verifier"][0].tolist() == [[2, 2]] and out["qhalt"][0].tolist() == [[3, 3]]
    record = {  # particle 2 halts first (step 1), with the answer it had then
        "q_halt": [torch.tensor([-1.0, -1.0, -1.0, -1.0]), torch.tensor([-1.0, -1.0, 2.0, 0.5]),
                   torch.tensor([3.0, 3.0, 3.0, 3.0])],
        "answers": [torch.zeros(4, 2, dtype=torch.long), torch.arange(8).view(4, 2),
                    torch.ones(4, 2, dtype=torch.long)],
    }  # fmt: skip
    chosen, q_at = D.halt_first(record, answers, q, 1, 4)
    assert chosen.tolist() == [[4, 5]] and q_at.tolist() == [2.0]


def test_particle_settings_that_cannot_run_are_refused():
    with pytest.raises(P.ParticleError, match="copies of one deterministic run"):
        P.ParticleConfig(particles=8, noise=0.0, init_noise=0.0).validate(TASK)
    with pytest.raises(P.ParticleError, match="weight: .oracle. is not one of"):
        P.ParticleConfig(weight="oracle").validate(TASK)
    with pytest.raises(rim.RimError, match="nope"):
        P.ParticleConfig(resampler="nope").validate(TASK)
    with pytest.raises(rim.RimError, match="ess_threshold"):
        P.ParticleConfig(ess_threshold=2.0).validate(TASK)

    class NoVerifier:
        name, has_verifier = "arc", False

    with pytest.raises(P.ParticleError, match="use weight qhalt"):
        P.ParticleConfig(weight="verifier").validate(NoVerifier())
    assert P.ParticleConfig(weight="qhalt").validate(NoVerifier())


def test_calls_are_counted_per_problem():
    r = _reasoner()
    res = P.run_particles(r, TASK, TASK.test_split(), P.ParticleConfig(particles=4, noise=0.1),
                          sup_steps=2)  # fmt: skip
    assert res.calls_per_problem == 4 * 2 * 2 * (2 + 1)
    rows = C.compare(r, TASK, TASK.test_split(), P.ParticleConfig(particles=4, noise=0.1),
                     sup_steps=2)  # fmt: skip
    calls = {(row["method"], row["decoder"]): row["calls"] for row in rows}
    assert calls[("unroll", "8 steps")] == calls[("smc", "best")] == calls[("independent", "vote")]


def test_weighing_per_recursion_runs_the_same_computation():
    """One recursion at a time is the same deterministic computation as all of them."""
    r = _reasoner()
    split = TASK.test_split()
    per_step = P.ParticleConfig(particles=1, weight="none", noise=0.0, resample="never")
    per_rec = P.ParticleConfig(particles=1, weight="none", noise=0.0, resample="never",
                               every="recursion")  # fmt: skip
    a = P.run_particles(r, TASK, split, per_step, sup_steps=2).answers["qhalt"]
    b = P.run_particles(r, TASK, split, per_rec, sup_steps=2).answers["qhalt"]
    assert torch.equal(a, b)
    res = P.run_particles(r, TASK, split, P.ParticleConfig(particles=4, every="recursion"),
                          sup_steps=2)  # fmt: skip
    assert res.ess.shape == (2 * 2, len(split))  # one weighted step per recursion
    with pytest.raises(P.ParticleError, match="history"):
        P.run_particles(_reasoner("rimformer"), TASK, split, per_rec, sup_steps=1)


def test_a_seed_fixes_every_draw_and_leaves_the_callers_generator_alone():
    """One seed, one answer (the noise and the resampling draws); the caller's torch random
    state is the same after the run as before it."""
    r, split = _reasoner(), TASK.test_split()

    def run(seed):
        cfg = P.ParticleConfig(particles=4, noise=0.5, resample="always", seed=seed)
        return P.run_particles(r, TASK, split, cfg, sup_steps=2).q_halt["best"]

    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a, b, c = run(0), run(0), run(1)
    assert torch.equal(torch.random.get_rng_state(), before)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    with pytest.raises(P.ParticleError, match="seed"):
        P.ParticleConfig(seed=-1).validate(TASK)
