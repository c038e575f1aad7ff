"""Training under noise against independent oracles: noise 0 (and a value head) computes the
plain reasoner bit for bit, a noisy reasoner's mean is the plain one, a drawn step is the
plain loop ``f(...) + sigma * eps`` on the same generator state, the anneal schedule is its
formula, and the learned scale is bounded and trained through the draw."""

from __future__ import annotations

import math

import pytest
import torch

import rimppl as rim
from rimppl.models.proposals import LearnedScale
from rimppl.models.trm import TRMConfig
from rimppl.training.reasoner import Reasoner

B, L, V = 3, 8, 6


def _net(value: bool = False) -> TRMConfig:
    return TRMConfig(vocab_size=V, seq_len=L, dim=16, layers=1, heads=2, puzzle_emb_len=1,
                     value_head=value)  # fmt: skip


def _reasoner(value: bool = False, **noise) -> Reasoner:
    torch.manual_seed(0)  # every reasoner starts from the same weights
    return Reasoner("trm", _net(value), cycles=2, steps=2, **noise)


def _inputs(r: Reasoner):
    g = torch.Generator().manual_seed(1)
    tokens = torch.randint(0, V, (B, L), generator=g)
    y, z = r.initial_carry(B)
    return tokens, torch.zeros(B, dtype=torch.long), y, z


@pytest.mark.parametrize("value", [False, True])
@pytest.mark.parametrize(
    "noise",
    [dict(), dict(noise=0.5), dict(noise=0.5, noise_on="latent"), dict(init_noise=0.5),
     dict(noise=0.5, learned_scale=True)],
)  # fmt: skip
def test_the_mean_of_a_noisy_reasoner_is_the_plain_reasoner_bit_for_bit(value, noise):
    plain, noisy = _reasoner(value), _reasoner(value, **noise)
    state = {k: v for k, v in noisy.state_dict().items() if "noise_head" not in k}
    assert all(torch.equal(v, plain.state_dict()[k]) for k, v in state.items())
    args = _inputs(plain)
    reset = torch.tensor([True, False, True])
    a = plain(*args, reset)
    for interp in (None, rim.Unroll()):  # the plain call, and Unroll taking the mean
        b = noisy(*args, reset, interpreter=interp)
        for name in ("logits", "q_halt", "y", "z", "q_continue"):
            assert torch.equal(getattr(a, name), getattr(b, name)), (name, interp)
        assert (b.value is None) == (not value)
        if value:
            assert torch.equal(a.value, b.value)


def test_compiled_noisy_reasoner_computes_the_eager_plain_one():
    from rimppl.training.compiling import compile_reasoner

    plain, noisy = _reasoner(True), _reasoner(True, noise=0.5)
    compile_reasoner(noisy, backend="eager")
    args = _inputs(plain)
    a, b = plain(*args), noisy(*args)
    assert torch.equal(a.logits, b.logits) and torch.equal(a.value, b.value)


def _loop(r: Reasoner, tokens, ids, y, z, sigma_z, sigma_y, scale=None):
    """TRM under noise written out: per recursion `steps` latent updates z = f(z, y + x) +
    sigma eps, then y = f(y, z) + sigma eps, eps drawn in that order (the oracle)."""
    x = r.trm.embed(tokens, ids)
    f = r.trm.net
    cycles, steps = r.compute()
    for _ in range(cycles):
        for _ in range(steps):
            out = f(z, y + x)
            if sigma_z:
                s = sigma_z if scale is None else sigma_z * scale(out)
                z = out + s * torch.randn(out.shape)
            else:
                z = out
        out = f(y, z)
        if sigma_y:
            s = sigma_y if scale is None else sigma_y * scale(out)
            y = out + s * torch.randn(out.shape)
        else:
            y = out
    return r.trm.logits(y), y, z


@pytest.mark.parametrize(
    "noise_on, sz, sy", [("both", 0.3, 0.3), ("latent", 0.3, 0.0), ("solution", 0.0, 0.3)]
)
def test_a_drawn_step_is_f_plus_sigma_eps_on_the_same_generator_state(noise_on, sz, sy):
    r = _reasoner(noise=0.3, noise_on=noise_on)
    args = _inputs(r)
    torch.manual_seed(5)
    got = r(*args, interpreter=rim.Unroll(draw=True))
    torch.manual_seed(5)
    with torch.no_grad():
        logits, y, z = _loop(r, *args, sz, sy)
    assert torch.allclose(got.logits, logits, atol=1e-6, rtol=0)
    assert torch.allclose(got.y, y, atol=1e-6) and torch.allclose(got.z, z, atol=1e-6)
    assert not torch.allclose(got.logits, r(*args).logits)  # the draw acts


