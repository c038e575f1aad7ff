"""Gibbs against exact answers: a small Bayesian network with noisy evidence (weighted and
folded forms) enumerated exactly, and a correlated bivariate Gaussian."""

from __future__ import annotations

import itertools
import math

import pytest
import torch
from torch.distributions import Bernoulli, Categorical, Normal

import rimppl as rim

# A Bayesian network over binary features X1 -> X2, (X1, X2) -> X3 and a target Y | X2, X3;
# each feature is observed through a channel that flips it with probability EPS.
EPS = 0.2
P_X1 = 0.3
P_X2 = torch.tensor([0.2, 0.8])  # P(X2 = 1 | X1)
P_X3 = torch.tensor([[0.1, 0.6], [0.5, 0.9]])  # P(X3 = 1 | X1, X2)
P_Y = torch.tensor([[0.05, 0.5], [0.6, 0.95]])  # P(Y = 1 | X2, X3)
STATES = torch.tensor(list(itertools.product([0, 1], repeat=3)), dtype=torch.long)  # (8, 3)


def log_joint_x(x: torch.Tensor) -> torch.Tensor:
    """log P(x1, x2, x3) for integer states (..., 3)."""
    x1, x2, x3 = x.unbind(-1)
    lp = torch.where(x1 == 1, math.log(P_X1), math.log(1 - P_X1))
    p2 = P_X2[x1]
    lp = lp + torch.where(x2 == 1, p2.log(), (1 - p2).log())
    p3 = P_X3[x1, x2]
    return lp + torch.where(x3 == 1, p3.log(), (1 - p3).log())


