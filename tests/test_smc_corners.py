"""SMC in the corners, each against an exact oracle: particle state inside containers, memory
shared between tracked tensors, huge or float64 log-weights, and impossible or invalid
problems in a batch."""

from __future__ import annotations

import math

import pyro
import pyro.distributions as pdist
import pytest
import torch
from oracles import kalman, kalman_1d
from torch.distributions import Normal

import rimppl as rim

# -- a 2-D (position, velocity) linear-Gaussian SSM whose state travels as a tuple ----------
DT, AV, QV, RX, PX, PV = 0.5, 0.9, 0.3, 0.5, 1.0, 1.0


@rim.program
def pv_ssm(x0, v0, ys):
    x = rim.solve("x0", x0)
    v = rim.solve("v0", v0)
    for t in range(ys.shape[1]):
        v = rim.solve("v", v)  # v_t = a v_{t-1} + N(0, q)
        # x_t = x_{t-1} + dt v_t is computed by the program: it reaches a site only inside
        # the (position, velocity) pairs of the reweight site.
        x, v = rim.reweight("s", (x + DT * v, v), (x, v), ys[:, t])
    return x, v


PV_SSM = rim.Machine(
    pv_ssm,
    solve={
        "x0": lambda x0: Normal(x0, math.sqrt(PX)),
        "v0": lambda v0: Normal(v0, math.sqrt(PV)),
        "v": lambda v: Normal(AV * v, math.sqrt(QV)),
    },
    reweight=lambda c, p, y: rim.Weighted(c, Normal(c[0], math.sqrt(RX)).log_prob(y)),
)


def pv_exact(ys):
    a = torch.tensor([[1.0, DT * AV], [0.0, AV]])
    q = QV * torch.tensor([[DT * DT, DT], [DT, 1.0]])
    steps = [(a, q, 0, RX)] * ys.shape[1]
    m0 = torch.zeros(ys.shape[0], 2)
    return kalman(m0, torch.diag(torch.tensor([PX, PV])), steps, ys)


def simulate_pv(problems, steps, gen):
    x = torch.randn(problems, generator=gen) * math.sqrt(PX)
    v = torch.randn(problems, generator=gen) * math.sqrt(PV)
    ys = []
    for _ in range(steps):
        v = AV * v + math.sqrt(QV) * torch.randn(problems, generator=gen)
        x = x + DT * v
        ys.append(x + math.sqrt(RX) * torch.randn(problems, generator=gen))
    return torch.stack(ys, 1)


def assert_evidence_matches(est, log_z, reps):
    """Replicate runs (P, reps) of log Z_hat against the exact (P,): within 4 standard errors
    plus log Z_hat's low bias (about Var/2)."""
    est = est.double().view(-1, reps)
    se = est.std(1) / math.sqrt(reps)
    err = (est.mean(1) - log_z).abs()
    assert (err < 4 * se + est.var(1) / 2 + 1e-3).all(), (est.mean(1), log_z, se)


def assert_mean_matches(est, exact, reps):
    """Replicate estimates (P * reps,) of a filtering mean against the exact (P,)."""
    est = est.double().view(-1, reps)
    err = (est.mean(1) - exact).abs()
    assert (err < 4 * est.std(1) / math.sqrt(reps) + 0.01).all(), (est.mean(1), exact)


@pytest.mark.parametrize("mode", ["always", "adaptive"])
def test_state_carried_as_a_tuple_stays_on_one_ancestry(mode):
    problems, reps, steps = 3, 16, 20
    ys = simulate_pv(problems, steps, torch.Generator().manual_seed(3))
    log_z, mean, _ = pv_exact(ys)
    rep = lambda t: t.repeat_interleave(reps, 0)  # noqa: E731
    res = PV_SSM.run(
        rim.SMC(particles=500, resample=mode),
        torch.zeros(problems * reps),
        torch.zeros(problems * reps),
        rep(ys),
    )
    assert_evidence_matches(res.log_evidence, log_z, reps)
    assert_mean_matches(res.estimate(lambda s: s[0]), mean[:, 0], reps)
    assert_mean_matches(res.estimate(lambda s: s[1]), mean[:, 1], reps)


