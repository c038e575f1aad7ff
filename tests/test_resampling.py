"""Resamplers: offspring counts match K * w; the float32 inverse-CDF edge case stays in range."""

from __future__ import annotations

import pytest
import torch

from rimppl.interpreters.resampling import RESAMPLERS, get_resampler, stratified, systematic

K = 50


def offspring(ancestors: torch.Tensor, k: int) -> torch.Tensor:
    return torch.nn.functional.one_hot(ancestors, k).sum(-2)  # (..., K)


def random_weights(rows: int, k: int) -> torch.Tensor:
    return torch.softmax(torch.randn(rows, k) * 2, -1)


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_mean_offspring_counts_match_k_times_weights(name):
    w = random_weights(1, K).expand(20000, K).contiguous()  # many independent draws
    counts = offspring(get_resampler(name)(w), K).double()  # (R, K)
    assert (counts.sum(-1) == K).all()
    expected = K * w[0].double()
    se = counts.std(0) / counts.shape[0] ** 0.5
    assert ((counts.mean(0) - expected).abs() <= 5 * se + 1e-9).all()


@pytest.mark.parametrize("name", ["systematic", "residual"])
def test_low_variance_schemes_give_floor_or_ceil_copies(name):
    w = random_weights(200, K)
    counts = offspring(get_resampler(name)(w), K)
    kw = K * w
    if name == "systematic":
        # Systematic resampling gives every particle floor(K w) or ceil(K w) copies.
        assert ((counts >= kw.floor() - 1e-4) & (counts <= kw.ceil() + 1e-4)).all()
    else:
        assert (counts >= kw.floor()).all()  # residual keeps the deterministic part


def test_resamplers_are_batched_per_row():
    w = torch.zeros(3, 4)
    w[0, 0], w[1, 3], w[2, 1] = 1.0, 1.0, 1.0
    for f in map(RESAMPLERS.get, RESAMPLERS):
        a = f(w)
        assert torch.equal(a, torch.tensor([[0] * 4, [3] * 4, [1] * 4]))


def test_float32_cumsum_just_below_one_cannot_give_index_k():
    k = 64
    gen = torch.Generator().manual_seed(1)
    for _ in range(100):  # softmax weights whose float32 cumulative sum ends short of 1
        w = torch.softmax(torch.randn(1, k, generator=gen) * 3, -1)
        if w.cumsum(-1)[0, -1] < 1.0:
            break
    assert w.dtype == torch.float32 and w.cumsum(-1)[0, -1] < 1.0  # the premise holds
    u_top = torch.nextafter(torch.tensor(1.0), torch.tensor(0.0)).reshape(1, 1)
    idx = systematic(w, u=u_top)
    assert idx.max() == k - 1 and idx.min() >= 0
    idx = stratified(w, u=u_top.expand(1, k))
    assert idx.max() == k - 1


def test_zero_weight_particles_are_never_chosen():
    w = torch.tensor([[0.0, 0.5, 0.0, 0.5]]).expand(500, 4).contiguous()
    for f in map(RESAMPLERS.get, RESAMPLERS):
        chosen = f(w)
        assert not ((chosen == 0) | (chosen == 2)).any()


def test_unknown_scheme_is_named():
    with pytest.raises(Exception, match="'bogus'.*multinomial"):
        get_resampler("bogus")


@pytest.mark.parametrize("scheme", [systematic, stratified])
def test_a_cdf_short_of_one_never_resurrects_a_weight_0_last_particle(scheme):
    """Softmax weights with the last particle impossible (log-weight -inf): their float32
    cumulative sum ends short of 1, and a uniform in that gap was clamped to K-1, the
    impossible particle (about K * 1e-7 of resamplings in practice). It takes the last particle
    of positive weight instead."""
    k = 64
    gen = torch.Generator().manual_seed(1)
    for _ in range(100):
        logits = torch.randn(1, k, generator=gen) * 3
        logits[0, -3:] = -float("inf")  # the last three particles are impossible
        w = torch.softmax(logits, -1)
        if w.cumsum(-1)[0, -1] < 1.0:
            break
    assert w.cumsum(-1)[0, -1] < 1.0 and (w[0, -3:] == 0).all()  # the premise holds
    u_top = torch.nextafter(torch.tensor(1.0), torch.tensor(0.0)).reshape(1, 1)
    idx = scheme(w, u=u_top if scheme is systematic else u_top.expand(1, k))
    assert idx.max() == k - 4  # the last possible particle
    assert (w.gather(1, idx) > 0).all()
