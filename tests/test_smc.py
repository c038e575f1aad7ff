"""SMC against exact oracles: Kalman filters for a linear-Gaussian SSM and a RIM-shaped model."""

from __future__ import annotations

import gc
import math

import pytest
import torch
from oracles import kalman, kalman_1d
from torch.distributions import Normal

import rimppl as rim
from rimppl.interpreters import memory_tracking
from rimppl.interpreters import smc as smc_module

A, Q, R, M0, P0 = 0.9, 0.5, 1.0, 0.0, 1.0


@rim.program
def lgssm(x0, ys):
    x = rim.solve("init", x0)
    for t in range(ys.shape[1]):
        x = rim.reweight("x", rim.solve("x", x), x, ys[:, t])
    return x


def gaussian_obs(c, p, o):
    return rim.Weighted(c, Normal(c, math.sqrt(R)).log_prob(o))


LGSSM = rim.Machine(
    lgssm,
    solve={
        "init": lambda x0: Normal(x0, math.sqrt(P0)),
        "x": lambda x: Normal(A * x, math.sqrt(Q)),
    },
    reweight=gaussian_obs,
)


def replicated_problems(problems=4, reps=16, steps=25):
    ys = torch.randn(problems, steps) * 1.5
    return ys, ys.repeat_interleave(reps, 0)


@pytest.mark.parametrize("scheme", ["multinomial", "stratified", "systematic", "residual"])
@pytest.mark.parametrize("mode", ["adaptive", "always"])
def test_lgssm_evidence_and_filter_match_kalman(scheme, mode):
    problems, reps = 4, 16
    ys, batch = replicated_problems(problems, reps)
    log_z, means, variances = kalman_1d(ys, A, Q, R, M0, P0)
    res = LGSSM.run(
        rim.SMC(particles=1000, resampler=scheme, resample=mode),
        torch.full((problems * reps,), M0),
        batch,
    )
    est = res.log_evidence.double().view(problems, reps)
    se = est.std(1) / math.sqrt(reps)
    # log Z_hat is biased low by about Var/2; allow 4 standard errors plus that bias.
    assert ((est.mean(1) - log_z).abs() < 4 * se + est.var(1) / 2 + 1e-3).all()
    # Z_hat / Z is unbiased: its replicate average is 1 within its standard error.
    ratio = (est - log_z[:, None]).exp().flatten()
    assert abs(ratio.mean().item() - 1) < 4 * ratio.std().item() / math.sqrt(ratio.numel())
    mean = res.estimate().double().view(problems, reps)
    var = res.estimate(lambda x: x**2).double().view(problems, reps) - mean**2
    assert ((mean.mean(1) - means[:, -1]).abs() < 4 * mean.std(1) / math.sqrt(reps) + 0.02).all()
    assert ((var.mean(1) - variances[:, -1]).abs() < 0.1 * variances[:, -1]).all()
    assert res.ess.shape == (25, problems * reps)
    if mode == "always":
        assert res.resampled.all()
    else:
        assert 0 < res.resampled.float().mean() < 1
        # Adaptive resampling fires exactly where the ESS dropped below the threshold.
        assert torch.equal(res.resampled, res.ess < 0.5 * 1000)


def test_without_resampling_weights_still_give_unbiased_evidence():
    ys, batch = replicated_problems(2, 32, steps=5)
    log_z, _, _ = kalman_1d(ys, A, Q, R, M0, P0)
    res = LGSSM.run(rim.SMC(particles=2000, resample="never"), torch.zeros(64), batch)
    assert not res.resampled.any()
    ratio = (res.log_evidence.double().view(2, 32) - log_z[:, None]).exp().flatten()
    assert abs(ratio.mean().item() - 1) < 4 * ratio.std().item() / math.sqrt(64)


