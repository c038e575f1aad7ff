"""Gibbs in the corners, against exact answers: sweeps that update their state in place, huge
or float64 log-weights, impossible and invalid problems, and resampling between sweeps (the
SMC-sampler form) on the Bayesian network of test_gibbs.py, by enumeration."""

from __future__ import annotations

import math

import pytest
import torch
from test_gibbs import EVIDENCE, WEIGHTED, conditional, emission, exact_posterior_y, predictive
from torch.distributions import Bernoulli, Normal

import rimppl as rim


# -- a sweep that updates its state in place --------------------------------------------------
@rim.program
def in_place(x, o):
    x[:] = rim.solve("x", x)  # "the chain state is the program's to update"
    rim.generate("x", x)  # the generate handler hands back the state tensor itself
    rim.reweight("o", x, x, o)
    return x


IN_PLACE = rim.Machine(
    in_place,
    solve=lambda x: Normal(torch.zeros_like(x), 1.0),
    generate=lambda x: x,
    reweight=lambda c, p, o: rim.Weighted(c, Normal(c, 1.0).log_prob(o)),
)


def test_kept_samples_are_copies_of_an_in_place_state():
    # prior N(0, 1), likelihood N(o; x, 1): E[x | o] = o / 2 exactly.
    o = torch.tensor([1.0, -2.0])
    res = IN_PLACE.run(rim.Gibbs(chains=4000, burn_in=1, samples=5), torch.zeros(2), o)
    kept = res.samples["x"]  # (5, 2, 4000)
    assert not torch.equal(kept[0], kept[-1])  # every kept sweep has its own values
    assert torch.equal(kept[-1], res.state)  # the last kept sweep is the final state
    assert torch.allclose(res.estimate(), o / 2, atol=0.04)


def test_kept_log_weights_do_not_follow_a_reused_buffer():
    buf = torch.zeros(3 * 500)

    def weigh(c, p, o):
        buf.copy_(Normal(c, 1.0).log_prob(o))  # a handler that reuses one buffer
        return rim.Weighted(c, buf)

    m = rim.Machine(
        in_place,
        solve=lambda x: Normal(torch.zeros_like(x), 1.0),
        generate=lambda x: x,
        reweight=weigh,
    )
    o = torch.tensor([1.0, 0.0, -1.0])
    res = m.run(rim.Gibbs(chains=500, burn_in=0, samples=4), torch.zeros(3), o)
    expect = Normal(res.samples["x"], 1.0).log_prob(o[None, :, None])
    assert torch.allclose(res.log_weights, expect, atol=1e-5)


# -- weights far from zero, and float64 -------------------------------------------------------
@rim.program
def shifted_sweep(x, e, shift):
    for i in range(3):
        x = x.clone()
        x[:, i] = rim.solve("x", x, i, e)
    x = rim.reweight("e", x, x, e)
    rim.reweight("shift", x, x, shift)
    rim.generate("y", x)
    return x


SHIFTED = rim.Machine(
    shifted_sweep,
    solve=lambda x, i, e: conditional(x, i),
    reweight={
        "e": lambda c, p, e: rim.Weighted(c, emission(c, e)),
        "shift": lambda c, p, s: rim.Weighted(c, s),
    },
    generate=predictive,
)


@pytest.mark.parametrize("resample", ["never", "adaptive"])
def test_a_constant_log_weight_changes_nothing(resample):
    gibbs = rim.Gibbs(chains=50, burn_in=2, samples=5, resample=resample)
    torch.manual_seed(3)
    base = SHIFTED.run(gibbs, EVIDENCE.clone(), EVIDENCE, torch.zeros(4))
    torch.manual_seed(3)
    big = SHIFTED.run(gibbs, EVIDENCE.clone(), EVIDENCE, torch.full((4,), 1e8))
    assert torch.allclose(big.estimate(), base.estimate(), atol=1e-5)
    assert torch.allclose(big.ess, base.ess, rtol=1e-4)
    assert torch.allclose(big.normalized_weights(), base.normalized_weights(), atol=1e-6)
    assert torch.equal(big.resampled, base.resampled)