def test_state_inside_lists_and_dicts_is_tracked():
    """The same model with the state as a dict of lists: every leaf is re-indexed."""

    @rim.program
    def dict_ssm(x0, v0, ys):
        s = {"pos": [rim.solve("x0", x0)], "vel": rim.solve("v0", v0)}
        for t in range(ys.shape[1]):
            v = rim.solve("v", s["vel"])
            new = {"pos": [s["pos"][0] + DT * v], "vel": v}
            s = rim.reweight("s", new, s, ys[:, t])
        return s["pos"][0], s["vel"]

    m = rim.Machine(
        dict_ssm,
        solve=PV_SSM._plain["solve"],
        reweight=lambda c, p, y: rim.Weighted(c, Normal(c["pos"][0], math.sqrt(RX)).log_prob(y)),
    )
    problems, reps = 2, 16
    ys = simulate_pv(problems, 15, torch.Generator().manual_seed(4))
    log_z, _, _ = pv_exact(ys)
    n = problems * reps
    res = m.run(
        rim.SMC(particles=500, resample="always"),
        torch.zeros(n),
        torch.zeros(n),
        ys.repeat_interleave(reps, 0),
    )
    assert_evidence_matches(res.log_evidence, log_z, reps)


# -- memory shared between tracked tensors -------------------------------------------------
A, Q, R = 0.9, 0.5, 1.0


@rim.program
def lgssm(x0, ys):
    x = rim.solve("init", x0)
    for t in range(ys.shape[1]):
        x = rim.reweight("x", rim.solve("x", x), x, ys[:, t])
    return x


def lgssm_machine(alias):
    return rim.Machine(
        lgssm,
        solve={"init": lambda x0: Normal(x0, 1.0), "x": lambda x: Normal(A * x, math.sqrt(Q))},
        reweight=lambda c, p, o: rim.Weighted(alias(c), Normal(c, math.sqrt(R)).log_prob(o)),
    )


def run_lgssm(machine, problems=3, reps=16, steps=20, particles=500, seed=5, **opts):
    ys = torch.randn(problems, steps, generator=torch.Generator().manual_seed(seed)) * 1.5
    log_z, means, _ = kalman_1d(ys, A, Q, R, 0.0, 1.0)
    n = problems * reps
    res = machine.run(
        rim.SMC(particles=particles, **opts), torch.zeros(n), ys.repeat_interleave(reps, 0)
    )
    return res, log_z, means[:, -1], reps


ALIASES = {
    "detach": lambda c: c.detach(),
    "data": lambda c: c.data,
    "view": lambda c: c.view(-1),
    "slice": lambda c: c[:],
}


@pytest.mark.parametrize("alias", list(ALIASES))
def test_aliases_of_tracked_tensors_are_resampled_once(alias):
    """The reweight handler returns an alias of the candidate's memory. A twin copy of the
    state (its own memory) must end equal to the state, particle by particle: an alias
    resampled twice (x[anc][anc]) would move the state away from its twin."""

    @rim.program
    def paired(x0, ys):
        x = rim.solve("init", x0)
        for t in range(ys.shape[1]):
            x = rim.solve("x", x)
            twin = rim.solve("twin", x)
            x = rim.reweight("x", x, x, ys[:, t])
        return x, twin

    m = rim.Machine(
        paired,
        solve={
            "init": lambda x0: Normal(x0, 1.0),
            "x": lambda x: Normal(A * x, math.sqrt(Q)),
            "twin": lambda x: x * 1.0,
        },
        reweight=lambda c, p, o: rim.Weighted(ALIASES[alias](c), Normal(c, 1.0).log_prob(o)),
    )
    res = m.run(rim.SMC(particles=100, resample="always"), torch.zeros(3), torch.randn(3, 10))
    x, twin = res.values
    assert torch.equal(x, twin)
    res, log_z, mean, reps = run_lgssm(lgssm_machine(ALIASES[alias]), resample="always")
    assert_evidence_matches(res.log_evidence, log_z, reps)
    assert_mean_matches(res.estimate(), mean, reps)


def test_partial_views_keep_the_whole_state_on_one_ancestry():
    """The state is one (N, 2) tensor [x, x_prev]; only its column 0 passes the reweight site
    (a view of a tensor no site saw whole). Resampling must move whole rows: column 1 must
    stay the previous value of the same particle."""

    @rim.program
    def two_col(x0, ys):
        s = torch.stack([rim.solve("init", x0), x0], 1)  # (N, 2), built by the program
        for t in range(ys.shape[1]):
            s = torch.stack([rim.solve("x", s[:, 0]), s[:, 0]], 1)
            rim.reweight("x", s[:, 0], s[:, 1], ys[:, t])
        return s

    m = rim.Machine(
        two_col,
        solve={"init": lambda x0: Normal(x0, 1.0), "x": lambda x: Normal(A * x, math.sqrt(Q))},
        reweight=lambda c, p, o: rim.Weighted(c, Normal(c, math.sqrt(R)).log_prob(o)),
    )
    ys = torch.randn(2, 12, generator=torch.Generator().manual_seed(6)) * 1.5
    log_z, _, _ = kalman_1d(ys, A, Q, R, 0.0, 1.0)
    reps = 16
    res = m.run(
        rim.SMC(particles=500, resample="always"), torch.zeros(32), ys.repeat_interleave(reps, 0)
    )
    assert_evidence_matches(res.log_evidence, log_z, reps)