# A model shaped like a RIM: z is reweighted in an inner loop, y in an outer loop, and each
# one's proposal depends on the other, so both must share one ancestry.
CA, CB, CC, CD, QZ, QY, RZ, RY = 0.8, 0.6, 0.7, 0.9, 0.3, 0.4, 0.5, 0.3
CYCLES, STEPS = 4, 3


@rim.program
def coupled(y, z, obs_z, obs_y):
    for i in range(CYCLES):
        for j in range(STEPS):
            z = rim.reweight("z", rim.solve("z", y, z), z, obs_z[:, i * STEPS + j])
        y = rim.reweight("y", rim.generate("y", y, z), y, obs_y[:, i])
    return y, z


COUPLED = rim.Machine(
    coupled,
    solve=lambda y, z: Normal(CA * z + CB * y, math.sqrt(QZ)),
    generate=lambda y, z: Normal(CC * y + CD * z, math.sqrt(QY)),
    reweight={
        "z": lambda c, p, o: rim.Weighted(c, Normal(c, math.sqrt(RZ)).log_prob(o)),
        "y": lambda c, p, o: rim.Weighted(c, Normal(c, math.sqrt(RY)).log_prob(o)),
    },
)


def coupled_exact(y0, z0, obs_z, obs_y):
    inner = (torch.tensor([[1.0, 0.0], [CB, CA]]), torch.diag(torch.tensor([0.0, QZ])), 1, RZ)
    outer = (torch.tensor([[CC, CD], [0.0, 1.0]]), torch.diag(torch.tensor([QY, 0.0])), 0, RY)
    steps, cols = [], []
    for i in range(CYCLES):
        for j in range(STEPS):
            steps.append(inner)
            cols.append(obs_z[:, i * STEPS + j])
        steps.append(outer)
        cols.append(obs_y[:, i])
    m = torch.stack([y0, z0], 1)
    return kalman(m, torch.zeros(2, 2), steps, torch.stack(cols, 1))


def simulate_coupled(y0, z0):
    """Observations drawn from the model itself (two problems)."""
    y, z, obs_z, obs_y = y0.clone(), z0.clone(), [], []
    for _ in range(CYCLES):
        for _ in range(STEPS):
            z = CA * z + CB * y + math.sqrt(QZ) * torch.randn(2)
            obs_z.append(z + math.sqrt(RZ) * torch.randn(2))
        y = CC * y + CD * z + math.sqrt(QY) * torch.randn(2)
        obs_y.append(y + math.sqrt(RY) * torch.randn(2))
    return torch.stack(obs_z, 1), torch.stack(obs_y, 1)


def run_coupled(reps=16, particles=1000):
    y0, z0 = torch.tensor([1.0, -1.0]), torch.tensor([0.5, 2.0])
    obs_z, obs_y = simulate_coupled(y0, z0)
    log_z, mean, _ = coupled_exact(y0, z0, obs_z, obs_y)
    rep = lambda t: t.repeat_interleave(reps, 0)  # noqa: E731
    res = COUPLED.run(
        rim.SMC(particles=particles, resample="always"), rep(y0), rep(z0), rep(obs_z), rep(obs_y)
    )
    return res, log_z, mean, reps


def test_rim_shaped_model_matches_exact_evidence():
    res, log_z, mean, reps = run_coupled()
    est = res.log_evidence.double().view(2, reps)
    se = est.std(1) / math.sqrt(reps)
    assert ((est.mean(1) - log_z).abs() < 4 * se + est.var(1) / 2 + 1e-3).all()
    y_hat = res.estimate(lambda v: v[0]).double().view(2, reps).mean(1)
    z_hat = res.estimate(lambda v: v[1]).double().view(2, reps).mean(1)
    assert torch.allclose(y_hat, mean[:, 0], atol=0.05, rtol=0.005)
    assert torch.allclose(z_hat, mean[:, 1], atol=0.05, rtol=0.005)