def test_float64_inputs_keep_float64_weights():
    x0 = torch.zeros(2, dtype=torch.float64)
    res = IN_PLACE.run(rim.Gibbs(chains=3, burn_in=0, samples=2), x0, x0 + 1)
    assert res.log_weights.dtype == torch.float64 and res.log_evidence.dtype == torch.float64


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_inputs_get_float32_weights(dtype):
    """The chains run in half precision, their weights and evidence in float32, as under SMC
    (summed over sites and sweeps, half-precision weights would round at every step)."""
    x0 = torch.zeros(2, dtype=dtype)
    res = IN_PLACE.run(rim.Gibbs(chains=3, burn_in=0, samples=2), x0, x0 + 1)
    assert res.state.dtype == dtype
    assert res.log_weights.dtype == torch.float32 and res.log_evidence.dtype == torch.float32


# -- impossible and invalid problems --------------------------------------------------------
def gate(c, p, o, allowed):
    return rim.Weighted(c, torch.where(allowed, Normal(c, 1.0).log_prob(o), -math.inf))


@rim.program
def gated(x, o, allowed):
    x = rim.solve("x", x)
    rim.generate("x", x)
    rim.reweight("o", x, x, o, allowed)
    return x


GATED = rim.Machine(
    gated, solve=lambda x: Normal(torch.zeros_like(x), 1.0), generate=lambda x: x, reweight=gate
)


@pytest.mark.parametrize("resample", ["never", "adaptive", "always"])
def test_an_impossible_problem_fails_alone(resample):
    o = torch.tensor([1.0, 0.0, -2.0])
    allowed = torch.tensor([True, False, True])
    res = GATED.run(
        rim.Gibbs(chains=3000, burn_in=0, samples=4, resample=resample), torch.zeros(3), o, allowed
    )
    assert res.failed.tolist() == [False, True, False]
    est = res.estimate()
    assert est[1].isnan() and torch.allclose(est[[0, 2]], o[[0, 2]] / 2, atol=0.05)
    assert res.ess[1] == 0 and (res.ess[[0, 2]] > 100).all()
    assert res.log_evidence[1] == -math.inf
    if resample == "never":  # log P(o) = log N(o; 0, 2) for the others
        exact = Normal(0.0, math.sqrt(2.0)).log_prob(o[[0, 2]])
        assert torch.allclose(res.log_evidence[[0, 2]], exact, atol=0.03)


def test_nan_weights_fail_their_problem_or_raise():
    def weigh(c, p, o, allowed):
        lw = Normal(c, 1.0).log_prob(o)
        return rim.Weighted(c, torch.where(allowed, lw, math.nan))

    m = rim.Machine(
        gated,
        solve=lambda x: Normal(torch.zeros_like(x), 1.0),
        generate=lambda x: x,
        reweight=weigh,
    )
    args = torch.zeros(3), torch.zeros(3), torch.tensor([True, True, False])
    res = m.run(rim.Gibbs(chains=10, burn_in=0, samples=2), *args)
    assert res.failed.tolist() == [False, False, True]
    assert res.estimate()[2].isnan() and res.estimate()[:2].isfinite().all()
    assert res.log_evidence[2].isnan()
    with pytest.raises(rim.InvalidWeightError, match=r"reweight site 'o'.*problem\(s\) \[2\]"):
        m.run(rim.Gibbs(chains=10, burn_in=0, samples=2, on_nan="raise"), *args)


