"""What SMC and Gibbs share: one result protocol, one weighing of sites (mask, scale, shapes),
registries with typed options, and the lean Gaussian proposal every interpreter understands."""

from __future__ import annotations

import math

import pyro
import pyro.distributions as pdist
import pytest
import torch
from pyro import poutine
from torch.distributions import Normal

import rimppl as rim
from rimppl.interpreters import INTERPRETERS
from rimppl.interpreters.resampling import RESAMPLERS
from rimppl.registry import Registry, UnknownNameError


@rim.program
def observe(x, o):
    x = rim.solve("x", x)
    rim.generate("x", x)
    return rim.reweight("o", x, x, o)


OBSERVE = rim.Machine(
    observe,
    solve=lambda x: Normal(torch.zeros_like(x), 1.0),
    generate=lambda x: x,
    reweight=lambda c, p, o: rim.Weighted(c, Normal(c, 1.0).log_prob(o)),
)
O = torch.tensor([1.0, -1.0])


def results():
    smc = OBSERVE.run(rim.SMC(particles=4000), torch.zeros(2), O)
    gibbs = OBSERVE.run(rim.Gibbs(chains=1000, burn_in=0, samples=4), torch.zeros(2), O)
    return smc, gibbs


def test_smc_and_gibbs_results_answer_the_same_calls():
    smc, gibbs = results()
    for res in (smc, gibbs):
        assert isinstance(res, rim.WeightedResult)
        assert res.failed.shape == (2,) and res.failed.dtype == torch.bool
        assert res.ess.shape[-1] == 2
        # E[x | o] = o / 2 and E[x^2 | o] = 1/2 + o^2/4, through estimate() and estimate(fn)
        assert torch.allclose(res.estimate(), O / 2, atol=0.06)
    assert torch.allclose(smc.estimate(lambda v: v**2), 0.5 + O**2 / 4, atol=0.08)
    assert torch.allclose(gibbs.estimate(lambda s: s["x"] ** 2), 0.5 + O**2 / 4, atol=0.08)
    assert torch.equal(gibbs.estimate("x"), gibbs.estimate())  # by site name, as before
    with pytest.raises(rim.SiteShapeError, match="samples, batch"):
        gibbs.estimate(lambda s: s["x"][0])


def test_estimates_of_integer_values_are_weighted_means():
    @rim.program
    def coin(x):
        x = rim.solve("x", x)
        return rim.reweight("c", x, x)

    m = rim.Machine(
        coin,
        solve=lambda x: torch.distributions.Bernoulli(torch.full_like(x, 0.5)),
        reweight=lambda c, p: rim.Weighted(c.long(), torch.where(c > 0, 0.0, -math.log(3.0))),
    )
    res = m.run(rim.SMC(particles=20000, resample="never"), torch.zeros(1))
    assert res.values.dtype == torch.long
    assert abs(res.estimate().item() - 0.75) < 0.02  # P(1) = 1 / (1 + 1/3)


@pytest.mark.parametrize(
    "interp", [rim.SMC(particles=6), rim.Gibbs(chains=6, burn_in=0, samples=1)]
)
def test_mask_and_scale_are_applied_the_same_way(interp):
    """One implementation: a masked row adds 0 whatever its value (NaN and -inf included),
    scale multiplies, the same for reweight sites and observed pyro.sample sites."""

    @rim.program
    def weighted(x, o, bad):
        x = rim.solve("x", x)
        rim.generate("x", x)
        with poutine.mask(mask=~bad), poutine.scale(scale=0.5):
            rim.reweight("o", x, x, o, bad)
            pyro.sample("obs", pdist.Normal(x, 1.0), obs=o)
        return x

    def weigh(c, p, o, bad):
        return rim.Weighted(c, torch.where(bad, math.nan, Normal(c, 1.0).log_prob(o)))

    m = rim.Machine(weighted, solve=lambda x: x + 1, generate=lambda x: x, reweight=weigh)
    bad = torch.tensor([False, True, False])
    o = torch.tensor([0.0, 1.0, 3.0])
    res = m.run(interp, torch.zeros(3), o, bad)
    exact = torch.where(bad, 0.0, Normal(1.0, 1.0).log_prob(o))  # 2 sites x scale 0.5
    assert not res.failed.any()
    if isinstance(interp, rim.SMC):
        assert torch.allclose(res.log_evidence, exact)
    else:
        assert torch.allclose(res.log_weights[0], exact[:, None].expand(3, 6))