def test_rim_shaped_check_fails_when_y_keeps_other_ancestors(monkeypatch):
    """Negative control: if y escapes resampling, the check above must fail."""
    stale: set[int] = set()
    real_own, real_track = smc_module.SMCMessenger._own, memory_tracking.ParticleMemory.track

    def own(self, msg, value):
        if msg["name"] == "y":
            stale.add(id(value))
            return value
        return real_own(self, msg, value)

    def track(self, t):
        return True if id(t) in stale else real_track(self, t)

    monkeypatch.setattr(smc_module.SMCMessenger, "_own", own)
    monkeypatch.setattr(memory_tracking.ParticleMemory, "track", track)
    res, log_z, _, reps = run_coupled()
    est = res.log_evidence.double().view(2, reps)
    se = est.std(1) / math.sqrt(reps)
    assert ((est.mean(1) - log_z).abs() > 4 * se + est.var(1) / 2).any()


@rim.program
def with_history(y, z, *, cycles=5, steps=4):
    ends = []  # the history the reweighter sees: z at the end of every earlier cycle
    for _ in range(cycles):
        for _ in range(steps):
            z = rim.reweight("z", rim.solve("z", z), z, *ends)
        ends.append(z)
        y = rim.reweight("y", rim.generate("y", y, z), y)
    return y, torch.stack(ends, 1)


def history_weight(c, p, *ends):
    # Favour candidates near the mean of the history: couples weights to the kept history.
    centre = torch.stack(ends).mean(0) if ends else torch.zeros_like(c)
    return rim.Weighted(c, -((c - centre) ** 2))


@pytest.mark.parametrize("scheme", ["multinomial", "residual"])
def test_resampling_keeps_inner_outer_state_and_history_on_one_ancestry(scheme):
    m = rim.Machine(
        with_history,
        solve=lambda z: Normal(z, 1.0),
        generate=lambda y, z: y + z,
        reweight={"z": history_weight},
    )
    y0 = torch.arange(3.0)
    res = m.run(rim.SMC(particles=64, resampler=scheme, resample="always"), y0, torch.zeros(3))
    y, ends = res.values
    # y = y0 + sum of the cycle-end z values, particle by particle: true only if y, z and the
    # kept history were all re-indexed by the same ancestors at every resampling step.
    assert torch.allclose(y, y0[:, None] + ends.sum(-1), atol=1e-5)
    assert res.resampled.all() and res.ess.shape == (20, 3)


def test_memory_stays_flat_over_long_runs():
    """Nothing per step is kept alive: the number of live tensors is the same at step 100
    and at step 2000 (only the (B,) ESS history grows, one small tensor per step)."""
    counts = {}

    def propose(x, t):
        if t in (100, 2000):
            gc.collect()
            counts[t] = sum(issubclass(type(o), torch.Tensor) for o in gc.get_objects())
        return Normal(A * x, 1.0)

    @rim.program
    def long_walk(x, obs, *, steps):
        for t in range(1, steps + 1):
            x = rim.reweight("x", rim.solve("x", x, t), x, obs)
        return x

    m = rim.Machine(long_walk, solve=propose, reweight=gaussian_obs)
    m.run(rim.SMC(particles=500), torch.zeros(2), torch.zeros(2), steps=2000)
    # 1900 more steps in between: allow for the ESS/resampled history (2 tensors a step).
    assert counts[2000] - counts[100] <= 2 * 1900 + 10


def test_result_fields_and_weighted_estimate():
    ys, _ = replicated_problems(3, 1, steps=6)
    res = LGSSM.run(
        rim.SMC(particles=50, record_ancestry=True, resample="always"), torch.zeros(3), ys
    )
    assert res.values.shape == (3, 50) and res.log_weights.shape == (3, 50)
    assert torch.allclose(res.weights.sum(-1), torch.ones(3))
    assert len(res.ancestry) == 6 and res.ancestors.shape == (3, 50)
    assert ((res.ancestors >= 0) & (res.ancestors < 50)).all()
    manual = (res.weights * res.values).sum(-1)
    assert torch.allclose(res.estimate(), manual)
    with pytest.raises(rim.SiteShapeError, match="fn="):
        res.estimate(lambda v: (v, v))


