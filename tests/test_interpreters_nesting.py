"""A Machine run inside another Machine's handler is the inner interpreter's alone: its
handlers run once per site, its weights stay out of the outer log-evidence, and its sites are
numbered from 0 in every inner run."""

from __future__ import annotations

import math
from collections import Counter

import pytest
import torch
from oracles import kalman_1d
from pyro import poutine
from pyro.poutine.runtime import _PYRO_STACK
from torch.distributions import Normal

import rimppl as rim

A, Q, R = 0.9, 0.5, 1.0
CALLS: Counter = Counter()


@rim.program
def observe_once(x, y):
    return rim.reweight("o", rim.solve("m", x), x, y)


def inner_obs(c, p, y):
    CALLS["inner reweight"] += 1
    return rim.Weighted(c, Normal(c, math.sqrt(R)).log_prob(y))


def inner_mean(x):
    CALLS["inner solve"] += 1
    return x * 1.0  # deterministic: every inner particle is the same


# The inner machine's log Z is exactly log N(y; x, R): its particles are all identical.
INNER = rim.Machine(observe_once, solve=inner_mean, reweight=inner_obs)


@rim.program
def lgssm(x0, ys):
    x = rim.solve("init", x0)
    for t in range(ys.shape[1]):
        x = rim.reweight("x", rim.solve("x", x), x, ys[:, t])
    return x


def outer_obs(inner_interpreter):
    def weigh(c, p, y):
        CALLS["outer reweight"] += 1
        inner = INNER.run(inner_interpreter, c, y)
        lw = inner.log_evidence if isinstance(inner_interpreter, rim.SMC) else None
        if lw is None:  # Unroll: the inner reweight only passes the value on
            lw = Normal(inner, math.sqrt(R)).log_prob(y)
        return rim.Weighted(c, lw)

    return weigh


def outer_machine(inner_interpreter):
    def propose(x):
        CALLS["outer solve"] += 1
        # The proposal mean comes from an inner Unroll run (a nested machine as a handler).
        mean = rim.Machine(observe_once, solve=lambda v: A * v)(x, x)
        return Normal(mean, math.sqrt(Q))

    return rim.Machine(
        lgssm,
        solve={"init": lambda x0: Normal(x0, 1.0), "x": propose},
        reweight=outer_obs(inner_interpreter),
    )


@pytest.mark.parametrize("inner", [rim.SMC(particles=3), rim.Unroll()], ids=["smc", "unroll"])
def test_outer_smc_with_inner_machines_matches_kalman(inner):
    CALLS.clear()
    problems, reps, steps = 2, 16, 10
    ys = torch.randn(problems, steps, generator=torch.Generator().manual_seed(2))
    log_z, _, _ = kalman_1d(ys, A, Q, R, 0.0, 1.0)
    res = outer_machine(inner).run(
        rim.SMC(particles=500), torch.zeros(problems * reps), ys.repeat_interleave(reps, 0)
    )
    # Each handler ran once per site: the outer interpreter did not re-run inner sites.
    assert CALLS == {
        "outer solve": steps,
        "outer reweight": steps,
        "inner solve": steps,
        "inner reweight": steps,
    }
    assert res.ess.shape == (steps, problems * reps)  # inner weights are not outer steps
    est = res.log_evidence.double().view(problems, reps)
    se = est.std(1) / math.sqrt(reps)
    assert ((est.mean(1) - log_z).abs() < 4 * se + est.var(1) / 2 + 1e-3).all()


def test_inner_runs_number_their_sites_from_zero_and_outer_traces_skip_them():
    seen = []

    def weigh(c, p, y):
        with rim.trace() as tr:  # a trace entered by the handler sees the inner run
            INNER.run(rim.SMC(particles=2), c, y)
        seen.append([s.address for s in tr.sites])
        return c

    m = rim.Machine(lgssm, solve=lambda x: Normal(x, 1.0), reweight=weigh)
    with rim.trace() as outer:
        m.run(rim.SMC(particles=4), torch.zeros(2), torch.zeros(2, 3))
    assert seen == [["solve:m#0", "reweight:o#0"]] * 3
    assert [s.address for s in outer.sites] == [
        "solve:init#0",
        "solve:x#0",
        "reweight:x#0",
        "solve:x#1",
        "reweight:x#1",
        "solve:x#2",
        "reweight:x#2",
    ]
    assert _PYRO_STACK == []