def test_expanded_and_broadcast_tensors_at_sites():
    """A stride-0 (expanded) tensor and an inner broadcast view pass sites without errors and
    without breaking the ancestry: x and its expanded copy agree particle by particle."""

    @rim.program
    def expanded(x0, ys):
        x = rim.solve("init", x0)
        for t in range(ys.shape[1]):
            x = rim.solve("x", x)
            wide = x[:, None].expand(-1, 3)  # (N, 3), inner stride 0: a view of x
            out = rim.reweight("x", wide, wide, ys[:, t])
        return x, out, ys[:1].expand(x.shape[0], -1)

    m = rim.Machine(
        expanded,
        solve={"init": lambda x0: Normal(x0, 1.0), "x": lambda x: Normal(A * x, math.sqrt(Q))},
        reweight=lambda c, p, o: rim.Weighted(c, Normal(c[:, 0], math.sqrt(R)).log_prob(o)),
    )
    ys = torch.randn(2, 8)
    res = m.run(rim.SMC(particles=64, resample="always"), torch.zeros(2), ys)
    x, out, _ = res.values
    assert torch.equal(out, x[..., None].expand(-1, -1, 3))


# -- weights far from zero, and in float64 -------------------------------------------------
@rim.program
def shifted(x0, ys, shift):
    x = rim.solve("init", x0)
    for t in range(ys.shape[1]):
        x = rim.reweight("x", rim.solve("x", x), x, ys[:, t])
        rim.reweight("shift", x, x, shift)
    return x


SHIFTED = rim.Machine(
    shifted,
    solve={"init": lambda x0: Normal(x0, 1.0), "x": lambda x: Normal(A * x, math.sqrt(Q))},
    reweight={
        "x": lambda c, p, o: rim.Weighted(c, Normal(c, math.sqrt(R)).log_prob(o)),
        "shift": lambda c, p, s: rim.Weighted(c, s.expand(c.shape[0]).to(c.dtype)),
    },
)


@pytest.mark.parametrize("shift", [1e5, 1e8])
def test_a_constant_log_weight_changes_nothing_but_log_z(shift):
    ys = torch.randn(2, 10, generator=torch.Generator().manual_seed(7))
    x0 = torch.zeros(2)
    torch.manual_seed(1)
    base = SHIFTED.run(rim.SMC(particles=200), x0, ys, torch.zeros(2))
    torch.manual_seed(1)
    big = SHIFTED.run(rim.SMC(particles=200), x0, ys, torch.full((2,), shift))
    # The same random numbers: the same particles, weights and resampling decisions.
    assert torch.allclose(big.ess, base.ess, rtol=1e-4)
    assert torch.equal(big.resampled, base.resampled)
    assert torch.allclose(big.estimate(), base.estimate(), atol=1e-4)
    assert torch.allclose(big.log_weights, base.log_weights, atol=1e-3)
    # log Z gets the constant, exactly up to the dtype's resolution at that magnitude.
    total = 10 * shift
    assert torch.allclose(
        big.log_evidence.double(),
        base.log_evidence.double() + total,
        rtol=0,
        atol=total * 2e-7 + 1e-3,
    )


def test_equal_weights_give_full_ess_whatever_their_size():
    @rim.program
    def one(x):
        return rim.reweight("x", rim.solve("x", x), x)

    m = rim.Machine(one, solve=lambda x: x + 1, reweight=lambda c, p: rim.Weighted(c, c + 1e5))
    res = m.run(rim.SMC(particles=8), torch.zeros(3))
    assert torch.equal(res.ess, torch.full((1, 3), 8.0))
    assert torch.allclose(res.log_evidence, torch.full((3,), 1e5 + 1))


def test_float64_inputs_keep_float64_log_weights_and_evidence():
    ys = torch.randn(2, 6, dtype=torch.float64)
    res, _, _, _ = run_lgssm(lgssm_machine(lambda c: c), problems=2, reps=1, steps=6)
    assert res.log_evidence.dtype == torch.float32  # float32 inputs: float32
    m = lgssm_machine(lambda c: c)
    res = m.run(rim.SMC(particles=50), torch.zeros(2, dtype=torch.float64), ys)
    assert res.log_evidence.dtype == torch.float64 and res.log_weights.dtype == torch.float64
    assert res.ess.dtype == torch.float64
    # Deterministic particles: log Z is the log-weight itself, to float64 precision.
    det = rim.Machine(
        lgssm,
        solve={"init": lambda x0: x0 + 1, "x": lambda x: A * x},
        reweight=lambda c, p, o: rim.Weighted(c, Normal(c, 1e-3).log_prob(o)),
    )
    res = det.run(rim.SMC(particles=4), torch.zeros(2, dtype=torch.float64), ys)
    x, exact = torch.ones(2, dtype=torch.float64), torch.zeros(2, dtype=torch.float64)
    for t in range(6):
        x = A * x
        exact += Normal(x, 1e-3).log_prob(ys[:, t])
    assert torch.allclose(res.log_evidence, exact, rtol=1e-12, atol=0)


