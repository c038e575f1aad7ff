"""Reweighters: exact EMA formulas, gates in (0, 1), the k-lookback transformer against a
manual computation, and their use as batched handlers under Unroll and SMC."""

from __future__ import annotations

import copy
import math

import pytest
import torch

import rimppl as rim
from rimppl.models.layers import lecun_normal_, rms_norm
from rimppl.models.reweighters import (
    EMAReweighter,
    GatedEMA,
    IdentityReweighter,
    LearnableEMA,
    LookbackTransformerReweighter,
)

B, L, D = 3, 5, 16


def states(n: int, seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return list(torch.randn(n, B, L, D, generator=g).unbind(0))


def test_identity_returns_the_candidate():
    c, p, older = states(3)
    assert IdentityReweighter()(c, p, older) is c


@pytest.mark.parametrize("alpha", [0.0, 0.4, 1.0])
def test_ema_is_exactly_the_formula(alpha):
    c, p = states(2)
    assert torch.equal(EMAReweighter(alpha)(c, p), alpha * c + (1 - alpha) * p)


def test_ema_rejects_alpha_outside_the_unit_interval():
    with pytest.raises(ValueError, match="alpha"):
        EMAReweighter(1.5)


def test_learnable_ema_formula_init_and_gradient():
    c, p = states(2)
    r = LearnableEMA(init_alpha=0.3)
    assert math.isclose(r.alpha.item(), 0.3, rel_tol=1e-6)
    assert [n for n, _ in r.named_parameters()] == ["logit"]
    out = r(c, p)
    a = torch.sigmoid(r.logit)
    assert torch.equal(out, a * c + (1 - a) * p)
    out.sum().backward()
    expected = ((c - p).sum() * a * (1 - a)).item()  # d out / d logit
    assert math.isclose(r.logit.grad.item(), expected, rel_tol=1e-4)
    assert math.isclose(LearnableEMA().alpha.item(), 0.5)


def test_gated_ema_gate_and_formula():
    torch.manual_seed(0)
    c, p = states(2)
    r = GatedEMA(D)
    alpha = r.alpha(c)
    assert alpha.shape == c.shape and ((alpha > 0) & (alpha < 1)).all()
    expected = torch.sigmoid(c @ r.gate.weight.T + r.gate.bias)
    torch.testing.assert_close(alpha, expected)
    assert torch.equal(r(c, p), alpha * c + (1 - alpha) * p)
    out = r(c, p)  # a convex combination: between candidate and previous, unit by unit
    assert ((out - torch.minimum(c, p) >= -1e-6) & (torch.maximum(c, p) - out >= -1e-6)).all()
    assert r.gate.weight.shape == (D, D) and torch.equal(r.gate.bias, torch.zeros(D))
    biased = GatedEMA(D, init_alpha=0.9).gate.bias
    torch.testing.assert_close(biased, torch.full((D,), math.log(9.0)))


def manual_lookback(r: LookbackTransformerReweighter, c, history):
    """T(h) = A' + MLP(Norm(A')), A' = c + Attn(Norm(h)) spelled out: per position, softmax
    over time tokens."""
    H, hd = r.heads, r.head_dim
    tokens = rms_norm(torch.stack([c, *history], dim=2))  # (B, L, T, D)
    T = tokens.shape[2]
    q = (tokens[:, :, 0] @ r.q_proj.weight.T).view(B, L, H, hd)
    k, v = (tokens @ r.kv_proj.weight.T).split(D, dim=-1)
    k, v = k.view(B, L, T, H, hd), v.view(B, L, T, H, hd)
    # RoPE on the keys by time index, via complex numbers (the query sits at time 0)
    freq = 1e4 ** (-torch.arange(0, hd, 2, dtype=torch.float64) / hd)
    angle = torch.arange(T, dtype=torch.float64)[:, None] * freq  # (T, hd/2)
    kz = torch.complex(k[..., : hd // 2].double(), k[..., hd // 2 :].double())
    kz = kz * torch.polar(torch.ones_like(angle), angle)[:, None]  # (T, 1, hd/2) broadcast
    k = torch.cat((kz.real, kz.imag), dim=-1).float()
    scores = torch.einsum("blhd,blthd->blht", q, k) / math.sqrt(hd)
    a = torch.einsum("blht,blthd->blhd", scores.softmax(-1), v).reshape(B, L, D)
    a = c + a @ r.o_proj.weight.T  # A'
    return a + r.mlp(rms_norm(a))


def trained_lookback(k: int, heads: int) -> LookbackTransformerReweighter:
    """A lookback block whose residual branches are not zero (as after training)."""
    r = LookbackTransformerReweighter(k=k, dim=D, heads=heads)
    with torch.no_grad():
        lecun_normal_(r.o_proj.weight)
        lecun_normal_(r.mlp.down_proj.weight)
    return r


@pytest.mark.parametrize("n_context", [0, 1, 2])
def test_lookback_matches_the_manual_transformer(n_context):
    torch.manual_seed(0)
    r = trained_lookback(k=3, heads=4)
    c, p, *older = states(2 + n_context)
    out = r(c, p, *older)
    assert out.shape == c.shape
    torch.testing.assert_close(out, manual_lookback(r, c, [p, *older]), rtol=1e-4, atol=1e-4)


def literal_lookback(r: LookbackTransformerReweighter, c, history):
    """The literal reading T = MLP(Norm(A')) + A', A' = Attn(h) alone (before issue 16), with
    ``r``'s weights and the LeCun init it then had on the branches' last layers."""
    r = copy.deepcopy(r)
    with torch.no_grad():
        lecun_normal_(r.o_proj.weight)
        lecun_normal_(r.mlp.down_proj.weight)
    h = torch.stack([c, *history], dim=-2)
    a = r.attend(h.reshape(-1, h.shape[-2], D)).view(c.shape)
    return r.mlp(rms_norm(a)) + a


@pytest.mark.parametrize("k, n_past", [(1, 1), (4, 4), (16, 6)], ids=["k1", "k4", "whole"])
def test_lookback_starts_as_the_identity_on_the_candidate(k, n_past):
    # issue 16: the literal A' (attention output alone) scrambled every update at init;
    # read as a residual block with zero-initialised branches, T starts as TRM's identity.
    # "whole": a window longer than the history, as RIMformer's lookback max(N, T).
    torch.manual_seed(0)
    r = LookbackTransformerReweighter(k=k, dim=D, heads=4)
    c, *past = [rms_norm(s) for s in states(1 + n_past)]  # unit-RMS, as the TRM net emits
    out = r(c, *past)
    assert out.shape == c.shape
    assert torch.equal(out, c)  # relative error 0 ...
    control = literal_lookback(r, c, past)  # ... where the literal reading loses c entirely:
    relative = ((control - c).norm() / c.norm()).item()  # uncorrelated with c: about sqrt(2)
    assert relative > 1.0, relative


def test_lookback_gradients_reach_the_candidate_and_every_weight():
    torch.manual_seed(0)
    r = LookbackTransformerReweighter(k=3, dim=D, heads=4)
    c, p, o1, target = states(4)
    c.requires_grad_(True)
    loss = (r(c, p, o1) - target).square().sum()
    loss.backward()
    torch.testing.assert_close(c.grad, 2 * (c - target).detach())  # d T / d candidate = I
    grads = {n: w.grad.abs().sum().item() for n, w in r.named_parameters()}
    # the branches' last layers learn first; through them, then, everything upstream
    assert grads["o_proj.weight"] > 0 and grads["mlp.down_proj.weight"] > 0, grads
    torch.optim.SGD(r.parameters(), lr=0.1).step()
    r.zero_grad()
    (r(c, p, o1) - target).square().sum().backward()
    grads = {n: w.grad.abs().sum().item() for n, w in r.named_parameters()}
    assert all(g > 0 for g in grads.values()), grads


def test_lookback_keeps_only_the_newest_k_values():
    torch.manual_seed(0)
    r = trained_lookback(k=2, heads=2)
    c, p, o1, o2, o3 = states(5)
    assert torch.equal(r(c, p, o1), r(c, p, o1, o2, o3))  # o2, o3 are beyond the window
    assert not torch.allclose(r(c, p), r(c, p, o1))


def test_lookback_is_sensitive_to_the_order_in_time():
    torch.manual_seed(0)
    r = trained_lookback(k=3, heads=4)
    c, p, o1, o2 = states(4)
    assert not torch.allclose(r(c, p, o1, o2), r(c, o1, p, o2), atol=1e-4)


def test_lookback_rows_are_independent_and_any_leading_shape_works():
    torch.manual_seed(0)
    r = trained_lookback(k=2, heads=2)
    c, p, o1 = states(3)
    torch.testing.assert_close(r(c, p, o1)[1:2], r(c[1:2], p[1:2], o1[1:2]))
    flat = r(c[:, 0], p[:, 0], o1[:, 0])  # (B, D) states
    torch.testing.assert_close(flat, r(c, p, o1)[:, 0])


def test_lookback_param_count_matches_a_transformer_block():
    # q, kv and o projections (4 D^2) plus a SwiGLU: RIMformer's 13.6M = TRM-Att 6.83M + 2 of these
    assert sum(p.numel() for p in LookbackTransformerReweighter(6, 512, 8).parameters()) == (
        4 * 512 * 512 + 3 * 512 * 1536
    )
    assert sum(p.numel() for p in GatedEMA(512).parameters()) == 512 * 512 + 512


def test_lookback_rejects_bad_shapes():
    with pytest.raises(ValueError, match="k >= 1"):
        LookbackTransformerReweighter(k=0, dim=D, heads=2)
    with pytest.raises(ValueError, match="divisible"):
        LookbackTransformerReweighter(k=1, dim=10, heads=4)


@rim.program
def rimformer_loop(x, z, *, steps=3):
    history = []
    for _ in range(steps):
        z_new = rim.reweight("z", rim.solve("z", z, x), z, *history)
        history = [z, *history]
        z = z_new
    return z


@pytest.mark.parametrize(
    "reweighter",
    [
        IdentityReweighter(),
        EMAReweighter(0.4),
        LearnableEMA(),
        GatedEMA(D),
        LookbackTransformerReweighter(k=2, dim=D, heads=2),
    ],
    ids=lambda r: type(r).__name__,
)
def test_reweighters_as_machine_handlers(reweighter):
    torch.manual_seed(0)
    f = lambda h, injection: torch.tanh(h + injection)  # noqa: E731
    m = rim.Machine(rimformer_loop, solve=f, reweight=reweighter)
    x, z = states(2)
    out = m(x, z)
    assert out.shape == (B, L, D)
    assert set(dict(m.named_parameters())) == {
        f"reweight_handler.{n}" for n, _ in reweighter.named_parameters()
    }
    res = m.run(rim.SMC(particles=4), x, z)  # rows repeated per particle: the same values
    torch.testing.assert_close(res.values, out[:, None].expand(B, 4, L, D), rtol=1e-5, atol=1e-5)
