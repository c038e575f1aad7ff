"""fold: the product of a conditional and an emission likelihood, against direct formulas."""

from __future__ import annotations

import pytest
import torch
from torch.distributions import Categorical, Normal, OneHotCategorical

import rimppl as rim


def test_categorical_fold_is_the_normalised_product():
    prior = torch.softmax(torch.randn(4, 5), -1)
    lik = torch.rand(4, 5)
    got = rim.fold(Categorical(probs=prior), lik.log()).probs
    expect = prior * lik / (prior * lik).sum(-1, keepdim=True)
    assert torch.allclose(got, expect, atol=1e-6)
    one_hot = rim.fold(OneHotCategorical(probs=prior), lik.log())
    assert isinstance(one_hot, OneHotCategorical)
    assert torch.allclose(one_hot.probs, expect, atol=1e-6)


def test_normal_fold_is_the_conjugate_posterior():
    prior, e, r = Normal(torch.tensor([1.0]), torch.tensor([2.0])), 3.0, 0.5
    post = rim.fold(prior, Normal(torch.tensor([e]), torch.tensor([r])))
    grid = torch.linspace(-10, 10, 200001)
    dens = (prior.log_prob(grid) + Normal(grid, r).log_prob(torch.tensor(e))).exp()
    mean = (grid * dens).sum() / dens.sum()
    var = ((grid - mean) ** 2 * dens).sum() / dens.sum()
    assert torch.allclose(post.loc, mean, atol=1e-4)
    assert torch.allclose(post.scale**2, var, atol=1e-4)


def test_fold_rejects_what_it_cannot_do():
    with pytest.raises(rim.SiteShapeError, match="3 values per row.*2 categories"):
        rim.fold(Categorical(logits=torch.zeros(1, 2)), torch.zeros(1, 3))
    with pytest.raises(rim.UnsupportedSiteError, match="no closed form"):
        rim.fold(Normal(0.0, 1.0), torch.zeros(1))
    with pytest.raises(rim.UnsupportedSiteError, match="log-likelihood table"):
        rim.fold(Categorical(logits=torch.zeros(1, 2)), Normal(0.0, 1.0))


def test_fold_takes_the_lean_gaussian_on_either_side():
    a = rim.fold(Normal(torch.tensor([1.0]), 2.0), rim.Gaussian(3.0, 1.0))
    b = rim.fold(rim.Gaussian(torch.tensor([1.0]), 2.0), Normal(3.0, 1.0))
    assert torch.allclose(a.loc, b.loc) and torch.allclose(a.scale, b.scale)
    assert torch.allclose(a.loc, torch.tensor([(1 / 4 + 3) / (1 / 4 + 1)]))


def test_fold_refuses_a_likelihood_that_broadcasts_rows_against_rows():
    """A (B, 1) evidence against (B,) conditionals used to fold to a (B, B) batch silently."""
    with pytest.raises(rim.SiteShapeError, match=r"\(4, 1\) does not fit .* \(4,\) .*"
                       r"broadcast to \(4, 4\)"):  # fmt: skip
        rim.fold(Categorical(logits=torch.zeros(4, 3)), torch.zeros(4, 1, 3))
    with pytest.raises(rim.SiteShapeError, match=r"broadcast to \(4, 4\)"):
        rim.fold(Normal(torch.zeros(4), 1.0), Normal(torch.zeros(4, 1), 1.0))
    with pytest.raises(rim.SiteShapeError, match=r"\(3,\) does not fit .* \(4,\);"):
        rim.fold(Normal(torch.zeros(4), 1.0), Normal(torch.zeros(3), 1.0))
    # broadcasting that keeps one evidence per conditional row is fine, both ways
    assert rim.fold(Categorical(logits=torch.zeros(4, 3)), torch.zeros(3)).batch_shape == (4,)
    shared = rim.fold(Categorical(probs=torch.tensor([0.5, 0.5])), torch.zeros(5, 2))
    assert shared.batch_shape == (5,)
    assert rim.fold(Normal(0.0, 1.0), Normal(torch.zeros(5), 1.0)).batch_shape == (5,)


def test_fold_refuses_impossible_evidence_and_invalid_tables():
    lik = torch.zeros(3, 2)
    lik[1] = float("-inf")  # row 1's evidence rules out both values
    with pytest.raises(rim.InvalidWeightError, match=r"impossible in 1 row\(s\) .*index \(1,\)"):
        rim.fold(Categorical(logits=torch.zeros(3, 2)), lik)
    prior = torch.tensor([[0.0, float("-inf")]]).expand(3, 2)  # the prior allows only value 0
    only_one = torch.tensor([[float("-inf"), 0.0]] * 3)
    with pytest.raises(rim.InvalidWeightError, match="impossible in 3 row"):
        rim.fold(Categorical(logits=prior), only_one)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(rim.InvalidWeightError, match="NaN or \\+inf"):
            rim.fold(Categorical(logits=torch.zeros(1, 2)), torch.tensor([[0.0, bad]]))
    partly = torch.tensor([[float("-inf"), 0.0]])  # one value ruled out: fine
    assert torch.allclose(rim.fold(Categorical(logits=torch.zeros(1, 2)), partly).probs,
                          torch.tensor([[0.0, 1.0]]))  # fmt: skip