# -- impossible and invalid problems -------------------------------------------------------
@rim.program
def gated(x0, ys, allowed):
    x = rim.solve("init", x0)
    for t in range(ys.shape[1]):
        x = rim.reweight("x", rim.solve("x", x), x, ys[:, t], allowed)
    return x


def gate_weight(c, p, o, allowed):
    lw = Normal(c, math.sqrt(R)).log_prob(o)
    return rim.Weighted(c, torch.where(allowed, lw, -math.inf))


GATED = rim.Machine(
    gated,
    solve={"init": lambda x0: Normal(x0, 1.0), "x": lambda x: Normal(A * x, math.sqrt(Q))},
    reweight=gate_weight,
)


@pytest.mark.parametrize("scheme", ["multinomial", "stratified", "systematic", "residual"])
@pytest.mark.parametrize("mode", ["adaptive", "always", "never"])
def test_an_impossible_problem_fails_alone(scheme, mode):
    problems, reps = 3, 16
    ys = torch.randn(problems, 10, generator=torch.Generator().manual_seed(8))
    log_z, means, _ = kalman_1d(ys, A, Q, R, 0.0, 1.0)
    allowed = torch.tensor([True, False, True]).repeat_interleave(reps)
    res = GATED.run(
        rim.SMC(particles=400, resampler=scheme, resample=mode),
        torch.zeros(problems * reps),
        ys.repeat_interleave(reps, 0),
        allowed,
    )
    failed = res.failed.view(problems, reps)
    assert failed.dtype == torch.bool
    assert failed[1].all() and not failed[0].any() and not failed[2].any()
    lz = res.log_evidence.view(problems, reps)
    assert (lz[1] == -math.inf).all()
    est = res.estimate().view(problems, reps)
    assert est[1].isnan().all() and est[[0, 2]].isfinite().all()
    assert res.log_weights.view(problems, reps, -1)[1].isnan().all()
    assert (res.ess.view(-1, problems, reps)[:, 1] == 0).all()
    assert not res.resampled.view(-1, problems, reps)[:, 1].any()
    if mode != "never":
        ok = [0, 2]
        assert_evidence_matches(lz[ok].flatten(), log_z[ok], reps)
        m = est[ok].double().mean(1)
        assert torch.allclose(m, means[ok, -1], atol=0.06)


def test_other_problems_are_untouched_by_a_failed_one():
    """Deterministic proposals: a problem's answers in a batch with a failed problem are the
    answers of a batch without it, exactly."""
    det = rim.Machine(
        gated,
        solve={"init": lambda x0: x0 + 1, "x": lambda x: A * x + 0.1},
        reweight=gate_weight,
    )
    ys = torch.randn(3, 5)
    allowed = torch.tensor([True, False, True])
    both = det.run(rim.SMC(particles=6), torch.zeros(3), ys, allowed)
    alone = det.run(rim.SMC(particles=6), torch.zeros(2), ys[[0, 2]], allowed[[0, 2]])
    assert torch.equal(both.log_evidence[[0, 2]], alone.log_evidence)
    assert torch.equal(both.values[[0, 2]], alone.values)
    assert torch.equal(both.ess[:, [0, 2]], alone.ess)
    assert both.failed.tolist() == [False, True, False] and not alone.failed.any()