# -- resampling between sweeps ----------------------------------------------------------------
def test_never_is_the_importance_sampling_estimate_of_every_kept_state():
    torch.manual_seed(0)
    default = WEIGHTED.run(rim.Gibbs(chains=3, burn_in=2, samples=6), EVIDENCE.clone(), EVIDENCE)
    torch.manual_seed(0)
    never = WEIGHTED.run(
        rim.Gibbs(chains=3, burn_in=2, samples=6, resample="never"), EVIDENCE.clone(), EVIDENCE
    )
    assert torch.equal(default.estimate(), never.estimate())
    v = never.samples["y"]  # (S, B, C)
    w = never.log_weights.exp()
    manual = (w * v).sum((0, 2)) / w.sum((0, 2))
    assert torch.allclose(never.estimate(), manual, atol=1e-6)
    assert not never.resampled.any()


REPS = 400


def replicate_errors(machine, resample, chains, seed=0, **opts):
    exact = exact_posterior_y(EVIDENCE).double()
    ev = EVIDENCE.repeat_interleave(REPS, 0)
    torch.manual_seed(seed)
    gibbs = rim.Gibbs(chains=chains, burn_in=5, samples=10, resample=resample, **opts)
    res = machine.run(gibbs, ev.clone(), ev)
    est = res.estimate().double().view(4, REPS)
    err = est - exact[:, None]
    return res, err, est.std(1) / math.sqrt(REPS)


@pytest.mark.parametrize("resample", ["adaptive", "always"])
def test_resampled_chains_are_unbiased_and_match_never_on_the_network(resample):
    """Four chains per problem, 400 replicate problems per evidence row."""
    _, err_never, _ = replicate_errors(WEIGHTED, "never", 4)
    res, err, se = replicate_errors(WEIGHTED, resample, 4, resampler="multinomial")
    # Unbiased: the replicate mean is the exact posterior within 4 standard errors (plus
    # the self-normalisation bias of 40 weighted states).
    assert (err.mean(1).abs() < 4 * se + 0.01).all(), (err.mean(1), se)
    # The sweep forgets its state in one pass here, so resampling cannot gain much; it
    # must not cost much either.
    rmse, rmse_never = err.pow(2).mean().sqrt(), err_never.pow(2).mean().sqrt()
    assert rmse < 1.35 * rmse_never, (rmse, rmse_never)
    assert res.resampled.any() and res.sweep_ess.shape == (10, 4 * REPS)
    if resample == "always":
        assert res.resampled.all()


@rim.program
def one_feature_sweep(x, e, sweep_no):
    """Updates feature (sweep number mod F) from its prior: invariant for P, slow to mix."""
    f = int(sweep_no.next()) % x.shape[1]
    x = x.clone()
    x[:, f] = rim.solve("x", x)
    x = rim.reweight("e", x, x, e)
    rim.generate("x0", x)
    return x


class Counter:
    def __init__(self):
        self.n = -1

    def next(self):
        self.n += 1
        return self.n


F, EPS_LOCAL = 8, 0.1


def local_emission(x, e):
    same = (x == e).to(torch.float32)
    return (same * math.log(1 - EPS_LOCAL) + (1 - same) * math.log(EPS_LOCAL)).sum(-1)


LOCAL = rim.Machine(
    one_feature_sweep,
    solve=lambda x: Bernoulli(torch.full((len(x),), 0.5)).sample(),
    reweight=lambda c, p, e: rim.Weighted(c, local_emission(c, e)),
    generate=lambda x: x[:, 0],
)


def test_resampling_helps_a_slowly_mixing_sweep():
    """8 independent uniform bits seen through 10% flips, one bit refreshed per sweep: the
    importance weights of the kept states degenerate; resampled chains stay near the
    evidence. P(x_0 = 1 | e = 1) = 0.9 exactly."""
    reps, e = 300, torch.ones(300, F)
    out = {}
    for mode in ("never", "adaptive"):
        torch.manual_seed(1)
        res = LOCAL.run(
            rim.Gibbs(chains=4, burn_in=F, samples=2 * F, resample=mode),
            torch.zeros(reps, F),
            e,
            Counter(),
        )
        est = res.estimate().double()
        out[mode] = (est.mean() - 0.9, res.ess.median())
    (b_never, ess_never), (b_res, ess_res) = out["never"], out["adaptive"]
    assert ess_res > 1.5 * ess_never
    assert abs(b_res) < abs(b_never)


