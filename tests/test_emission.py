"""Emission models: the categorical channels' formulas, the numeric point-mass fold, and the
soundness of both TabRIM forms on a bivariate Gaussian with an analytic answer."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch.distributions import Categorical, Normal

from rimppl.models.tabular.emission import Emission, PointMassMixture
from rimppl.tabrim.data.table import Table
from rimppl.tabrim.machine import tabrim_predict

NAN = float("nan")


def cat_emission(variant: str, rate: float = 0.3, card=(2, 4)) -> Emission:
    return Emission(["categorical"] * len(card), list(card), rate, variant=variant)


@pytest.mark.parametrize(
    "variant, match, miss",
    [
        ("replace", 1 - 0.3 + 0.3 / 4, 0.3 / 4),
        ("symmetric", 1 - 0.3, 0.3 / 3),
        ("paper", 1 - 0.3, 0.3),
    ],
)
def test_categorical_channel_formulas(variant, match, miss):
    em = cat_emission(variant)
    e = torch.tensor([[0.0, 2.0]])
    table = em.table(e[:, 1], 1).exp()  # P(e_1 = 2 | x_1 = v), v = 0..3
    assert torch.allclose(table, torch.tensor([[miss, miss, match, miss]]))
    x = torch.tensor([[0.0, 2.0], [1.0, 3.0]])
    both = em.log_likelihood(x, e.expand(2, 2)).exp()
    first = em.table(e[:, 0], 0).exp()[0]
    assert torch.allclose(both, torch.stack([first[0] * match, first[1] * miss]))


def test_replace_is_the_normalised_symmetric_channel_with_eps_r_times_v_minus_1_over_v():
    r, v = 0.25, 4
    replace = cat_emission("replace", r, (v,))
    symmetric = cat_emission("symmetric", r * (v - 1) / v, (v,))
    e = torch.arange(v, dtype=torch.float32)
    assert torch.allclose(replace.table(e, 0), symmetric.table(e, 0), atol=1e-6)


@pytest.mark.parametrize("variant", ["replace", "symmetric"])
def test_normalised_channels_sum_to_one_over_e(variant):
    em = cat_emission(variant, 0.4, (5,))
    # column x = v of the table over all e: sum_e P(e | x = v) = 1
    table = em.table(torch.arange(5.0), 0).exp()  # (e, x)
    assert torch.allclose(table.sum(0), torch.ones(5), atol=1e-6)
    paper = cat_emission("paper", 0.4, (5,)).table(torch.arange(5.0), 0).exp()
    assert not torch.allclose(paper.sum(0), torch.ones(5))  # the paper's w is unnormalised


def test_missing_evidence_carries_no_information():
    em = Emission(["categorical", "numeric"], [3, 0], 0.2, width=[0, 5.0], bandwidth=[0, 0.1])
    x = torch.tensor([[0.0, 1.0], [2.0, -4.0]])
    e = torch.full((2, 2), NAN)
    assert torch.equal(em.log_likelihood(x, e), torch.zeros(2))
    assert torch.equal(em.table(e[:, 0], 0), torch.zeros(2, 3))
    fold = em.fold(Normal(torch.zeros(2), 1.0), e[:, 1], 1)
    assert torch.equal(fold.point_probability, torch.zeros(2))


def test_numeric_weighted_emission_is_the_kernel_mixture():
    r, w, h = 0.3, 10.0, 0.5
    em = Emission(["numeric"], [0], r, width=[w], bandwidth=[h])
    x, e = torch.tensor([[1.0]]), torch.tensor([[1.4]])
    expect = (1 - r) * Normal(1.0, h).log_prob(torch.tensor(1.4)).exp() + r / w
    assert torch.allclose(em.log_likelihood(x, e).exp(), expect.reshape(1))


def test_point_mass_mixture_probability_and_samples():
    r, w = 0.25, 8.0
    cond = Normal(torch.zeros(20000), 1.0)
    e = torch.full((20000,), 0.5)
    d = PointMassMixture(cond, e, r, w)
    dens = (1 - r) * math.exp(Normal(0.0, 1.0).log_prob(torch.tensor(0.5)))
    pi = dens / (dens + r / w)
    assert torch.allclose(d.point_probability, torch.full((20000,), pi))
    s = d.sample()
    assert abs((s == 0.5).float().mean().item() - pi) < 0.015
    assert torch.allclose(d.mean, torch.full((20000,), pi * 0.5), atol=1e-6)


def test_replaced_probability():
    em = cat_emission("replace", 0.3, (2, 4))
    x = torch.tensor([[0.0, 1.0]])
    e = torch.tensor([[0.0, 2.0]])
    p = em.replaced_probability(x, e)
    assert torch.allclose(p, torch.tensor([[0.15 / 0.85, 1.0]]))


def test_from_table_domain_and_bandwidth():
    t = Table(
        ("age", "c"),
        ("numeric", "categorical"),
        (None, ("a", "b")),
        np.array([[30.0, 0], [50, 1], [70, 0]]),
        np.array([0, 1, 0]),
        "y",
        ("n", "p"),
    )
    em = Emission.from_table(t, 0.2)
    assert em.width[0].item() == 41.0  # 30..70 in whole years: 41 grid values
    assert em.bandwidth[0].item() == pytest.approx(max(0.1 * np.std([30, 50, 70]), 1.0))


def test_bad_input_fails_early():
    with pytest.raises(ValueError, match="variant"):
        cat_emission("bogus")
    with pytest.raises(ValueError, match="rate"):
        cat_emission("replace", 0.0)
    with pytest.raises(ValueError, match="numeric features need width"):
        Emission(["numeric"], [0], 0.2)
    with pytest.raises(ValueError, match="must both be"):
        cat_emission("replace").log_likelihood(torch.zeros(2, 2), torch.zeros(2, 3))
    with pytest.raises(TypeError, match="Categorical conditional"):
        cat_emission("replace").fold(Normal(torch.zeros(1), 1.0), torch.zeros(1), 0)


# -- a bivariate Gaussian: exact full conditionals, P(Y=1 | x) = Phi(a x2 + b) ----------------
MU, SD, RHO, A, B = (1.0, -2.0), (1.0, 2.0), 0.7, 0.8, 0.3
RATE, WIDTH = 0.3, 8.0
BETA = RHO * SD[1] / SD[0]


def phi(z):
    return 0.5 * (1 + torch.erf(torch.as_tensor(z) / math.sqrt(2)))


class GaussianConditionals:
    kinds = ["numeric", "numeric"]
    cardinalities = [0, 0]
    n_classes = 2
    conditions_on_y = False

    def feature_conditional(self, x, i, y):
        j = 1 - i
        loc = MU[i] + RHO * SD[i] / SD[j] * (x[:, j] - MU[j])
        return Normal(loc, SD[i] * math.sqrt(1 - RHO**2))

    def target_probs(self, x):
        p = phi(A * x[:, 1] + B)
        return torch.stack([1 - p, p], -1)


def expected_probit(mean, var):
    """E[Phi(A x2 + B)] for x2 ~ N(mean, var)."""
    return phi((A * mean + B) / math.sqrt(1 + A**2 * var))


def exact_answer(e1: float, h: float = 0.0) -> float:
    """P(Y=1 | e1) under P(e | x) = (1-r) N(e; x, h^2) + r / W (h = 0: the point mass)."""
    s1 = math.sqrt(SD[0] ** 2 + h**2)
    kept = (1 - RATE) * math.exp(Normal(MU[0], s1).log_prob(torch.tensor(e1)))
    pi = kept / (kept + RATE / WIDTH)
    v = 1 / (1 / SD[0] ** 2 + (1 / h**2 if h > 0 else math.inf))  # posterior var of x1
    m = v * (MU[0] / SD[0] ** 2 + e1 / h**2) if h > 0 else e1
    s2sq = SD[1] ** 2 * (1 - RHO**2)
    near = expected_probit(MU[1] + BETA * (m - MU[0]), s2sq + BETA**2 * v)
    prior = expected_probit(MU[1], SD[1] ** 2)
    return float(pi * near + (1 - pi) * prior)


E1 = torch.tensor([MU[0], MU[0] + 2.0, MU[0] - 3.0])


def evidence():
    return torch.stack([E1, torch.full((3,), NAN)], -1)  # x2 unobserved


def test_folded_numeric_emission_matches_the_analytic_posterior():
    torch.manual_seed(0)
    em = Emission(["numeric"] * 2, [0, 0], RATE, width=[WIDTH] * 2, bandwidth=[1.0, 1.0])
    probs, res = tabrim_predict(
        GaussianConditionals(), em, evidence(), fill=torch.tensor(MU), chains=4000, burn_in=10
    )
    exact = torch.tensor([exact_answer(float(e)) for e in E1])
    assert torch.allclose(probs[:, 1], exact, atol=0.01), (probs[:, 1], exact)
    assert torch.equal(res.log_weights, torch.zeros_like(res.log_weights))


def test_weighted_numeric_emission_is_exact_for_its_kernel_and_near_the_point_mass():
    torch.manual_seed(1)
    h = 0.3
    em = Emission(["numeric"] * 2, [0, 0], RATE, width=[WIDTH] * 2, bandwidth=[h, h])
    probs, _ = tabrim_predict(
        GaussianConditionals(),
        em,
        evidence(),
        fill=torch.tensor(MU),
        form="weighted",
        chains=4000,
        burn_in=10,
    )
    kernel = torch.tensor([exact_answer(float(e), h) for e in E1])
    point = torch.tensor([exact_answer(float(e)) for e in E1])
    assert torch.allclose(probs[:, 1], kernel, atol=0.015), (probs[:, 1], kernel)
    assert torch.allclose(kernel, point, atol=0.03)  # the kernel's bias is small at h = 0.3


def test_categorical_fold_is_the_normalised_product():
    em = cat_emission("replace", 0.3, (4,))
    cond = Categorical(probs=torch.tensor([[0.1, 0.2, 0.3, 0.4]]))
    folded = em.fold(cond, torch.tensor([1.0]), 0)
    lik = torch.tensor([0.075, 0.775, 0.075, 0.075])
    expect = cond.probs[0] * lik / (cond.probs[0] * lik).sum()
    assert torch.allclose(folded.probs[0], expect, atol=1e-6)