def test_a_problem_that_fails_midway_stays_failed():
    @rim.program
    def late(x, ys):
        for t in range(ys.shape[1]):
            lw = torch.where((ys[:, t] > 0) & (t == 2), -math.inf, 0.0)
            x = rim.reweight("x", rim.solve("x", x), x, lw)
        return x

    m = rim.Machine(
        late, solve=lambda x: Normal(x, 1.0), reweight=lambda c, p, lw: rim.Weighted(c, lw)
    )
    ys = torch.tensor([[1.0] * 5, [-1.0] * 5])
    res = m.run(rim.SMC(particles=10), torch.zeros(2), ys)
    assert res.failed.tolist() == [True, False]
    assert res.log_evidence[0] == -math.inf and abs(res.log_evidence[1]) < 1e-5
    assert torch.allclose(res.ess[:2, 0], torch.full((2,), 10.0)) and (res.ess[2:, 0] == 0).all()


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_nan_or_inf_log_weights_fail_their_problem_or_raise(bad):
    k = 5
    lw = torch.zeros(3 * k)
    lw[k + 2] = bad  # one particle of problem 1

    # Pass the per-particle log-weights through a site output so they reach the reweight.
    @rim.program
    def per_particle(x):
        x = rim.solve("x", x)
        return rim.reweight("obs", x, x, rim.solve("lw", x))

    pm = rim.Machine(
        per_particle,
        solve={"x": lambda x: Normal(x, 1.0), "lw": lambda x: lw.clone()},
        reweight=lambda c, p, w: rim.Weighted(c, w),
    )
    res = pm.run(rim.SMC(particles=k), torch.zeros(3))
    assert res.failed.tolist() == [False, True, False]
    assert res.log_evidence[1].isnan() and res.estimate()[1].isnan()
    assert torch.equal(res.log_evidence[[0, 2]], torch.zeros(2))
    with pytest.raises(rim.RimError, match=r"site 'obs'.*problem.*\[1\]"):
        pm.run(rim.SMC(particles=k, on_nan="raise"), torch.zeros(3))
    with pytest.raises(rim.RimError, match="on_nan"):
        rim.SMC(on_nan="ignore")


# -- tensors that are not particle state ---------------------------------------------------
class _Proposal(torch.nn.Module):
    """A handler holding a parameter and a buffer of 8 rows: as many as 2 problems x 4
    particles, so nothing but their origin tells them from particle state."""

    def __init__(self):
        super().__init__()
        self.net = torch.nn.Linear(3, 8)
        self.register_buffer("table", torch.randn(8, 3))

    def forward(self, x, *constants):
        return Normal(x, 1.0)


@pytest.mark.parametrize(
    "constant",
    [
        lambda h: h.net.weight,  # a parameter
        lambda h: h.net.weight.detach(),  # its memory under another name
        lambda h: h.table,  # a buffer of a handler
        lambda h: h.table[:, 1:],  # a view of it
        lambda h: torch.nn.Parameter(torch.randn(8, 2)),  # a parameter of no handler
    ],
    ids=["parameter", "detached", "buffer", "buffer-view", "foreign-parameter"],
)
def test_parameters_and_buffers_with_as_many_rows_as_particles_are_never_resampled(constant):
    """Network weights passed to a site are no particle state, even when their dim 0 happens
    to be B*K: resampling must not permute their rows in place. The machine's own parameters
    and buffers are the run's constants, and so is any leaf tensor that requires grad (under
    no_grad nothing the run makes does)."""
    handler = _Proposal()
    given = constant(handler)
    before = [t.detach().clone() for t in (handler.net.weight, handler.table, given)]

    @rim.program
    def walk(x, ys):
        for t in range(ys.shape[1]):
            x = rim.reweight("x", rim.solve("x", x, given), x, ys[:, t])
        return x

    m = rim.Machine(
        walk,
        solve=handler,
        reweight=lambda c, p, o: rim.Weighted(c, Normal(c, 1.0).log_prob(o)),
    )
    torch.manual_seed(0)
    res = m.run(rim.SMC(particles=4, resample="always"), torch.zeros(2), torch.randn(2, 5) * 3)
    assert res.resampled.all() and not (res.ancestors == torch.arange(4)).all()
    after = (handler.net.weight, handler.table, given)
    assert all(torch.equal(a.detach(), b) for a, b in zip(after, before, strict=True))


@pytest.mark.parametrize("mode", ["adaptive", "always", "never"])
def test_an_empty_batch_gives_an_empty_result(mode):
    """A batch of 0 problems (a filter that kept none) is a valid batch: every result field
    has 0 problems, with the shapes a batch of one has."""
    ys = torch.randn(1, 4)
    machine = lgssm_machine(lambda c: c)
    one = machine.run(rim.SMC(particles=8, resample=mode), torch.zeros(1), ys)
    none = machine.run(rim.SMC(particles=8, resample=mode), torch.zeros(0), ys[:0])
    for field in ("values", "log_weights", "log_evidence", "ess", "resampled", "failed"):
        got, like = getattr(none, field), getattr(one, field)
        shape = list(like.shape)
        shape[0 if field in ("values", "log_weights", "log_evidence", "failed") else 1] = 0
        assert list(got.shape) == shape and got.dtype == like.dtype, field
    assert none.estimate().shape == (0,)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