def test_a_learned_scale_multiplies_sigma_per_row_as_its_formula_says():
    r = _reasoner(noise=0.3, learned_scale=True)
    with torch.no_grad():
        r.noise_head.weight.normal_()
        r.noise_head.bias.fill_(0.2)
    head = r.noise_head

    def scale(out):  # the documented formula, by hand
        raw = out[:, 0] @ head.weight + head.bias
        return torch.exp(3.0 * torch.tanh(raw / 3.0))[:, None, None]

    args = _inputs(r)
    torch.manual_seed(2)
    got = r(*args, interpreter=rim.Unroll(draw=True))
    torch.manual_seed(2)
    with torch.no_grad():
        logits, _, _ = _loop(r, *args, 0.3, 0.3, scale=scale)
    assert torch.allclose(got.logits, logits, atol=1e-5, rtol=0)


def test_the_learned_scale_is_bounded_and_gets_a_gradient_through_the_draw():
    head = LearnedScale(dim=4)
    with torch.no_grad():
        head.weight.fill_(1e6)
    out = torch.tensor([[[1.0] * 4], [[-1.0] * 4]])  # raw +4e6 and -4e6
    factor = head(out).flatten()
    assert factor.tolist() == pytest.approx([math.exp(3.0), math.exp(-3.0)], rel=1e-6)
    fresh = LearnedScale(dim=4)
    loc = torch.randn(5, 2, 4)
    torch.manual_seed(0)
    draw = rim.Gaussian(loc, 0.5 * fresh(loc)).rsample()
    (draw**2).sum().backward()
    assert fresh.weight.grad.abs().sum() > 0 and fresh.bias.grad.abs() > 0


@pytest.mark.parametrize("steps, end", [(5, 0.1), (2, 0.0), (7, 0.9)])
def test_the_anneal_factor_is_linear_from_noise_to_noise_end(steps, end):
    from rimppl.training.config import TrainConfig

    config = TrainConfig(noise=0.5, noise_schedule="anneal", noise_end=end, train_steps=steps)
    r = _reasoner(noise=0.5, noise_on="latent", init_noise=0.2)
    for s in range(1, steps + 1):
        want = 0.5 + (end - 0.5) * (s - 1) / (steps - 1)  # the formula, with noise_end
        assert config.noise * config.noise_factor(s) == pytest.approx(want, abs=1e-12)
        r.set_noise_factor(config.noise_factor(s))
        assert r.noisy["z"].sigma == pytest.approx(want) and r.noisy["y"].sigma == 0.0
        assert r.init_noise * r.noise_factor == pytest.approx(0.2 * want / 0.5)
    assert config.final_noise == pytest.approx(end)


def test_resample_move_draws_with_the_learned_scale_like_every_other_update():
    """A learned-scale run's particles: the move after a resampling is the same proposal as
    the updates, f(z, y + x) + sigma x scale(out) x eps on the copies (oracle by hand)."""
    from rimppl.evaluation.particles import ParticleConfig, episode_machine
    from rimppl.tasks import TASKS

    r = _reasoner(noise=0.3, learned_scale=True)
    with torch.no_grad():
        r.noise_head.bias.fill_(-1.0)  # w = 0: every row's scale is exp(3 tanh(-1 / 3))
    task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=2)
    cfg = ParticleConfig(particles=2, weight="qhalt", noise=0.3, move_steps=1)
    move = episode_machine(r, task, cfg).handler("solve", "move")
    z = torch.randn(1, L + 1, 16).repeat(2, 1, 1)  # one problem, particle 1 copies 0
    injection = torch.randn(2, L + 1, 16)
    torch.manual_seed(3)
    with torch.no_grad():
        got = move(z, injection)
        out = r.trm.net(z, injection)
        torch.manual_seed(3)
        want = out + 0.3 * math.exp(3 * math.tanh(-1 / 3)) * torch.randn(out.shape)
    assert torch.equal(got[0], z[0])  # the original keeps its state
    assert torch.allclose(got[1], want[1], atol=1e-6)
