"""TabRIM against exact answers: a Bayesian-network backend whose conditionals are exactly
consistent, P(Y | e) by enumeration as the oracle, both forms; EM for the noise rate; and the
whole pipeline on the real Cleveland file with the sklearn backend."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.distributions import Categorical

import rimppl as rim
from rimppl.models.tabular.emission import Emission
from rimppl.programs import tabrim
from rimppl.tabrim.data.table import Table, corrupt, stratified_split
from rimppl.tabrim.machine import (
    EvidenceError,
    direct_predict,
    estimate_rate,
    tabrim_machine,
    tabrim_predict,
    tabrim_states,
)

# X1 -> X2, (X1, X2) -> X3, Y | (X2, X3); X3 has three values so the channel's V matters.
P_X1 = torch.tensor([0.7, 0.3])
P_X2 = torch.tensor([[0.8, 0.2], [0.2, 0.8]])  # [x1, x2]
P_X3 = torch.tensor(
    [[[0.8, 0.1, 0.1], [0.3, 0.3, 0.4]], [[0.4, 0.4, 0.2], [0.05, 0.15, 0.8]]]
)  # [x1, x2, x3]
P_Y1 = torch.tensor([[0.05, 0.3, 0.6], [0.4, 0.7, 0.95]])  # P(Y = 1 | x2, x3)
CARD = [2, 2, 3]
STATES = torch.tensor(list(itertools.product(*[range(v) for v in CARD])))  # (12, 3)
RATE = 0.3
NAN = float("nan")


def log_p_x(x: torch.Tensor) -> torch.Tensor:
    x1, x2, x3 = x.long().unbind(-1)
    return P_X1[x1].log() + P_X2[x1, x2].log() + P_X3[x1, x2, x3].log()


def p_y1(x: torch.Tensor) -> torch.Tensor:
    return P_Y1[x[..., 1].long(), x[..., 2].long()]


class NetworkConditionals:
    """Exact full conditionals of the network, with or without y (a FittedConditionals)."""

    kinds = ["categorical"] * 3
    cardinalities = CARD
    n_classes = 2

    def __init__(self, conditions_on_y: bool):
        self.conditions_on_y = conditions_on_y

    def feature_conditional(self, x, i, y):
        v = CARD[i]
        every = x[:, None, :].repeat(1, v, 1)  # (N, V, 3): x with x_i = 0..V-1
        every[:, :, i] = torch.arange(v, dtype=x.dtype)
        logits = log_p_x(every)
        if y is not None:
            p = p_y1(every)
            logits = logits + torch.where(y[:, None] == 1, p, 1 - p).log()
        return Categorical(logits=logits)

    def target_probs(self, x):
        p = p_y1(x)
        return torch.stack([1 - p, p], -1)


EMISSION = Emission(["categorical"] * 3, CARD, RATE)
EVIDENCE = torch.tensor(
    [[1, 0, 2], [0, 0, 0], [1, 1, 1], [0, 1, NAN], [NAN, NAN, 2]], dtype=torch.float32
)


def exact_posterior_y(e: torch.Tensor) -> torch.Tensor:
    x = STATES[None].expand(len(e), -1, -1).float()  # (B, 12, 3)
    lw = log_p_x(x) + EMISSION.log_likelihood(
        x.reshape(-1, 3), e.repeat_interleave(len(STATES), 0)
    ).reshape(len(e), -1)
    return (torch.softmax(lw, -1) * p_y1(x)).sum(-1)


@pytest.mark.parametrize("form", ["folded", "weighted"])
@pytest.mark.parametrize("with_y", [True, False], ids=["y-in-chain", "y-free"])
def test_both_forms_converge_to_the_enumerated_posterior(form, with_y):
    torch.manual_seed(0)
    fill = torch.zeros(3)
    probs, res = tabrim_predict(
        NetworkConditionals(with_y), EMISSION, EVIDENCE, fill=fill, form=form, chains=3000,
        burn_in=5, samples=10,
    )  # fmt: skip
    exact = exact_posterior_y(EVIDENCE)
    assert probs.shape == (5, 2)
    assert torch.allclose(probs.sum(-1), torch.ones(5), atol=1e-5)
    assert torch.allclose(probs[:, 1], exact, atol=0.015), (probs[:, 1], exact)
    if form == "folded":
        assert torch.equal(res.log_weights, torch.zeros_like(res.log_weights))
    else:
        assert (res.ess < 3000 * 10).all()  # below the kept states: the weights vary


def test_noisy_evidence_moves_the_answer_and_direct_does_not_reason():
    # the chain's answer differs from P(Y | e) read off the noisy row as if it were clean
    direct = direct_predict(NetworkConditionals(True), EVIDENCE, fill=torch.zeros(3))[:, 1]
    exact = exact_posterior_y(EVIDENCE)
    assert (direct[:3] - exact[:3]).abs().max() > 0.05


def sample_network(n: int, seed: int) -> Table:
    g = torch.Generator().manual_seed(seed)
    x1 = torch.multinomial(P_X1, n, replacement=True, generator=g)
    x2 = torch.multinomial(P_X2[x1], 1, generator=g)[:, 0]
    x3 = torch.multinomial(P_X3[x1, x2], 1, generator=g)[:, 0]
    x = torch.stack([x1, x2, x3], -1)
    y = (torch.rand(n, generator=g) < p_y1(x)).long()
    cats = tuple(tuple(str(k) for k in range(v)) for v in CARD)
    return Table(("x1", "x2", "x3"), ("categorical",) * 3, cats, x.numpy(), y.numpy(), "y", "ny")


def test_em_recovers_the_replacement_rate():
    torch.manual_seed(0)
    table = sample_network(3000, seed=1)
    noisy, _ = corrupt(table, RATE, rng=2)
    rate = estimate_rate(NetworkConditionals(True), table, noisy, iters=8, chains=2)
    assert abs(rate - RATE) < 0.08, rate


def test_machine_checks_its_inputs():
    with pytest.raises(ValueError, match="form"):
        tabrim_machine(NetworkConditionals(True), EMISSION, "sideways")
    other = Emission(["categorical", "categorical", "numeric"], [2, 2, 0], 0.2, width=[1, 1, 1],
                     bandwidth=[1, 1, 1])  # fmt: skip
    with pytest.raises(ValueError, match="disagree on kinds"):
        tabrim_machine(NetworkConditionals(True), other)
    with pytest.raises(ValueError, match=r"evidence must be \(N, 3\)"):
        tabrim_predict(NetworkConditionals(True), EMISSION, torch.zeros(2, 4), fill=torch.zeros(3))


def test_the_program_is_exported_and_one_sweep():
    m = tabrim_machine(NetworkConditionals(True), EMISSION)
    assert m.program is rim.program(tabrim) or m.program.__name__ == tabrim.__name__
    res = m.run(
        rim.Gibbs(chains=2, burn_in=0, samples=1),
        (EVIDENCE.nan_to_num(), torch.zeros(5, dtype=torch.long)),
        EVIDENCE,
    )
    x, y = res.state
    assert x.shape == (5, 2, 3) and y.shape == (5, 2)


CLEVELAND = Path(__file__).resolve().parents[2] / "shared" / "data" / "uci-heart-disease"


@pytest.mark.skipif(
    not (CLEVELAND / "processed.cleveland.data").is_file(),
    reason=f"needs {CLEVELAND / 'processed.cleveland.data'} (the UCI Cleveland file)",
)
def test_cleveland_end_to_end_with_sklearn():
    from sklearn.metrics import roc_auc_score

    from rimppl.models.tabular.conditionals import get_backend
    from rimppl.tabrim.data.uci import load_cleveland

    torch.manual_seed(0)
    train, test = stratified_split(load_cleveland(CLEVELAND), 0.25, seed=0)
    fitted = get_backend("sklearn").fit(train)
    clean = direct_predict(fitted, test.x, fill=train)[:, 1].numpy()
    assert roc_auc_score(test.y, clean) > 0.75
    noisy, _ = corrupt(test, 0.25, rng=0, domain=train.domain())
    from rimppl.tabrim.machine import DegenerateWeightsError

    emission = Emission.from_table(train, 0.25)
    with pytest.raises(DegenerateWeightsError, match=r"median ESS \d\.\d of 20 kept states"):
        tabrim_predict(fitted, emission, noisy, fill=train, form="weighted", chains=1)
    for form in ("folded", "weighted"):
        probs, _ = tabrim_predict(fitted, emission, noisy, fill=train, form=form, min_ess=0)
        assert probs.shape == (len(test), 2) and torch.isfinite(probs).all()
        assert torch.allclose(probs.sum(-1), torch.ones(len(test)), atol=1e-5)
        assert roc_auc_score(test.y, probs[:, 1].numpy()) > 0.6
    assert math.isfinite(float(np.mean(clean)))


@pytest.mark.parametrize(
    "value, problem",
    [
        (99.0, r"feature 'x3': 99 is not a code .*0\.\.2 of 3 categories"),
        (-1.0, r"feature 'x3': -1 is not a code"),
        (1.5, r"feature 'x3': 1\.5 is not a code"),
        (float("inf"), r"feature 'x3': inf is not a code"),
    ],
)
def test_evidence_outside_the_domain_is_refused_naming_the_feature(value, problem):
    from rimppl.tabrim.machine import EvidenceError

    fitted = NetworkConditionals(True)
    fitted.features = ["x1", "x2", "x3"]
    e = EVIDENCE.clone()
    e[2, 2] = value
    for call in (
        lambda: tabrim_predict(fitted, EMISSION, e, fill=torch.zeros(3)),
        lambda: direct_predict(fitted, e, fill=torch.zeros(3)),
    ):
        with pytest.raises(EvidenceError, match=problem) as info:
            call()
        assert "row 2" in str(info.value) and "NaN" in str(info.value)
    # the codes of the domain and NaN stay allowed: code 2 is not what 99 was clamped to
    probs, _ = tabrim_predict(fitted, EMISSION, EVIDENCE, fill=torch.zeros(3), chains=8, seed=0)
    assert torch.isfinite(probs).all()


def test_infinite_numeric_evidence_is_refused():
    from types import SimpleNamespace

    from rimppl.tabrim.machine import EvidenceError, as_evidence

    fitted = SimpleNamespace(kinds=["numeric"], cardinalities=[0], features=["chol"])
    assert torch.isnan(as_evidence([[float("nan")]], fitted)).all()  # missing stays allowed
    assert as_evidence([[-3.5]], fitted).item() == -3.5  # any finite number is a value
    with pytest.raises(EvidenceError, match="feature 'chol': -inf is not a finite number"):
        as_evidence([[float("-inf")]], fitted)


def test_seeded_chains_are_reproducible_and_leave_the_global_stream_alone():
    fitted = NetworkConditionals(True)
    run = lambda seed: tabrim_predict(  # noqa: E731
        fitted, EMISSION, EVIDENCE, fill=torch.zeros(3), chains=3, seed=seed
    )[0]
    torch.manual_seed(123)
    before = torch.get_rng_state()
    a, b, c = run(7), run(7), run(8)
    assert torch.equal(torch.get_rng_state(), before)  # forked, not consumed
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_direct_prediction_keeps_missing_cells_for_backends_that_read_nan():
    class Recorder(NetworkConditionals):
        accepts_missing = True

        def target_probs(self, x):
            self.seen = x.clone()
            return torch.full((len(x), 2), 0.5)

    fitted = Recorder(True)
    direct_predict(fitted, EVIDENCE, fill=torch.zeros(3))
    assert torch.equal(fitted.seen.isnan(), EVIDENCE.isnan())  # NaN reaches the model
    direct_predict(fitted, EVIDENCE, fill=torch.zeros(3), keep_missing=False)
    assert not fitted.seen.isnan().any()
    torch.testing.assert_close(fitted.seen, EVIDENCE.nan_to_num(0.0))


def test_weighted_runs_below_min_ess_are_refused_and_min_ess_zero_accepts():
    from rimppl.tabrim.machine import DegenerateWeightsError

    fitted = NetworkConditionals(True)
    opts = dict(fill=torch.zeros(3), form="weighted", chains=4, seed=0)
    probs, res = tabrim_predict(fitted, EMISSION, EVIDENCE, min_ess=0, **opts)
    assert torch.isfinite(probs).all() and (res.ess > 1).all()
    ess = float(res.ess.median())
    with pytest.raises(DegenerateWeightsError, match="use the folded form"):
        tabrim_predict(fitted, EMISSION, EVIDENCE, min_ess=ess + 1e-3, **opts)
    tabrim_predict(fitted, EMISSION, EVIDENCE, min_ess=ess - 1e-3, **opts)  # same seed: passes
    # the folded form has no weights to collapse: min_ess does not apply
    tabrim_predict(fitted, EMISSION, EVIDENCE, fill=torch.zeros(3), chains=2, min_ess=1e9)


def test_kept_states_are_the_draws_whose_mean_p_y_is_tabrims_estimate():
    fitted = NetworkConditionals(True)
    opts = dict(fill=torch.zeros(3), chains=3, burn_in=2, samples=4)
    states = tabrim_states(fitted, EMISSION, EVIDENCE, seed=5, **opts)
    assert states.shape == (4, len(EVIDENCE), 3, 3)  # (kept sweeps, rows, chains, features)
    assert ((states >= 0) & (states < torch.tensor(CARD))).all() and not states.isnan().any()
    per_draw = [fitted.target_probs(states[s, :, c]) for s in range(4) for c in range(3)]
    probs, _ = tabrim_predict(fitted, EMISSION, EVIDENCE, seed=5, **opts)
    torch.testing.assert_close(torch.stack(per_draw).mean(0), probs)
    again, other = (tabrim_states(fitted, EMISSION, EVIDENCE, seed=k, **opts) for k in (5, 6))
    assert torch.equal(again, states) and not torch.equal(other, states)


def test_kept_states_are_distributed_as_the_enumerated_posterior():
    fitted = NetworkConditionals(True)
    e = EVIDENCE[:3]
    states = tabrim_states(fitted, EMISSION, e, fill=torch.zeros(3), chains=6000, burn_in=3,
                           samples=1, seed=0)[0]  # fmt: skip
    code = (states.long() * torch.tensor([6, 3, 1])).sum(-1)  # (B, C) index into STATES
    freq = torch.stack([torch.bincount(c, minlength=len(STATES)) for c in code]).float() / 6000
    x = STATES[None].expand(len(e), -1, -1).float()
    lw = log_p_x(x) + EMISSION.log_likelihood(
        x.reshape(-1, 3), e.repeat_interleave(len(STATES), 0)
    ).reshape(len(e), -1)
    # y is in the chain: its x-marginal is P(X | e) all the same
    torch.testing.assert_close(freq, torch.softmax(lw, -1), atol=0.025, rtol=0)


def test_kept_states_refuse_rows_of_the_wrong_width():
    with pytest.raises(EvidenceError, match=r"evidence must be \(N, 3\) noisy rows, got shape"):
        tabrim_states(NetworkConditionals(True), EMISSION, torch.zeros(2, 4), fill=torch.zeros(3))