@pytest.mark.parametrize("size", [1e-3, 10.0], ids=["small-steps", "large-steps"])
def test_half_precision_inputs_get_float32_weights_and_an_exact_evidence(dtype, size):
    """Half-precision state (3 decimal digits) would round log Z at every step: its weights
    and evidence are float32, the same dtype whichever way a step is normalised (increments
    near 0 take the plain step, larger ones the shifted one), and log Z is the sum of the
    increments to float32 precision."""
    inc = torch.tensor([[-1.0, -2.5, -0.25], [-3.0, -0.5, -1.75]]) * size  # (problems, steps)

    @rim.program
    def det(x, incs):
        for t in range(incs.shape[1]):
            x = rim.reweight("x", rim.solve("x", x), x, incs[:, t])
        return x

    m = rim.Machine(det, solve=lambda x: x + 1, reweight=lambda c, p, i: rim.Weighted(c, i))
    res = m.run(rim.SMC(particles=4), torch.zeros(2, dtype=dtype), inc.to(dtype))
    assert res.values.dtype == dtype
    for field in (res.log_weights, res.log_evidence, res.ess):
        assert field.dtype == torch.float32
    exact = inc.to(dtype).double().sum(1)
    assert torch.allclose(res.log_evidence.double(), exact, rtol=1e-6, atol=0)
    assert torch.equal(res.ess, torch.full((3, 2), 4.0))


def test_a_boolean_log_weight_is_refused_not_read_as_0_and_1():
    """rim.Weighted(c, ok) with a bool mask reads naturally as an indicator weight, but as a
    log-weight True would be 1 and False 0 (both possible): refused, naming the fix. Integer
    log-weights (minus a count of defects) are numbers and stay accepted."""

    @rim.program
    def one(x):
        return rim.reweight("ok", rim.solve("x", x), x)

    def run(weight, interpreter):
        m = rim.Machine(one, solve=lambda x: Normal(x, 1.0), reweight=weight)
        return m.run(interpreter, torch.zeros(2))

    for interpreter in (rim.SMC(particles=4), rim.Gibbs(chains=4, burn_in=0, samples=1)):
        with pytest.raises(rim.SiteShapeError, match=r"reweight site 'ok'.*bool.*-inf"):
            run(lambda c, p: rim.Weighted(c, c > 0), interpreter)
    res = run(lambda c, p: rim.Weighted(c, -(c > 0).long()), rim.SMC(particles=4))
    assert res.log_evidence.dtype == torch.float32 and res.log_evidence.isfinite().all()


def test_an_input_the_program_updates_in_place_follows_the_ancestry():
    """Inputs are the same for a problem's particles, so resampling leaves them alone. A program
    that adds site values into an input in place (``x.add_(eps)``) makes it particle state:
    from then on it is re-indexed like any other, so it agrees with a tracked copy of itself."""

    @rim.program
    def in_place(x, ys):
        for t in range(ys.shape[1]):
            x.add_(rim.solve("eps", x))
            twin = rim.reweight("x", x.clone(), x, ys[:, t])
        return x, twin

    m = rim.Machine(
        in_place,
        solve=lambda x: Normal(torch.zeros_like(x), 1.0),
        reweight=lambda c, p, o: rim.Weighted(c, Normal(c, 0.3).log_prob(o)),
    )
    torch.manual_seed(0)
    x0 = torch.zeros(3)
    res = m.run(rim.SMC(particles=8, resample="always"), x0, torch.randn(3, 6) * 2)
    x, twin = res.values
    assert torch.equal(x, twin)
    assert torch.equal(x0, torch.zeros(3))  # the caller's tensor is not the run's copy


@pytest.mark.parametrize("rows", [1, 2])
def test_an_input_updated_in_place_is_the_runs_copy_at_one_particle_or_chain_too(rows):
    """At K = 1 (one chain) the repeated inputs were a view of the caller's tensors, so a
    program that updated an input in place changed the caller's tensor, and a second run
    from the same tensor started elsewhere; with K >= 2 it never did."""

    @rim.program
    def bump(s, x):
        x.add_(1.0)
        return rim.solve("s", s + x)

    m = rim.Machine(bump, solve=lambda v: v * 2)
    for interpreter in (rim.SMC(particles=rows), rim.Gibbs(chains=rows, burn_in=0, samples=1)):
        x0 = torch.zeros(3, 2)
        first = m.run(interpreter, torch.zeros(3, 2), x0)
        again = m.run(interpreter, torch.zeros(3, 2), x0)
        assert torch.equal(x0, torch.zeros(3, 2)), interpreter
        values = first.values if isinstance(first, rim.SMCResult) else first.state
        repeat = again.values if isinstance(again, rim.SMCResult) else again.state
        assert torch.equal(values, torch.full((3, rows, 2), 2.0))
        assert torch.equal(repeat, values)