def test_problems_in_a_batch_are_independent():
    ys, _ = replicated_problems(2, 1, steps=4)
    both = LGSSM.run(rim.SMC(particles=4000), torch.zeros(2), ys).log_evidence
    first = LGSSM.run(rim.SMC(particles=4000), torch.zeros(1), ys[:1]).log_evidence
    assert abs(both[0] - first[0]) < 0.1


def test_smc_rejects_bad_options_and_inputs():
    with pytest.raises(rim.RimError, match="particles"):
        rim.SMC(particles=0)
    with pytest.raises(rim.RimError, match="resampling scheme"):
        rim.SMC(resampler="bogus")
    with pytest.raises(rim.RimError, match="resample="):
        rim.SMC(resample="sometimes")
    with pytest.raises(rim.RimError, match=r"grad=True\) needs resample=.never."):
        rim.SMC(grad=True)
    with pytest.raises(rim.SiteShapeError, match="disagree"):
        LGSSM.run(rim.SMC(particles=3), torch.zeros(2), torch.zeros(3, 4))
    bad = rim.Machine(
        lgssm,
        solve=LGSSM._plain["solve"],
        reweight=lambda c, p, o: rim.Weighted(c, torch.zeros(())),
    )
    with pytest.raises(rim.SiteShapeError, match="one log-weight per particle"):
        bad.run(rim.SMC(particles=3), torch.zeros(2), torch.zeros(2, 4))


@pytest.mark.parametrize("mode", ["adaptive", "always"])
def test_accelerator_path_has_no_host_sync_and_agrees_with_kalman(monkeypatch, mode):
    """On accelerators the step runs without tensor -> Python reads; force that path here and
    make every such read fail while a step runs."""
    real_init, real_step = smc_module.SMCMessenger.__init__, smc_module.SMCMessenger.step

    def init(self, *args):
        real_init(self, *args)
        self.sync_free = True

    def no_sync(*_):
        raise AssertionError("host synchronisation inside an SMC step")

    def step(self, inc):
        with monkeypatch.context() as m:
            for name in ("__bool__", "item", "tolist", "__int__", "__float__"):
                m.setattr(torch.Tensor, name, no_sync)
            real_step(self, inc)

    monkeypatch.setattr(smc_module.SMCMessenger, "__init__", init)
    monkeypatch.setattr(smc_module.SMCMessenger, "step", step)
    ys, batch = replicated_problems(2, 16, steps=10)
    log_z, _, _ = kalman_1d(ys, A, Q, R, M0, P0)
    res = LGSSM.run(rim.SMC(particles=1000, resample=mode), torch.zeros(32), batch)
    est = res.log_evidence.double().view(2, 16)
    assert ((est.mean(1) - log_z).abs() < 4 * est.std(1) / 4 + est.var(1) / 2 + 1e-3).all()
    if mode == "adaptive":
        assert torch.equal(res.resampled, res.ess < 500)


def test_gradients_of_the_importance_sampling_evidence_reach_handler_parameters():
    loc = torch.nn.Parameter(torch.tensor(0.5))

    @rim.program
    def one(x, o):
        return rim.reweight("x", rim.solve("x", x), x, o)

    m = rim.Machine(one, solve=lambda x: Normal(x + loc, 1.0), reweight=gaussian_obs)
    res = m.run(
        rim.SMC(particles=20000, grad=True, resample="never"), torch.zeros(1), torch.tensor([2.0])
    )
    res.log_evidence.sum().backward()
    # log Z = log N(2; loc, 2): d/dloc = (2 - loc) / 2 = 0.75, up to Monte Carlo error
    assert abs(loc.grad.item() - 0.75) < 0.05