def emission(x: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
    """log P(e | x), (...,): independent flips with probability EPS."""
    same = (x == e).to(torch.float32)
    return (same * math.log(1 - EPS) + (1 - same) * math.log(EPS)).sum(-1)


def exact_posterior_y(e: torch.Tensor) -> torch.Tensor:
    """P(Y = 1 | e) by enumerating the 8 states, for evidence rows e (B, 3)."""
    lw = log_joint_x(STATES)[None] + emission(STATES[None], e[:, None])  # (B, 8)
    post = torch.softmax(lw, -1)
    return (post * P_Y[STATES[:, 1], STATES[:, 2]][None]).sum(-1)


def conditional(x: torch.Tensor, i: int) -> Categorical:
    """Exact full conditional P(x_i | x_-i) of the network, by enumerating x_i."""
    both = x[:, None, :].repeat(1, 2, 1)
    both[:, 0, i], both[:, 1, i] = 0, 1
    return Categorical(logits=log_joint_x(both))


def folded_conditional(x: torch.Tensor, i: int, e: torch.Tensor) -> Categorical:
    values = torch.tensor([0, 1])
    table = torch.where(values[None] == e[:, i : i + 1], math.log(1 - EPS), math.log(EPS))
    return rim.fold(conditional(x, i), table)


@rim.program
def sweep(x, e):
    for i in range(3):
        x = x.clone()
        x[:, i] = rim.solve("x", x, i, e)
    x = rim.reweight("e", x, x, e)
    rim.generate("y", x)
    return x


def predictive(x):
    return Bernoulli(probs=P_Y[x[:, 1], x[:, 2]])  # its mean is P(Y = 1 | x)


WEIGHTED = rim.Machine(
    sweep,
    solve=lambda x, i, e: conditional(x, i),
    reweight=lambda c, p, e: rim.Weighted(c, emission(c, e)),
    generate=predictive,
)
FOLDED = rim.Machine(sweep, solve=folded_conditional, generate=predictive)
EVIDENCE = torch.tensor([[1, 0, 1], [0, 0, 0], [1, 1, 1], [0, 1, 0]])


@pytest.mark.parametrize("machine", [WEIGHTED, FOLDED], ids=["weighted", "folded"])
def test_bayesian_network_posterior_matches_enumeration(machine):
    exact = exact_posterior_y(EVIDENCE)
    res = machine.run(rim.Gibbs(chains=2000, burn_in=5, samples=10), EVIDENCE.clone(), EVIDENCE)
    est = res.estimate()
    assert res.samples["y"].shape == (10, 4, 2000)
    assert torch.allclose(est, exact, atol=0.015), (est, exact)
    if machine is FOLDED:
        assert torch.equal(res.log_weights, torch.zeros_like(res.log_weights))
        assert torch.allclose(res.ess, torch.full((4,), 20000.0))
    else:
        assert (res.ess < 20000).all() and (res.ess > 1000).all()


def test_estimate_converges_as_the_chains_grow():
    exact = exact_posterior_y(EVIDENCE)
    errs = []
    for chains in (50, 5000):
        res = WEIGHTED.run(
            rim.Gibbs(chains=chains, burn_in=3, samples=8), EVIDENCE.clone(), EVIDENCE
        )
        errs.append((res.estimate() - exact).abs().max().item())
    assert errs[1] < errs[0] and errs[1] < 0.01


RHO, MU, SD = 0.8, torch.tensor([1.0, -2.0]), torch.tensor([1.0, 3.0])


@rim.program
def gaussian_sweep(x):
    for i in range(2):
        x = x.clone()
        x[:, i] = rim.solve("x", x, i)
    rim.generate("x", x)
    return x


def gaussian_conditional(x, i):
    j = 1 - i
    loc = MU[i] + RHO * SD[i] / SD[j] * (x[:, j] - MU[j])
    return Normal(loc, SD[i] * math.sqrt(1 - RHO**2))


def test_bivariate_gaussian_moments():
    m = rim.Machine(gaussian_sweep, solve=gaussian_conditional, generate=lambda x: x)
    res = m.run(rim.Gibbs(chains=4000, burn_in=20, samples=25, thin=2), torch.zeros(1, 2))
    s = res.samples["x"].reshape(-1, 2)  # (S * C, 2)
    assert torch.allclose(s.mean(0), MU, atol=0.05)
    assert torch.allclose(s.std(0), SD, rtol=0.03)
    corr = torch.corrcoef(s.T)[0, 1]
    assert abs(corr - RHO) < 0.02


def test_thinning_and_burn_in_count_sweeps():
    calls = []

    @rim.program
    def counting(x):
        calls.append(1)
        rim.generate("n", x + len(calls))
        return x

    m = rim.Machine(counting, generate=lambda v: v)
    res = m.run(rim.Gibbs(chains=2, burn_in=3, samples=4, thin=2), torch.zeros(1))
    assert len(calls) == 3 + 4 * 2
    # kept sweeps are numbers 5, 7, 9, 11 (1-based): the last of each thinning block
    assert res.samples["n"][:, 0, 0].tolist() == [5.0, 7.0, 9.0, 11.0]


def test_gibbs_errors_name_the_problem():
    with pytest.raises(rim.RimError, match="chains"):
        rim.Gibbs(chains=0)
    with pytest.raises(rim.RimError, match="thin"):
        rim.Gibbs(thin=0)

    @rim.program
    def shrinks(x):
        return x[:, :1]

    with pytest.raises(rim.SiteShapeError, match="one sweep"):
        rim.Machine(shrinks).run(rim.Gibbs(chains=2), torch.zeros(3, 2))
    bad = rim.Machine(
        sweep,
        solve=lambda x, i, e: conditional(x, i),
        reweight=lambda c, p, e: rim.Weighted(c, torch.zeros(1)),
        generate=predictive,
    )
    with pytest.raises(rim.SiteShapeError, match="one log-weight per chain row"):
        bad.run(rim.Gibbs(chains=2), EVIDENCE.clone(), EVIDENCE)
    res = WEIGHTED.run(rim.Gibbs(chains=2, burn_in=0, samples=1), EVIDENCE.clone(), EVIDENCE)
    with pytest.raises(rim.RimError, match="no generate site 'z'"):
        res.estimate("z")


def test_estimate_without_a_default_site_names_the_problem_and_the_fix():
    """No generate site: say so and how to add one, not "pass name=, one of []"; several:
    name them and the argument (fn=) that picks one."""

    @rim.program
    def no_generate(x):
        return rim.solve("x", x)

    machine = rim.Machine(no_generate, solve=lambda x: Normal(torch.zeros_like(x), 1.0))
    res = machine.run(rim.Gibbs(chains=2, burn_in=0, samples=1), torch.zeros(3))
    for call in (res.estimate, lambda: res.estimate("x")):
        with pytest.raises(rim.RimError) as err:
            call()
        msg = str(err.value)
        assert "has no generate sites" in msg and "rim.generate(" in msg, msg
        assert "[]" not in msg and "name=" not in msg, msg

    @rim.program
    def two_sites(x):
        x = rim.solve("x", x)
        rim.generate("a", x)
        rim.generate("b", x)
        return x

    machine = rim.Machine(
        two_sites,
        solve=lambda x: Normal(torch.zeros_like(x), 1.0),
        generate={"a": lambda x: x, "b": lambda x: 2 * x},
    )
    res = machine.run(rim.Gibbs(chains=2, burn_in=0, samples=1), torch.zeros(3))
    with pytest.raises(rim.RimError, match=r"generate sites \['a', 'b'\].*pass fn='a'"):
        res.estimate()
    assert torch.equal(res.estimate("b"), res.estimate(lambda s: s["b"]))