@pytest.mark.parametrize("rows", [1, 3])
def test_one_particles_input_row_updated_in_place_with_one_problem_changes_only_that_row(rows):
    """With one problem the repeated inputs were a stride-0 view of the caller's tensor, so
    ``x[0].add_(1)`` changed the caller's tensor and every particle's input at once; with two
    problems it changed that particle's row only."""

    @rim.program
    def bump_first(s, x):
        x[0].add_(1.0)
        return rim.solve("s", s + x)

    m = rim.Machine(bump_first, solve=lambda v: v)
    for interpreter in (rim.SMC(particles=rows), rim.Gibbs(chains=rows, burn_in=0, samples=1)):
        x0 = torch.zeros(1, 2)
        out = m.run(interpreter, torch.zeros(1, 2), x0)
        assert torch.equal(x0, torch.zeros(1, 2)), interpreter
        values = out.values if isinstance(out, rim.SMCResult) else out.state
        expected = torch.zeros(1, rows, 2)
        expected[0, 0] = 1.0  # only the first particle's (chain's) input moved
        assert torch.equal(values.reshape(1, rows, 2), expected), interpreter


class _Starts(torch.nn.Module):
    """A handler whose (N, 1) buffer of starting points is returned as the site's value."""

    def __init__(self, rows):
        super().__init__()
        self.register_buffer("starts", torch.arange(float(rows))[:, None])

    def forward(self, x):
        return self.starts


@pytest.mark.parametrize("kind", ["requires-grad leaf", "handler buffer"])
def test_a_site_value_on_parameter_memory_is_particle_state(kind):
    """A handler may return a tensor on memory the run treats as no particle's: a leaf that
    requires grad (``z.requires_grad_()``, as a gradient-based proposal makes it) or its own
    buffer. That value was left out of resampling, so the program's copy of it stayed on the
    old particles while its twin (a plain copy through a site) moved. Now it is copied into
    particle memory: the twin ends equal to it, and the buffer is never re-indexed."""
    problems, k = 2, 8
    starts = _Starts(problems * k)

    def init(x):  # the draw of a gradient-based proposal, handed back as a leaf
        return (x + torch.randn_like(x)).requires_grad_(True)

    @rim.program
    def walk(x):
        z = rim.solve("init", x)
        twin = rim.solve("twin", z)
        for _ in range(3):
            rim.reweight("w", rim.solve("step", twin), twin)
        return z, twin

    m = rim.Machine(
        walk,
        solve={
            "init": starts if kind == "handler buffer" else init,
            "twin": torch.clone,
            "step": lambda t: t + 0.0,
        },
        reweight=lambda c, p: rim.Weighted(c, -3.0 * c.detach()[:, 0] ** 2),
    )
    torch.manual_seed(0)
    res = m.run(rim.SMC(particles=k, resample="always"), torch.zeros(problems, 1))
    z, twin = res.values
    assert not torch.equal(res.ancestors, torch.arange(k).expand(problems, k))  # it resampled
    assert torch.equal(z.detach(), twin)
    assert torch.equal(starts.starts, torch.arange(float(problems * k))[:, None])


def test_a_0_dim_input_updated_in_place_is_the_runs_copy():
    """A 0-dim input (shared by every row: a step counter, a temperature) was handed to the
    program as the caller's own tensor, so a program that counted in it (``t.add_(1)``)
    changed the caller's tensor and a second run from it started elsewhere."""

    @rim.program
    def count(s, t):
        t.add_(1.0)
        return rim.solve("s", s + t)

    m = rim.Machine(count, solve=lambda v: v)
    for interpreter in (rim.SMC(particles=3), rim.Gibbs(chains=3, burn_in=0, samples=1)):
        t0 = torch.tensor(0.0)
        first = m.run(interpreter, torch.zeros(2), t0)
        again = m.run(interpreter, torch.zeros(2), t0)
        assert t0.item() == 0.0, interpreter
        values = first.values if isinstance(first, rim.SMCResult) else first.state
        repeat = again.values if isinstance(again, rim.SMCResult) else again.state
        assert torch.equal(values, torch.ones(2, 3)) and torch.equal(repeat, values)


