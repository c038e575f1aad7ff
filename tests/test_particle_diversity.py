"""The particle diversity options each do what they say: tempering from 0 weighs the first
step uniformly, soft resampling keeps the target unbiased, resample-move parts the copies (and
its calls are counted), noise goes only where it is placed; the defaults change nothing."""

import pytest
import torch

import rimppl as rim
from rimppl.evaluation import particles as P
from rimppl.models.proposals import CopyMove
from rimppl.models.trm import TRMConfig
from rimppl.tasks import TASKS
from rimppl.training.reasoner import Reasoner

TASK = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=4)


def _reasoner():
    torch.manual_seed(0)
    meta = TASK.meta
    net = TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16, layers=1, heads=2,
                    puzzle_emb_len=1)  # fmt: skip
    return Reasoner("trm", net, cycles=1, steps=1).eval()


def _run(cfg, sup_steps=3):
    return P.run_particles(_reasoner(), TASK, TASK.test_split(), cfg, sup_steps=sup_steps)


def test_tempering_from_zero_weighs_the_first_step_uniformly():
    cfg = P.ParticleConfig(particles=8, noise=0.5, temper="linear", temper_start=0.0,
                           resample="never", lam=3.0)  # fmt: skip
    one = _run(cfg, sup_steps=1)
    assert torch.equal(one.ess, torch.full_like(one.ess, 8.0))  # beta_1 = 0: uniform
    untempered = _run(P.ParticleConfig(particles=8, noise=0.5, resample="never", lam=3.0), 1)
    assert bool((untempered.ess < 8 - 1e-3).any())  # the same draws, weighed, differ
    beta = cfg.beta(5)
    assert [beta(t) for t in range(1, 6)] == [0.0, 0.25, 0.5, 0.75, 1.0]


def test_soft_resampling_keeps_the_target():
    """Drawing from the mixture and weighting offspring by W / (K q) is unbiased: averaged
    over many draws, each ancestor's offspring weight (the normalised weights times the
    log-evidence shift) equals W; a weight-0 particle may be drawn but weighs 0."""
    w = torch.tensor([[0.7, 0.2, 0.1, 0.0]]).repeat(20000, 1)
    smc = rim.SMC(particles=4, resampler="multinomial", soft=0.5)
    from rimppl.interpreters.smc import SMCMessenger, _ParticleState

    msg = SMCMessenger(smc, _ParticleState(20000, 4, torch.device("cpu"), torch.float32))
    anc, log_w, shift = msg.draw(w)
    assert torch.allclose(log_w.exp().sum(-1), torch.ones(20000))
    mass = torch.zeros(20000, 4).scatter_add_(1, anc, (log_w + shift).exp()).mean(0)
    assert torch.allclose(mass, w[0], atol=0.01)
    assert bool((anc == 3).any())  # the zero-weight particle is still drawn ...
    assert float(log_w.exp()[anc == 3].max()) == 0.0  # ... with weight 0
    with pytest.raises(rim.RimError, match="soft"):
        rim.SMC(soft=1.0)


def test_moves_part_the_copies_and_are_counted():
    z = torch.tensor([[[1.0]], [[1.0]], [[1.0]], [[2.0]]])  # one problem, K=4, rows 1-2 copy 0
    move = CopyMove(lambda h, inj: h, sigma=0.1, moves=2, particles=4)
    assert move.copies(z).tolist() == [False, True, True, False]
    out = move(z, torch.zeros_like(z))
    assert out[0] == 1.0 and out[3] == 2.0 and len(set(out.flatten().tolist())) == 4
    base = P.ParticleConfig(particles=8, noise=0.3, resample="always")
    still, moved = _run(base), _run(P.ParticleConfig(**{**base.__dict__, "move_steps": 2}))
    assert moved.calls_per_problem == still.calls_per_problem + 8 * 3 * 2
    assert moved.distinct.double().mean() >= still.distinct.double().mean()
    with pytest.raises(P.ParticleError, match="move_steps"):
        P.ParticleConfig(move_steps=1, resample="never").validate(TASK)


def test_noise_goes_only_where_it_is_placed():
    """Noise on the solution only, with no init noise: z follows the deterministic network
    from z0 except through y; on the latent only, y is the network's output of (y, z)."""
    r = _reasoner()
    cfg = P.ParticleConfig(particles=2, noise=0.5, noise_on="solution", init_noise=0.0)
    m = P.episode_machine(r, TASK, cfg)
    assert m.handler("solve", "z").sigma == 0.0 and m.handler("generate", "y").sigma == 0.5
    cfg = P.ParticleConfig(particles=2, noise=0.5, noise_on="latent", init_on="solution")
    m = P.episode_machine(r, TASK, cfg)
    assert m.handler("solve", "z").sigma == 0.5 and m.handler("generate", "y").sigma == 0.0
    assert m.handler("solve", "y0").sigma == 0.5 and m.handler("solve", "z0").sigma == 0.0
    default = P.episode_machine(r, TASK, P.ParticleConfig(noise=0.3, init_noise=0.2))
    sig = [default.handler(k, n).sigma for k, n in
           [("solve", "z"), ("generate", "y"), ("solve", "y0"), ("solve", "z0")]]  # fmt: skip
    assert sig == [0.3, 0.3, 0.0, 0.2]  # today's placement


def test_options_that_would_do_nothing_are_refused():
    for bad, match in [
        (dict(temper_start=0.5), "temper_start"),
        (dict(temper="linear", weight="none"), "temper"),
        (dict(soft=0.3, resample="never"), "soft"),
        (dict(soft=1.0), "soft"),
        (dict(particles=1, noise=0.0, noise_on="latent"), "noise_on"),
        (dict(noise=0.3, init_noise=0.0, init_on="solution"), "init_on"),
    ]:
        with pytest.raises(P.ParticleError, match=match):
            P.ParticleConfig(**bad).validate(TASK)


def test_resampling_and_weight_options_that_would_do_nothing_are_refused():
    # rimppl eval --interpreter smc --resample always --ess-threshold 0.3 (and the others) ran
    # and wrote results as though the option had acted.
    for bad, match in [
        (dict(ess_threshold=0.3, resample="always"), "ess_threshold"),
        (dict(ess_threshold=0.3, resample="never"), "ess_threshold"),
        (dict(resampler="residual", resample="never"), "resampler"),
        (dict(lam=2.0, weight="qhalt"), "lam"),
        (dict(lam=2.0, weight="none"), "lam"),
        (dict(form="potential", weight="none"), "form"),
    ]:
        with pytest.raises(P.ParticleError, match=match):
            P.ParticleConfig(**bad).validate(TASK)
    for good in [  # where they act
        dict(ess_threshold=0.3),
        dict(resampler="residual", resample="always"),
        dict(lam=2.0, weight="both"),
        dict(form="potential", weight="qhalt"),
    ]:
        P.ParticleConfig(**good).validate(TASK)