def test_python_values_in_the_state_may_change_between_sweeps():
    """A sweep counter (or any Python value) kept in the state is state like the tensors: the
    structure check compares what the leaves are (tensor shapes, Python types), not the
    values a sweep gives them. A leaf that changes kind is still refused."""

    @rim.program
    def counting(state, o):
        x, n = state
        x = rim.solve("x", x)
        rim.generate("x", x)
        rim.reweight("o", x, x, o)
        return x, n + 1

    m = rim.Machine(
        counting,
        solve=lambda x: Normal(torch.zeros_like(x), 1.0),
        generate=lambda x: x,
        reweight=lambda c, p, o: rim.Weighted(c, Normal(c, 1.0).log_prob(o)),
    )
    o = torch.tensor([1.0, -2.0])
    res = m.run(rim.Gibbs(chains=4000, burn_in=2, samples=3), (torch.zeros(2), 0), o)
    assert res.state[1] == 5  # every sweep counted
    # x ~ N(0, 1), o | x ~ N(x, 1): E[x | o] = o / 2
    assert torch.allclose(res.estimate(), o / 2, atol=0.05)

    @rim.program
    def changes_kind(state):
        x, n = state
        return rim.solve("x", x), None

    with pytest.raises(rim.SiteShapeError, match="one sweep"):
        rim.Machine(changes_kind, solve=lambda x: x).run(rim.Gibbs(chains=2), (torch.zeros(2), 0))


def test_a_sweep_without_weights_has_log_evidence_zero_exactly():
    """No reweight site: every kept state weighs 1, so log E_P[w] is 0, not a float32 rounding
    of log(S*C) - log(S*C) (3.8e-9 at 4 states)."""

    @rim.program
    def plain(x):
        x = rim.solve("x", x)
        rim.generate("x", x)
        return x

    m = rim.Machine(plain, solve=lambda x: Normal(torch.zeros_like(x), 1.0), generate=lambda x: x)
    for chains, samples in ((2, 2), (3, 7), (1, 1)):
        res = m.run(rim.Gibbs(chains=chains, burn_in=0, samples=samples), torch.zeros(2))
        assert torch.equal(res.log_evidence, torch.zeros(2)), (chains, samples, res.log_evidence)


@pytest.mark.parametrize("resample", ["never", "always"])
def test_one_chain_one_sample_draws_the_enumerated_posterior(resample):
    """Gibbs at its smallest (1 chain, 1 kept sweep) on the folded Bayesian network of
    test_gibbs: over 5000 replicate problems per evidence row, the kept state's X1 is a
    posterior draw, so its frequency matches the enumerated P(X1 = 1 | e) within 4.5 binomial
    standard errors, and the estimate (one predictive probability each) averages to P(Y | e)."""
    from test_gibbs import EVIDENCE, FOLDED, STATES, emission, exact_posterior_y, log_joint_x

    reps = 5000
    ev = EVIDENCE.repeat_interleave(reps, 0)
    torch.manual_seed(0)
    res = FOLDED.run(rim.Gibbs(chains=1, burn_in=6, samples=1, resample=resample), ev.clone(), ev)
    post = torch.softmax(log_joint_x(STATES)[None] + emission(STATES[None], EVIDENCE[:, None]), -1)
    for got, exact in (
        (res.state[:, 0, 0].double().view(4, reps).mean(1), (post * STATES[:, 0]).sum(-1)),
        (res.estimate().double().view(4, reps).mean(1), exact_posterior_y(EVIDENCE)),
    ):
        se = (exact * (1 - exact) / reps).sqrt().double()
        assert ((got - exact).abs() < 4.5 * se).all(), (got, exact)