def test_a_mask_that_does_not_fit_the_rows_is_refused():
    @rim.program
    def masked(x, o):
        x = rim.solve("x", x)
        with poutine.mask(mask=torch.tensor([True, False])):
            return rim.reweight("o", x, x, o)

    m = rim.Machine(masked, solve=lambda x: x, reweight=OBSERVE._plain["reweight"])
    with pytest.raises(rim.SiteShapeError, match=r"poutine.mask of shape \(2,\)"):
        m.run(rim.SMC(particles=3), torch.zeros(3), torch.zeros(3))


def test_registries_list_names_and_refuse_unknown_ones():
    assert isinstance(INTERPRETERS, Registry) and isinstance(RESAMPLERS, Registry)
    assert INTERPRETERS.names() == ["gibbs", "smc", "unroll"]
    assert RESAMPLERS.names() == ["multinomial", "residual", "stratified", "systematic"]
    for bad in ("mcmc", 3):
        with pytest.raises(rim.UnknownInterpreterError, match=r"unknown interpreter") as err:
            rim.interpreter(bad)
        assert isinstance(err.value, UnknownNameError)  # the registry's error, too
    with pytest.raises(rim.UnknownInterpreterError, match="unknown resampling scheme 'bogus'"):
        rim.SMC(resampler="bogus")
    with pytest.raises(rim.UnknownInterpreterError, match="resampling scheme"):
        rim.Gibbs(resampler="bogus")
    assert rim.interpreter("GIBBS", chains=2).chains == 2


@pytest.mark.parametrize(
    "name, options, named",
    [
        ("smc", {"particles": "8"}, "particles"),
        ("smc", {"particles": 8.0}, "particles"),
        ("smc", {"particles": True}, "particles"),
        ("smc", {"ess_threshold": "0.5"}, "ess_threshold"),
        ("smc", {"ess_threshold": 1.5}, "ess_threshold"),
        ("smc", {"resample": 1}, "resample"),
        ("smc", {"record_ancestry": 1}, "record_ancestry"),
        ("smc", {"on_nan": "ignore"}, "on_nan"),
        ("smc", {"resampler": 2}, "resampler"),
        ("gibbs", {"chains": "4"}, "chains"),
        ("gibbs", {"burn_in": -1}, "burn_in"),
        ("gibbs", {"resample": "sometimes"}, "resample"),
        ("gibbs", {"grad": "yes"}, "grad"),
    ],
)
def test_options_of_the_wrong_type_name_the_option(name, options, named):
    with pytest.raises(rim.InterpreterOptionError, match=rf"\({named}=") as err:
        rim.interpreter(name, **options)
    assert isinstance(err.value, rim.UnknownInterpreterError)  # what the CLI catches
    assert rim.interpreter("smc", particles=torch.tensor(8).item()).particles == 8


def test_gaussian_is_understood_by_every_interpreter():
    @rim.program
    def step(x, o):
        x = rim.solve("x", x)
        g = rim.generate("g", x)
        return rim.reweight("o", x, x, o), g

    m = rim.Machine(
        step,
        solve=lambda x: rim.Gaussian(x + 1.0, 0.5),
        generate=lambda x: rim.Gaussian(2 * x, torch.ones_like(x)),
        reweight=lambda c, p, o: rim.Weighted(c, rim.Gaussian(c, 1.0).log_prob(o)),
    )
    x, o = torch.zeros(2), torch.tensor([0.0, 2.0])
    out, g = m(x, o)  # Unroll: the means
    assert torch.equal(out, x + 1) and torch.equal(g, 2 * (x + 1))
    res = m.run(rim.SMC(particles=20000, resample="never"), x, o)
    v, _ = res.values
    assert torch.allclose(v.mean(1), x + 1, atol=0.02) and torch.allclose(
        v.std(1), 0.5 * torch.ones(2), atol=0.02
    )
    # posterior of N(1, 0.25) prior and N(o; x, 1): mean (1/0.25 + o) / (1/0.25 + 1)
    assert torch.allclose(res.estimate(lambda vals: vals[0]), (4 + o) / 5, atol=0.02)

    @rim.program
    def sweep(x, o):
        x = rim.solve("x", torch.zeros_like(x))
        rim.generate("g", x)
        rim.reweight("o", x, x, o)
        return x

    gm = rim.Machine(
        sweep, solve=m._plain["solve"], generate=m._plain["generate"], reweight=m._plain["reweight"]
    )
    gibbs = gm.run(rim.Gibbs(chains=4000, burn_in=0, samples=4), x, o)
    assert torch.allclose(gibbs.estimate(), 2 * (4 + o) / 5, atol=0.05)  # g's mean is 2x


