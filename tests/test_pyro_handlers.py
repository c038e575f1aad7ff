"""rimppl sites compose with Pyro's own handlers (block, scale, mask) and pyro.sample sites."""

from __future__ import annotations

import math

import pyro
import pyro.distributions as pdist
import pytest
import torch
from pyro import poutine
from torch.distributions import Normal

import rimppl as rim


def obs_weight(c, p, o):
    return rim.Weighted(c, Normal(c, 1.0).log_prob(o))


@rim.program
def one_step(x, o):
    return rim.reweight("x", rim.solve("x", x), x, o)


# A deterministic proposal: every particle is identical, so log Z is the log-weight itself.
DET = rim.Machine(one_step, solve=lambda x: x + 1, reweight=obs_weight)
X, O = torch.zeros(3), torch.tensor([0.0, 1.0, 2.0])
LW = Normal(X + 1, 1.0).log_prob(O)


def test_scale_inside_the_program_scales_log_weights():
    @rim.program
    def scaled(x, o):
        with poutine.scale(scale=0.5):
            return one_step(x, o)

    m = rim.Machine(scaled, solve=lambda x: x + 1, reweight=obs_weight)
    res = m.run(rim.SMC(particles=8), X, O)
    assert torch.allclose(res.log_evidence, 0.5 * LW)


def test_scale_outside_the_machine_applies_too_and_scales_commute():
    with poutine.scale(scale=0.5):
        outer = DET.run(rim.SMC(particles=8), X, O).log_evidence
    with poutine.scale(scale=2.0), poutine.scale(scale=0.25):
        nested = DET.run(rim.SMC(particles=8), X, O).log_evidence
    with poutine.scale(scale=0.25), poutine.scale(scale=2.0):
        swapped = DET.run(rim.SMC(particles=8), X, O).log_evidence
    assert torch.allclose(outer, 0.5 * LW)
    assert torch.allclose(nested, 0.5 * LW) and torch.allclose(swapped, nested)


def test_mask_zeroes_log_weights_of_masked_rows():
    @rim.program
    def masked(x, o):
        with poutine.mask(mask=torch.tensor([True, False, True]).repeat_interleave(8)):
            return one_step(x, o)

    m = rim.Machine(masked, solve=lambda x: x + 1, reweight=obs_weight)
    res = m.run(rim.SMC(particles=8), X, O)
    assert torch.allclose(res.log_evidence, LW * torch.tensor([1.0, 0.0, 1.0]))


def test_block_hides_reweight_sites_from_the_interpreter_and_the_trace():
    @rim.program
    def blocked(x, o):
        with poutine.block(hide_types=["reweight"]):
            return one_step(x, o)

    m = rim.Machine(blocked, solve=lambda x: x + 1, reweight=obs_weight)
    with rim.trace() as tr:
        res = m.run(rim.SMC(particles=8), X, O)
    assert torch.equal(res.log_evidence, torch.zeros(3)) and res.ess.shape[0] == 0
    assert [s.address for s in tr.sites] == ["solve:x#0"]
    assert torch.equal(res.values, (X + 1)[:, None].expand(3, 8))  # handler still applied


def test_block_is_idempotent_and_a_blocked_distribution_gives_its_mean():
    m = rim.Machine(one_step, solve=lambda x: Normal(x + 1, 5.0), reweight=obs_weight)

    def run(depth):
        with rim.trace() as tr:
            if depth == 1:
                with poutine.block():
                    out = m.run(rim.SMC(particles=4), X, O)
            else:
                with poutine.block(), poutine.block():
                    out = m.run(rim.SMC(particles=4), X, O)
        return out, tr

    (a, ta), (b, tb) = run(1), run(2)
    assert ta.sites == [] and tb.sites == []
    # SMC sits inside the block, so it still interprets: block only hides from outer handlers.
    assert a.values.shape == b.values.shape == (3, 4)

    @rim.program
    def hidden(x, o):
        with poutine.block(hide_types=["solve"]):
            return one_step(x, o)

    h = rim.Machine(hidden, solve=lambda x: Normal(x + 1, 5.0), reweight=obs_weight)
    res = h.run(rim.SMC(particles=4), X, O)
    assert torch.equal(res.values, (X + 1)[:, None].expand(3, 4))  # the mean, not a sample


def test_pyro_sample_sites_inside_a_program():
    @rim.program
    def noisy(x, o):
        x = rim.solve("x", x)
        eps = pyro.sample("eps", pdist.Normal(torch.zeros_like(x), 1.0))
        pyro.sample("o", pdist.Normal(x + eps, math.sqrt(2.0)), obs=o)
        return x + eps

    m = rim.Machine(noisy, solve=lambda x: x + 1)
    res = m.run(rim.SMC(particles=4000), X, O)
    # o | x ~ N(x + eps, 2) with eps ~ N(0, 1): log Z = log N(o; 1, 3) for the stated model
    # up to Monte Carlo error; the latent eps is sampled per particle.
    exact = Normal(X + 1, math.sqrt(3.0)).log_prob(O)
    assert torch.allclose(res.log_evidence, exact, atol=0.05)
    assert res.values.std(1).min() > 0.5
    tr = poutine.trace(lambda: m(X, O)).get_trace()
    assert set(tr.nodes) >= {"eps", "o"}  # Pyro's own trace sees the sample sites


def test_pyro_sample_under_gibbs_weights_observed_sites():
    @rim.program
    def sweep(x, o):
        x = rim.solve("x", x)
        pyro.sample("o", pdist.Normal(x, 1.0), obs=o)
        rim.generate("x", x)
        return x

    m = rim.Machine(sweep, solve=lambda x: Normal(torch.zeros_like(x), 1.0), generate=lambda x: x)
    gibbs = rim.Gibbs(chains=4000, burn_in=0, samples=5)
    res = m.run(gibbs, torch.zeros(2), torch.tensor([1.0, -2.0]))
    # prior N(0,1), likelihood N(o; x, 1): the posterior mean is o / 2.
    assert torch.allclose(res.estimate(), torch.tensor([0.5, -1.0]), atol=0.05)


@pytest.mark.parametrize("interp", [rim.Unroll(), rim.SMC(particles=2)])
def test_stock_pyro_trace_ignores_rim_sites_but_rim_trace_sees_them(interp):
    with rim.trace() as tr:
        pt = poutine.trace(lambda: DET.run(interp, X, O)).get_trace()
    assert len(pt.nodes) == 2  # only _INPUT and _RETURN: custom types are invisible to it
    assert [s.type for s in tr.sites] == ["solve", "reweight"]
