"""Build and run TabRIM: a fitted conditional backend + an emission model + a form.

``form="folded"`` (default) folds the emission into each feature's conditional (no weights:
every kept sweep counts fully; numerics exactly via a point mass at e_i); ``form="weighted"``
samples the conditionals as they are and weighs each kept state by P(e | x) (the paper's
Reweighter; numerics through a smoothed kernel). Both target P(X | e) and estimate
P(Y | e) = E[P(Y | x, D_train) | e].

>>> import numpy as np, torch
>>> from rimppl.tasks.tabular.table import Table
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

import numpy as np
import torch
from torch import Tensor
from torch.distributions import Categorical

import rimppl as rim
from rimppl.models.tabular.conditionals.base import FittedConditionals, column_fill
from rimppl.models.tabular.emission import Emission
from rimppl.programs.tabrim import tabrim
from rimppl.tasks.tabular.table import Table

FORMS = ("folded", "weighted")


def tabrim_machine(
    fitted: FittedConditionals, emission: Emission, form: str = "folded"
) -> rim.Machine:
    """The TabRIM Machine: the ``tabrim`` program with the backend's and emission's handlers."""
    if form not in FORMS:
        raise ValueError(f"tabrim_machine(form={form!r}): choose one of {FORMS}")
    if list(emission.kinds) != list(fitted.kinds):
        raise ValueError("tabrim_machine: the emission and the conditionals disagree on kinds")

    def solve_y(x: Tensor, y: Tensor) -> Tensor | Categorical:
        if not fitted.conditions_on_y:
            return y  # P(X_i | x_-i): y plays no part in the chain
        return Categorical(probs=fitted.target_probs(x))

    def solve_x(x: Tensor, i: int, y: Tensor, e: Tensor):
        conditional = fitted.feature_conditional(x, i, y if fitted.conditions_on_y else None)
        if form == "folded":
            return emission.fold(conditional, e[:, i], i)
        return conditional

    reweight = emission.reweight if form == "weighted" else None
    return rim.Machine(
        tabrim, solve={"y": solve_y, "x": solve_x}, reweight=reweight, generate=fitted.target_probs
    )


def fill_vector(fill: Table | np.ndarray | Tensor, n_features: int) -> Tensor:
    """(F,) values that replace missing evidence in the initial state (mode / median)."""
    v = column_fill(fill) if isinstance(fill, Table) else torch.as_tensor(fill)
    v = torch.as_tensor(v, dtype=torch.float32)
    if v.shape != (n_features,) or v.isnan().any():
        raise ValueError(f"fill must be a Table or {n_features} finite values, got {v.shape}")
    return v


def initial_state(e: Tensor, fill: Tensor) -> tuple[Tensor, Tensor]:
    """Chains start at the evidence, missing cells filled; y starts at 0 (resampled first)."""
    x = torch.where(e.isnan(), fill.to(e), e)
    return x, torch.zeros(e.shape[0], dtype=torch.long, device=e.device)


def as_evidence(e: Tensor | np.ndarray, n_features: int) -> Tensor:
    e = torch.as_tensor(e, dtype=torch.float32)
    if e.dim() != 2 or e.shape[1] != n_features:
        raise ValueError(f"evidence must be (N, {n_features}) noisy rows, got {tuple(e.shape)}")
    return e


def tabrim_predict(
    fitted: FittedConditionals,
    emission: Emission,
    e: Tensor | np.ndarray,
    *,
    fill: Table | np.ndarray | Tensor,
    form: str = "folded",
    chains: int = 1,
    burn_in: int = 5,
    samples: int = 10,
) -> tuple[Tensor, rim.GibbsResult]:
    """(B, C) P(Y | e) for noisy rows e (B, F), all rows x chains in one batch; the result."""
    f = len(fitted.kinds)
    e = as_evidence(e, f)
    machine = tabrim_machine(fitted, emission, form)
    gibbs = rim.Gibbs(chains=chains, burn_in=burn_in, samples=samples)
    res = machine.run(gibbs, initial_state(e, fill_vector(fill, f)), e)
    return res.estimate("y"), res


def direct_predict(
    fitted: FittedConditionals, e: Tensor | np.ndarray, *, fill: Table | np.ndarray | Tensor
) -> Tensor:
    """(B, C) the baseline: P(Y | e, D_train) straight from the noisy row (missing filled)."""
    f = len(fitted.kinds)
    e = as_evidence(e, f)
    x, _ = initial_state(e, fill_vector(fill, f))
    return fitted.target_probs(x)


def estimate_rate(
    fitted: FittedConditionals,
    train: Table,
    e: Tensor | np.ndarray,
    *,
    init: float = 0.1,
    iters: int = 5,
    chains: int = 4,
    burn_in: int = 5,
) -> float:
    """The replacement rate of unlabelled noisy rows e by Monte-Carlo EM (no labels used).

    E-step: run the folded chain under the current rate and average, over the final states
    and all observed cells, the posterior probability that a cell was replaced
    (:meth:`Emission.replaced_probability`). M-step: the rate is that average. Works on the
    test rows themselves (transductive) or on a held-out noisy validation split.
    """
    f = len(fitted.kinds)
    e = as_evidence(e, f)
    rate = float(init)
    for _ in range(iters):  # EM iterations, each one batched chain run
        emission = Emission.from_table(train, rate)
        _, res = tabrim_predict(
            fitted, emission, e, fill=train, chains=chains, burn_in=burn_in, samples=1
        )
        x = res.state[0]  # (B, C, F)
        p = emission.replaced_probability(x.reshape(-1, f), e.repeat_interleave(chains, 0))
        rate = float(p.nanmean().clamp(1e-3, 0.999))
    return rate