def test_outer_pyro_handlers_do_not_reach_inner_sites():
    """poutine.scale inside the outer program scales the outer weights only."""

    @rim.program
    def scaled(x, y):
        with poutine.scale(scale=0.5):
            return rim.reweight("x", rim.solve("x", x), x, y)

    def weigh(c, p, y):
        inner = INNER.run(rim.SMC(particles=2), c, y)
        return rim.Weighted(c, inner.log_evidence)

    m = rim.Machine(scaled, solve=lambda x: x + 1, reweight=weigh)
    x, y = torch.zeros(3), torch.tensor([0.0, 1.0, 2.0])
    res = m.run(rim.SMC(particles=4), x, y)
    assert torch.allclose(res.log_evidence, 0.5 * Normal(x + 1, math.sqrt(R)).log_prob(y))


def test_an_error_in_an_inner_run_restores_the_outer_run():
    def weigh(c, p, y):
        try:
            rim.Machine(observe_once, solve=lambda v: 1 / 0).run(rim.SMC(particles=2), c, y)
        except ZeroDivisionError:
            pass
        return rim.Weighted(c, Normal(c, 1.0).log_prob(y))

    m = rim.Machine(lgssm, solve=lambda x: x + 1, reweight=weigh)
    with rim.trace() as tr:
        res = m.run(rim.SMC(particles=4), torch.zeros(2), torch.zeros(2, 3))
    assert len(tr.sites) == 7 and res.ess.shape == (3, 2)
    assert _PYRO_STACK == []


@rim.program
def weighted_sweep(x, y):
    x = rim.reweight("w", rim.solve("x", x), x, y)
    rim.generate("x", x)
    return x


def test_outer_gibbs_weighed_by_inner_smc_runs_recovers_the_conjugate_posterior():
    """Prior N(0, 1), likelihood N(y; x, 1) as an inner SMC's log Z: posterior mean y / 2 and
    evidence N(y; 0, 2), with one inner run per sweep and the outer sites alone traced."""
    CALLS.clear()

    def weigh(c, p, y):
        CALLS["inner run"] += 1
        return rim.Weighted(c, INNER.run(rim.SMC(particles=3), c, y).log_evidence)

    m = rim.Machine(
        weighted_sweep,
        solve=lambda x: Normal(torch.zeros_like(x), 1.0),
        reweight=weigh,
        generate=lambda x: x,
    )
    y = torch.tensor([0.0, 1.0, 2.0])
    torch.manual_seed(0)
    with rim.trace() as tr:
        res = m.run(rim.Gibbs(chains=4000, burn_in=1, samples=3), torch.zeros(3), y)
    assert CALLS["inner run"] == 4 and len(tr.sites) == 4 * 3  # 4 sweeps of 3 outer sites
    assert {s.address for s in tr.sites} == {"solve:x#0", "reweight:w#0", "generate:x#0"}
    lw = res.log_weights.permute(1, 0, 2).reshape(3, -1)  # (B, S*C)
    xs = res.samples["x"].permute(1, 0, 2).reshape(3, -1)
    mean = (lw.softmax(-1) * xs).sum(-1)
    assert torch.allclose(mean, y / 2, atol=0.05)
    assert torch.allclose(res.log_evidence, Normal(0.0, math.sqrt(2.0)).log_prob(y), atol=0.05)
    assert _PYRO_STACK == []


def test_an_inner_gibbs_run_in_an_smc_proposal_leaves_the_outer_evidence_exact():
    """The inner chains draw from the same global generator; the outer SMC stays unbiased."""
    inner = rim.Machine(
        weighted_sweep,
        solve=lambda x: Normal(torch.zeros_like(x), 1.0),
        reweight=lambda c, p, y: rim.Weighted(c, Normal(c, 1.0).log_prob(y)),
        generate=lambda x: x,
    )

    def propose(x):
        res = inner.run(rim.Gibbs(chains=4, burn_in=0, samples=2), x, x)
        assert res.samples["x"].shape == (2, x.shape[0], 4)
        return Normal(A * x, math.sqrt(Q))

    m = rim.Machine(
        lgssm,
        solve={"init": lambda x0: Normal(x0, 1.0), "x": propose},
        reweight=lambda c, p, y: rim.Weighted(c, Normal(c, math.sqrt(R)).log_prob(y)),
    )
    problems, reps, steps = 2, 32, 6
    ys = torch.randn(problems, steps, generator=torch.Generator().manual_seed(2))
    log_z, _, _ = kalman_1d(ys, A, Q, R, 0.0, 1.0)
    torch.manual_seed(1)
    with rim.trace() as tr:
        res = m.run(
            rim.SMC(particles=300), torch.zeros(problems * reps), ys.repeat_interleave(reps, 0)
        )
    assert len(tr.sites) == 1 + 2 * steps  # the inner sweeps' sites are not outer sites
    est = res.log_evidence.double().view(problems, reps)
    se = est.std(1) / math.sqrt(reps)
    assert ((est.mean(1) - log_z).abs() < 4 * se + est.var(1) / 2 + 1e-3).all()
    assert _PYRO_STACK == []
