"""Build and run TabRIM: a fitted conditional backend + an emission model + a form.

``form="folded"`` (default) folds the emission into each feature's conditional (no weights:
every kept sweep counts fully; numerics exactly via a point mass at e_i); ``form="weighted"``
samples the conditionals as they are and weighs each kept state by P(e | x) (the paper's
Reweighter; numerics through a smoothed kernel). Both target P(X | e) and estimate
P(Y | e) = E[P(Y | x, D_train) | e].

>>> import numpy as np, torch
>>> from rimppl.tabrim.data.table import Table
>>> from rimppl.models.tabular.conditionals import get_backend
>>> from rimppl.models.tabular.emission import Emission
>>> rng = np.random.default_rng(0)
>>> y = rng.integers(0, 2, 80); a = (y ^ (rng.random(80) < 0.1)).astype(float)
>>> t = Table(("a", "b"), ("categorical",) * 2, (("0", "1"),) * 2, np.c_[a, a], y, "y", ("n", "p"))
>>> fitted = get_backend("sklearn").fit(t)
>>> probs, _ = tabrim_predict(fitted, Emission.from_table(t, 0.25), torch.tensor([[1.0, 1.0]]),
...                           fill=t, chains=50)
>>> probs.shape, bool(probs[0, 1] > 0.5)
(torch.Size([1, 2]), True)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor
from torch.distributions import Categorical

import rimppl as rim
from rimppl.models.tabular.conditionals.base import FittedConditionals, column_fill
from rimppl.models.tabular.emission import Emission
from rimppl.programs.tabrim import tabrim
from rimppl.seeding import seeded
from rimppl.tabrim.data.table import CATEGORICAL, Table
from rimppl.tasks.base import TaskError

FORMS = ("folded", "weighted")
# The chains of a prediction: 8 chains x 20 kept sweeps after 10 burn-in sweeps per row, 4x
# the sweeps of the first default (LEGACY_GIBBS: 4 chains, 5 burn-in, 10 kept). At 20 seeds
# per table it was ahead of direct on all 10 suite tables and of the noise-augmented LR on 5
# (behind on none; the first default 8 / 2 / 0 and 3 / 5 / 2): benchmarks/tabrim_gap.py.
CHAINS, BURN_IN, SAMPLES = 8, 10, 20
LEGACY_GIBBS = {"chains": 4, "burn_in": 5, "samples": 10}
EM_ITERS, EM_CHAINS, EM_BURN_IN = 5, 4, 5  # estimate_rate's defaults
EM_SWEEPS = EM_ITERS * (EM_BURN_IN + 1)  # the Gibbs sweeps of one estimate_rate by default
Progress = Callable[[int, int], None]  # (done, total), e.g. sweeps


def tabrim_machine(
    fitted: FittedConditionals,
    emission: Emission,
    form: str = "folded",
    on_sweep: Callable[[], None] | None = None,
    value: Callable[[Tensor], Tensor] | None = None,
) -> rim.Machine:
    """The TabRIM Machine: the ``tabrim`` program with the backend's and emission's handlers.

    ``on_sweep`` is called after each sweep (the program's generate site ends every sweep).
    ``value(x)`` is what the generate site gives of each state x (N, F): by default the
    estimand P(Y | x, D_train), ``fitted.target_probs``; :func:`tabrim_states` keeps x itself.
    """
    if form not in FORMS:
        raise TaskError(f"tabrim_machine(form={form!r}): choose one of {FORMS}")
    if list(emission.kinds) != list(fitted.kinds):
        raise TaskError("tabrim_machine: the emission and the conditionals disagree on kinds")

    def solve_y(x: Tensor, y: Tensor) -> Tensor | Categorical:
        if not fitted.conditions_on_y:
            return y  # P(X_i | x_-i): y plays no part in the chain
        return Categorical(probs=fitted.target_probs(x))

    def solve_x(x: Tensor, i: int, y: Tensor, e: Tensor):
        conditional = fitted.feature_conditional(x, i, y if fitted.conditions_on_y else None)
        if form == "folded":
            return emission.fold(conditional, e[:, i], i)
        return conditional

    def generate(x: Tensor) -> Tensor:
        probs = fitted.target_probs(x) if value is None else value(x)
        if on_sweep is not None:
            on_sweep()
        return probs

    reweight = emission.reweight if form == "weighted" else None
    return rim.Machine(
        tabrim, solve={"y": solve_y, "x": solve_x}, reweight=reweight, generate=generate
    )


class EvidenceError(TaskError):
    """Noisy rows that do not fit the fitted table: a code outside a feature's domain, inf."""


class DegenerateWeightsError(TaskError):
    """The weighted form's importance weights collapsed onto a few kept states."""


def fill_vector(fill: Table | np.ndarray | Tensor, n_features: int) -> Tensor:
    """(F,) values that replace missing evidence in the initial state (mode / median)."""
    v = column_fill(fill) if isinstance(fill, Table) else torch.as_tensor(fill)
    v = torch.as_tensor(v, dtype=torch.float32)
    if v.shape != (n_features,) or v.isnan().any():
        raise TaskError(f"fill must be a Table or {n_features} finite values, got {tuple(v.shape)}")
    return v


def initial_state(e: Tensor, fill: Tensor) -> tuple[Tensor, Tensor]:
    """Chains start at the evidence, missing cells filled; y starts at 0 (resampled first)."""
    x = torch.where(e.isnan(), fill.to(e), e)
    return x, torch.zeros(e.shape[0], dtype=torch.long, device=e.device)


def as_evidence(e: Tensor | np.ndarray, fitted: FittedConditionals) -> Tensor:
    """(N, F) float evidence, checked against the fitted table's schema (NaN = missing).

    A categorical code must be one of the feature's codes 0..V-1 and a numeric value finite:
    anything else (code 99 of a 3-category feature, -1, 1.5, +inf) is refused with an
    :class:`EvidenceError` naming the feature, rather than silently clamped into the domain.

    >>> from types import SimpleNamespace
    >>> fitted = SimpleNamespace(kinds=["categorical", "numeric"], cardinalities=[3, 0],
    ...                          features=["cp", "age"])
    >>> as_evidence([[2.0, float("nan")]], fitted)
    tensor([[2., nan]])
    >>> as_evidence([[99.0, 40.0]], fitted)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rimppl.tabrim.machine.EvidenceError: evidence row 0, feature 'cp': 99 is not a code of ...
    """
    kinds, card = list(fitted.kinds), list(fitted.cardinalities)
    f = len(kinds)
    names = list(getattr(fitted, "features", None) or [f"#{i}" for i in range(f)])
    e = torch.as_tensor(np.asarray(e, dtype=np.float32) if not isinstance(e, Tensor) else e)
    e = e.float()
    if e.dim() != 2 or e.shape[1] != f:
        raise EvidenceError(f"evidence must be (N, {f}) noisy rows, got shape {tuple(e.shape)}")
    categorical = torch.tensor([k == CATEGORICAL for k in kinds], device=e.device)
    v = torch.tensor(card, dtype=e.dtype, device=e.device)
    observed = ~e.isnan()
    bad_code = categorical & observed & ((e != e.round()) | (e < 0) | (e >= v))
    bad_value = observed & e.isinf()
    bad = bad_code | bad_value
    if bad.any():
        row, col = (int(i) for i in bad.nonzero()[0])
        value = float(e[row, col])
        if categorical[col]:
            problem = (
                f"{value:g} is not a code of this categorical feature (codes 0..{card[col] - 1} "
                f"of {card[col]} categories)"
            )
        else:
            problem = f"{value:g} is not a finite number"
        raise EvidenceError(
            f"evidence row {row}, feature {names[col]!r}: {problem}; write a missing value "
            f"as NaN ({int(bad.sum())} such cell(s) in all)"
        )
    return e


def tabrim_predict(
    fitted: FittedConditionals,
    emission: Emission,
    e: Tensor | np.ndarray,
    *,
    fill: Table | np.ndarray | Tensor,
    form: str = "folded",
    chains: int = CHAINS,
    burn_in: int = BURN_IN,
    samples: int = SAMPLES,
    seed: int | None = None,
    resample: str = "never",
    ess_threshold: float = 0.5,
    min_ess: float = 5.0,
    progress: Progress | None = None,
) -> tuple[Tensor, rim.GibbsResult]:
    """(B, C) P(Y | e) for noisy rows e (B, F), all rows x chains in one batch; the result.

    ``seed`` makes the chains reproducible (the global torch RNG is forked, seeded and left as
    it was); None draws from the global stream. ``resample`` / ``ess_threshold``: the Gibbs
    interpreter's resampling of the weighted form's chains between kept sweeps (an SMC
    sampler; the folded form has no weights, so nothing to resample). ``progress(done, total)``
    is told each finished sweep of the ``burn_in + samples``.

    The weighted form samples P(X) and weighs by P(e | x): with many features and a peaked
    channel almost all the weight falls on one or two kept states (benchmarks/tabrim_chains.py
    measures it), and the estimate can be worse than no denoising at all. So a weighted run
    whose median ESS over rows is below ``min_ess`` raises :class:`DegenerateWeightsError`;
    ``min_ess=0`` accepts any weights (to measure them).
    """
    f = len(fitted.kinds)
    e = as_evidence(e, fitted)
    sweeps, done = burn_in + samples, [0]

    def on_sweep() -> None:
        done[0] += 1
        progress(done[0], sweeps)

    machine = tabrim_machine(fitted, emission, form, on_sweep if progress else None)
    gibbs = rim.Gibbs(
        chains=chains,
        burn_in=burn_in,
        samples=samples,
        resample=resample if form == "weighted" else "never",
        ess_threshold=ess_threshold,
    )
    with seeded(seed, e.device):
        res = machine.run(gibbs, initial_state(e, fill_vector(fill, f)), e)
    if form == "weighted" and len(e) and float(res.ess.median()) < min_ess:
        kept = chains * samples
        raise DegenerateWeightsError(
            f"the weighted form's importance weights are degenerate: median ESS "
            f"{float(res.ess.median()):.1f} of {kept} kept states per row (below min_ess="
            f"{min_ess:g}); use the folded form (exact, no weights), or accept them with "
            "min_ess=0 (--min-ess 0)"
        )
    return res.estimate("y"), res


def tabrim_states(
    fitted: FittedConditionals,
    emission: Emission,
    e: Tensor | np.ndarray,
    *,
    fill: Table | np.ndarray | Tensor,
    chains: int = CHAINS,
    burn_in: int = BURN_IN,
    samples: int = SAMPLES,
    seed: int | None = None,
) -> Tensor:
    """(S, B, C, F) the kept states of the folded chain: S kept sweeps of C chains per row.

    The chain's draws from P(X | e), for whatever reads draws rather than P(Y | x) (a target
    model fitted on denoised rows, posterior-mean features: benchmarks/tabrim_gap.py). The
    generate site draws no random numbers, so with the same ``seed`` these are the states
    whose P(Y | x) :func:`tabrim_predict` averages: its estimate is the plain mean of
    ``fitted.target_probs`` over them. Folded form only (every kept state counts fully; the
    weighted form's states would need their weights).
    """
    f = len(fitted.kinds)
    e = as_evidence(e, fitted)
    machine = tabrim_machine(fitted, emission, "folded", value=lambda x: x.clone())
    gibbs = rim.Gibbs(chains=chains, burn_in=burn_in, samples=samples)
    with seeded(seed, e.device):
        res = machine.run(gibbs, initial_state(e, fill_vector(fill, f)), e)
    return res.samples["y"]


def direct_predict(
    fitted: FittedConditionals,
    e: Tensor | np.ndarray,
    *,
    fill: Table | np.ndarray | Tensor,
    keep_missing: bool | None = None,
) -> Tensor:
    """(B, C) the baseline: P(Y | e, D_train) straight from the noisy row.

    Missing cells stay NaN for a backend that reads NaN as its training contexts do
    (``accepts_missing``: the PFN, TabPFN), so query rows and training rows are treated alike;
    otherwise (or with ``keep_missing=False``) they are filled as the training inputs were.
    """
    f = len(fitted.kinds)
    e = as_evidence(e, fitted)
    if keep_missing is None:
        keep_missing = bool(getattr(fitted, "accepts_missing", False))
    if keep_missing:
        return fitted.target_probs(e)
    x, _ = initial_state(e, fill_vector(fill, f))
    return fitted.target_probs(x)


def estimate_rate(
    fitted: FittedConditionals,
    train: Table,
    e: Tensor | np.ndarray,
    *,
    init: float = 0.1,
    iters: int = EM_ITERS,
    chains: int = EM_CHAINS,
    burn_in: int = EM_BURN_IN,
    seed: int | None = None,
    progress: Progress | None = None,
) -> float:
    """The replacement rate of unlabelled noisy rows e by Monte-Carlo EM (no labels used).

    E-step: run the folded chain under the current rate and average, over the final states
    and all observed cells, the posterior probability that a cell was replaced
    (:meth:`Emission.replaced_probability`). M-step: the rate is that average. Works on the
    test rows themselves (transductive) or on a held-out noisy validation split.
    ``progress(done, total)`` is told each finished sweep of the ``iters * (burn_in + 1)``.
    """
    f = len(fitted.kinds)
    e = as_evidence(e, fitted)
    rate = float(init)
    for it in range(iters):  # EM iterations, each one batched chain run
        emission = Emission.from_table(train, rate)
        run_seed = None if seed is None else seed + it
        told = None if progress is None else (lambda k, n, it=it: progress(it * n + k, iters * n))
        _, res = tabrim_predict(
            fitted,
            emission,
            e,
            fill=train,
            chains=chains,
            burn_in=burn_in,
            samples=1,
            seed=run_seed,
            progress=told,
        )
        x = res.state[0]  # (B, C, F)
        p = emission.replaced_probability(x.reshape(-1, f), e.repeat_interleave(chains, 0))
        rate = float(p.nanmean().clamp(1e-3, 0.999))
    return rate