def test_gaussian_matches_normal():
    loc, scale = torch.randn(5), torch.rand(5) + 0.5
    g, n = rim.Gaussian(loc, scale), Normal(loc, scale)
    v = torch.randn(5)
    assert torch.allclose(g.log_prob(v), n.log_prob(v))
    assert torch.equal(g.mean, n.mean) and torch.allclose(g.variance, n.variance)
    torch.manual_seed(0)
    draws = rim.Gaussian(torch.zeros(200000), 2.0).sample()
    assert abs(draws.std().item() - 2.0) < 0.02 and abs(draws.mean().item()) < 0.02
    loc = torch.zeros(3, requires_grad=True)
    rim.Gaussian(loc, 1.0).rsample().sum().backward()
    assert torch.equal(loc.grad, torch.ones(3))  # reparameterised
    assert isinstance(g.to_distribution(), Normal) and "Gaussian(loc: tensor(5,)" in repr(g)


@pytest.mark.parametrize("scale", [-1.0, float("nan"), -1])
def test_a_number_scale_below_zero_or_nan_is_refused_when_the_gaussian_is_made(scale):
    # It failed at the first draw deep in an interpreter (torch: 'normal expects std >= 0.0'),
    # and a NaN scale drew NaNs without a word.
    with pytest.raises(ValueError, match=r"rim.Gaussian: scale must be a number >= 0, got"):
        rim.Gaussian(torch.zeros(3), scale)
    assert rim.Gaussian(torch.zeros(3), 0.0).sample().eq(0).all()  # 0: the mean, legal


def test_gaussian_proposals_under_smc_grad_reach_their_parameters():
    loc = torch.nn.Parameter(torch.tensor(0.5))

    @rim.program
    def one(x, o):
        return rim.reweight("x", rim.solve("x", x), x, o)

    m = rim.Machine(
        one,
        solve=lambda x: rim.Gaussian(x + loc, 1.0),
        reweight=lambda c, p, o: rim.Weighted(c, Normal(c, 1.0).log_prob(o)),
    )
    res = m.run(
        rim.SMC(particles=20000, grad=True, resample="never"), torch.zeros(1), torch.tensor([2.0])
    )
    res.log_evidence.sum().backward()
    assert abs(loc.grad.item() - 0.75) < 0.05  # d/dloc log N(2; loc, 2) = (2 - loc) / 2


def test_a_blocked_gaussian_site_gives_its_mean():
    @rim.program
    def hidden(x):
        with poutine.block(hide_types=["solve"]):
            return rim.solve("x", x)

    m = rim.Machine(hidden, solve=lambda x: rim.Gaussian(x + 3, 1.0))
    res = m.run(rim.SMC(particles=4), torch.zeros(2))
    assert torch.equal(res.values, torch.full((2, 4), 3.0))
    with rim.trace() as tr:
        m(torch.zeros(2))
    assert tr.sites == []


@pytest.mark.parametrize("kind", ["solve", "generate"])
@pytest.mark.parametrize("interp", ["smc", "gibbs"])
def test_a_weighted_value_from_a_solve_or_generate_handler_is_refused(kind, interp):
    """rim.Weighted is a reweight handler's answer; from a solve or generate handler its
    log-weight was dropped without a word (SMC kept every particle, log-evidence 0, with
    half of them weighted -inf). Both weighing interpreters now name the site."""

    @rim.program
    def step(x):
        return getattr(rim, kind)("x", x)

    dead = torch.tensor([0.0, -math.inf] * 4)
    m = rim.Machine(step, **{kind: lambda x: rim.Weighted(x + 1, dead)})
    interpreter = rim.SMC(particles=4) if interp == "smc" else rim.Gibbs(chains=4, burn_in=0)
    with pytest.raises(rim.UnsupportedSiteError, match=f"{kind} site 'x'.*rim.reweight"):
        m.run(interpreter, torch.zeros(2))