# -- a discrete HMM whose evidence is a finite sum: E[Z_hat] = Z exactly, at any K ----------
HMM_P0 = torch.tensor([0.6, 0.4])
HMM_A = torch.tensor([[0.8, 0.2], [0.3, 0.7]])
HMM_E = torch.tensor([[0.9, 0.1], [0.2, 0.8]])
HMM_OBS = [1, 0, 1, 1, 0]


@rim.program
def hmm(s, o):
    s = rim.reweight("e", rim.solve("s0", s), s, o[:, 0])
    for t in range(1, o.shape[1]):
        s = rim.reweight("e", rim.solve("s", s), s, o[:, t])
    return s


HMM = rim.Machine(
    hmm,
    solve={
        "s0": lambda s: torch.distributions.Categorical(HMM_P0.expand(s.shape[0], 2)),
        "s": lambda s: torch.distributions.Categorical(HMM_A[s]),
    },
    reweight=lambda c, p, o: rim.Weighted(c, HMM_E[c, o].log()),
)


def hmm_evidence_by_enumeration() -> float:
    import itertools

    z = 0.0
    for path in itertools.product([0, 1], repeat=len(HMM_OBS)):
        p = HMM_P0[path[0]] * HMM_E[path[0], HMM_OBS[0]]
        for prev, s, o in zip(path[:-1], path[1:], HMM_OBS[1:], strict=True):
            p = p * HMM_A[prev, s] * HMM_E[s, o]
        z += float(p)
    return z


@pytest.mark.parametrize(
    "opts",
    [
        dict(resampler="multinomial", resample="always"),
        dict(resampler="stratified", resample="always"),
        dict(resampler="systematic", resample="adaptive"),
        dict(resampler="residual", resample="always"),
        dict(resampler="systematic", resample="always", soft=0.3),
    ],
    ids=["multinomial", "stratified", "systematic-adaptive", "residual", "soft"],
)
def test_the_evidence_estimate_is_unbiased_at_three_particles(opts):
    """Z_hat (not log Z_hat) is unbiased for any K: the mean of exp(log_evidence) over 8000
    independent problems lies within 4.5 standard errors of the enumerated Z. Three particles
    on five steps resample (nearly) every step, so a wrong evidence bookkeeping at a
    resampling (a missed mean weight, soft resampling's correction) shows as a bias."""
    exact = hmm_evidence_by_enumeration()
    b = 8000
    obs = torch.tensor(HMM_OBS).expand(b, -1)
    torch.manual_seed(0)
    res = HMM.run(rim.SMC(particles=3, **opts), torch.zeros(b, dtype=torch.long), obs)
    assert res.resampled.double().mean() > 0.1  # many steps of many problems
    z = res.log_evidence.double().exp()
    se = z.std().item() / math.sqrt(b)
    assert abs(z.mean().item() - exact) < 4.5 * se, (z.mean().item(), exact, se)


@pytest.mark.parametrize("mode", ["adaptive", "always"])
def test_one_particle_is_importance_sampling_with_an_unbiased_evidence(mode):
    """K = 1: every ESS is 1, resampling keeps the one particle (its ancestor is itself), and
    Z_hat, the product of its weights along a prior path, is still unbiased."""
    exact = hmm_evidence_by_enumeration()
    b = 8000
    torch.manual_seed(1)
    res = HMM.run(
        rim.SMC(particles=1, resample=mode),
        torch.zeros(b, dtype=torch.long),
        torch.tensor(HMM_OBS).expand(b, -1),
    )
    assert torch.equal(res.ess, torch.ones(len(HMM_OBS), b))
    assert torch.equal(res.ancestors, torch.zeros(b, 1, dtype=torch.long))
    assert torch.equal(res.log_weights, torch.zeros(b, 1)) and not res.failed.any()
    z = res.log_evidence.double().exp()
    se = z.std().item() / math.sqrt(b)
    assert abs(z.mean().item() - exact) < 4.5 * se, (z.mean().item(), exact, se)