def test_an_impossible_particles_nan_value_does_not_poison_the_estimate():
    """A particle marked impossible (log-weight -inf) because its value is undefined (log z of
    a z <= 0) has weight 0 and must count nothing: 0 * NaN made the estimate of a problem that
    did not fail NaN, under SMC and Gibbs alike. Oracle: z ~ N(0, 1) given z > 0 has
    E[log z] = -(Euler's gamma + log 2) / 2."""
    exact = -(0.5772156649015329 + math.log(2.0)) / 2

    @rim.program
    def positive(x):
        z = rim.solve("z", x)
        v = rim.generate("v", z.log())
        return rim.reweight("ok", v, v, z)

    m = rim.Machine(
        positive,
        solve=lambda x: Normal(torch.zeros_like(x), 1.0),
        generate=lambda v: v,
        reweight=lambda c, p, z: rim.Weighted(c, torch.where(z > 0, 0.0, -math.inf)),
    )
    torch.manual_seed(0)
    res = m.run(rim.SMC(particles=20000, resample="never"), torch.zeros(2))
    assert not res.failed.any() and torch.allclose(
        res.estimate(), torch.full((2,), exact), atol=0.05
    )
    gibbs = m.run(rim.Gibbs(chains=5000, burn_in=0, samples=4), torch.zeros(2))
    assert not gibbs.failed.any()
    assert torch.allclose(gibbs.estimate("v"), torch.full((2,), exact), atol=0.05)
    # A failed problem's estimate stays NaN.
    none = rim.Machine(
        positive,
        solve=lambda x: Normal(torch.zeros_like(x), 1.0),
        generate=lambda v: v,
        reweight=lambda c, p, z: rim.Weighted(c, torch.full_like(z, -math.inf)),
    )
    assert none.run(rim.SMC(particles=4), torch.zeros(2)).estimate().isnan().all()


def test_a_log_weight_broadcast_to_rows_by_rows_is_refused_not_summed():
    """A (rows, 1) state scored against a (rows,) observation broadcasts to (rows, rows):
    its sum over the second dim weighs each particle by every other row's data. It used to be
    accepted, with log Z off by four orders of magnitude (-22074 against the Kalman filter's
    -5.88 on a 4-step chain); the right shape matches the filter."""
    ys = torch.tensor([[0.5, -0.3, 1.2, 0.7], [1.0, 0.0, -1.0, 0.5]])

    @rim.program
    def chain(x, obs):
        for t in range(obs.shape[-1]):
            x = rim.reweight("x", rim.solve("x", x), x, obs[..., t])
        return x

    def run(weight, interpreter=None):
        m = rim.Machine(chain, solve=lambda x: Normal(x, 1.0), reweight={"x": weight})
        return m.run(interpreter or rim.SMC(particles=4000), torch.zeros(2, 1), ys)

    slip = lambda c, p, o: rim.Weighted(c, Normal(c, 1.0).log_prob(o))  # noqa: E731
    for interpreter in (rim.SMC(particles=8), rim.Gibbs(chains=8, burn_in=0, samples=1)):
        with pytest.raises(rim.SiteShapeError, match=r"reweight site 'x': a log-weight of shape "
                           r"\((16|8), \1\) where \(\1,\) was expected.*broadcast"):  # fmt: skip
            run(slip, interpreter)
    res = run(lambda c, p, o: rim.Weighted(c, Normal(c.squeeze(-1), 1.0).log_prob(o)))
    exact, _, _ = kalman_1d(ys, a=1.0, q=1.0, r=1.0, m0=0.0, p0=0.0)
    assert torch.allclose(res.log_evidence.double(), exact, atol=0.1)
    kept = run(lambda c, p, o: rim.Weighted(c, Normal(c, 1.0).log_prob(o[:, None])))  # (rows, 1)
    assert torch.allclose(kept.log_evidence.double(), exact, atol=0.1)


def test_an_observed_sample_sites_log_prob_may_keep_event_dims_but_not_broadcast_rows():
    o = torch.tensor([0.3, -0.4])

    def run(model, x, particles=4000):
        return rim.Machine(rim.program(model), solve=lambda x: Normal(x, 1.0)).run(
            rim.SMC(particles=particles), x, o
        )

    def per_dim(x, o):  # (rows, 3) against an observation (rows, 3): three event dims, summed
        x = rim.solve("x", x)
        pyro.sample("o", pdist.Normal(x, 1.0), obs=o[:, None].expand(-1, 3))
        return x

    res = run(per_dim, torch.zeros(2, 3))
    exact = 3 * Normal(0.0, math.sqrt(2.0)).log_prob(o)
    assert torch.allclose(res.log_evidence, exact, atol=0.1)

    def shared(x, o):  # one observation shared by every row: the batch shape is the rows'
        x = rim.solve("x", x)
        pyro.sample("o", pdist.Normal(x, 1.0), obs=torch.tensor([0.3, 0.3, 0.3]))
        return x

    assert run(shared, torch.zeros(2, 3)).log_evidence.isfinite().all()

    def slip(x, o):  # a (rows, 1) location against the (rows,) observation
        x = rim.solve("x", x)
        pyro.sample("o", pdist.Normal(x, 1.0), obs=o)
        return x

    with pytest.raises(rim.SiteShapeError, match=r"sample site 'o': a log-weight of shape "
                       r"\(16, 16\) where the distribution's batch shape \(16, 1\)"):  # fmt: skip
        run(slip, torch.zeros(2, 1), particles=8)