def _every_other_sweep(first_kept: bool):
    """A sweep whose generate site "g" runs in every other sweep only."""
    count = []

    @rim.program
    def sweep(x):
        x = rim.solve("x", x)
        count.append(1)
        if len(count) % 2 == (1 if first_kept else 0):
            rim.generate("g", x)
        return x

    return rim.Machine(sweep, solve=lambda x: Normal(torch.zeros_like(x), 1.0), generate=torch.neg)


@pytest.mark.parametrize("first_kept", [True, False])
def test_a_generate_site_missing_from_a_kept_sweep_is_refused(first_kept):
    """samples["g"] had one entry per sweep that ran the site, not per kept sweep: its rows
    did not line up with log_weights' sweeps, and with one entry the estimate broadcast it
    over every sweep's weights into a number."""
    m = _every_other_sweep(first_kept)
    what = "skipped \\['g'\\]" if first_kept else "ran \\['g'\\] for the first time"
    with pytest.raises(rim.RimError, match=f"kept sweep 2 {what}.*every sweep"):
        m.run(rim.Gibbs(chains=3, burn_in=0, samples=2), torch.zeros(2))
    # Sites that run in every kept sweep may skip the burn-in ones (only kept sweeps count).
    res = _every_other_sweep(False).run(rim.Gibbs(chains=3, burn_in=1, samples=1), torch.zeros(2))
    assert res.samples["g"].shape == (1, 2, 3)


def test_estimate_refuses_generate_values_without_one_row_per_chain():
    """A 0-d generate value kept (S,) samples, which broadcast against the (S, B, C) weights
    when S == C: estimate("g") returned a finite number for each problem."""

    @rim.program
    def sweep(x):
        x = rim.solve("x", x)
        rim.generate("g", x.sum())
        return x

    m = rim.Machine(sweep, solve=lambda x: Normal(torch.zeros_like(x), 1.0), generate=torch.neg)
    res = m.run(rim.Gibbs(chains=3, burn_in=0, samples=3), torch.zeros(2))
    with pytest.raises(rim.SiteShapeError, match=r"estimate\('g'\).*shape \(3,\).*\(3, 2, 3\)"):
        res.estimate("g")


def test_an_input_updated_in_place_follows_the_resampled_chains():
    """A sweep that keeps per-chain memory in an input it updates in place (mem.add_(z)) used
    to keep that memory on the old chains when the chains were resampled: the state moved,
    the memory did not. Oracle: the same sweep with the memory carried in the state (which is
    re-indexed), on the same random stream; the caller's tensor is never touched."""

    @rim.program
    def memory_in_input(z, mem):
        z = rim.solve("z", mem)
        mem.add_(z)
        rim.reweight("w", z, z)
        rim.generate("m", mem)
        return z

    @rim.program
    def memory_in_state(s, _unused):
        z, mem = s
        z = rim.solve("z", mem)
        mem = mem + z
        rim.reweight("w", z, z)
        rim.generate("m", mem)
        return z, mem

    handlers = dict(solve=lambda m: rim.Gaussian(0.3 * m, 1.0),
                    reweight=lambda c, p: rim.Weighted(c, -2.0 * (c[:, 0] - 1.5) ** 2),
                    generate=lambda m: m.clone())  # fmt: skip
    gibbs = rim.Gibbs(chains=16, burn_in=0, samples=6, resample="always")
    start, mem = torch.zeros(3, 1), torch.zeros(3, 1)
    torch.manual_seed(5)
    got = rim.Machine(memory_in_input, **handlers).run(gibbs, start, mem)
    torch.manual_seed(5)
    want = rim.Machine(memory_in_state, **handlers).run(gibbs, (start, mem.clone()), mem)
    assert got.resampled.all()
    assert torch.equal(got.samples["m"], want.samples["m"])
    assert torch.equal(got.log_evidence, want.log_evidence)
    assert torch.equal(mem, torch.zeros(3, 1))  # the run's copy was updated, not the caller's
