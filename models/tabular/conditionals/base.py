"""The interface between TabRIM and a family of in-context / fitted conditional models.

A :class:`ConditionalBackend` (sklearn, TabPFN, the in-project PFN) is *fitted once* on the
training context D_train; the :class:`FittedConditionals` it returns answers every query of a
Gibbs chain, batched over all rows x chains:

- ``feature_conditional(x, i, y)``: P(X_i | x_-i [, y], D_train) as a torch Distribution
  over N rows: a ``Categorical`` over the V_i codes of a categorical feature, and for a numeric
  feature any distribution with ``.sample()`` and ``.log_prob()`` (a Normal, a bar
  distribution, ...);
- ``target_probs(x)``: (N, C) P(Y | x, D_train).

How y enters the chain (the paper writes P(X_i | x_-i, y, D_train)): a fitted model with
``conditions_on_y = True`` needs the chain's current y (N,) and TabRIM keeps y in the chain
state, resampling it from ``target_probs`` each sweep (Gibbs over (X, Y), whose X-marginal is
P(X | D_train)); with ``conditions_on_y = False`` the conditionals are P(X_i | x_-i) and y is
ignored (pass None). Either way the estimand is the Rao-Blackwellised P(Y | x), not the sampled
y.

States are float tensors (N, F): categorical codes as floats, numerics as values; chain states
never hold NaN (missing evidence is a latent feature like any other).

>>> import torch
>>> from rimppl.models.tabular.conditionals.base import check_state
>>> check_state(torch.zeros(4, 3), 3, "demo")
>>> check_state(torch.zeros(4, 2), 3, "demo")
Traceback (most recent call last):
...
ValueError: demo: x must be a float tensor (N, 3) of chain states, got shape (4, 2)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np
from torch import Tensor
from torch.distributions import Categorical, Distribution

from rimppl.tabrim.data.table import CATEGORICAL, Table
from rimppl.tasks.base import TaskError


@runtime_checkable
class FittedConditionals(Protocol):
    """Conditionals of one training context (see the module docstring)."""

    kinds: list[str]  # "categorical" / "numeric" per feature, from the training Table
    cardinalities: list[int]  # V_i per feature (0 for numerics)
    n_classes: int  # C, number of target classes
    conditions_on_y: bool  # whether feature_conditional needs the chain's y

    def feature_conditional(self, x: Tensor, i: int, y: Tensor | None) -> Distribution:
        """P(X_i | x_-i [, y], D_train) for x (N, F) and y (N,) long or None; batch shape (N,)."""
        ...

    def target_probs(self, x: Tensor) -> Tensor:
        """(N, C) P(Y | x, D_train) for x (N, F)."""
        ...


@runtime_checkable
class ConditionalBackend(Protocol):
    """A model family; ``fit`` is called once per training context."""

    name: str

    def fit(
        self, table: Table, progress: Callable[[int, int], None] | None = None
    ) -> FittedConditionals:
        """Fit all conditionals on D_train (its features and target); ``progress(done,
        total)``, when given, is told each conditional fitted (a long fit shows it moving)."""
        ...


class TableConditionals:
    """What every backend's fitted conditionals record about D_train (base of the three).

    ``backend`` supplies ``condition_on_y`` and ``smoothing``; ``table`` the schema (feature
    names too, so errors about a row's evidence can name the feature). ``accepts_missing``:
    whether ``target_probs`` reads NaN cells as missing, the way the training context does
    (False: the caller fills them as the training inputs were filled).
    """

    accepts_missing = False

    def __init__(self, backend, table: Table):
        self.features = list(table.features)
        self.kinds = list(table.kinds)
        self.cardinalities = table.cardinalities().tolist()
        self.n_classes = len(table.classes)
        self.conditions_on_y = backend.condition_on_y
        self.smoothing = backend.smoothing


def check_state(x: Tensor, n_features: int, where: str) -> None:
    """Fail early, naming the caller, unless x is a float (N, n_features) tensor."""
    if not isinstance(x, Tensor) or x.dim() != 2 or x.shape[1] != n_features:
        got = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(
            f"{where}: x must be a float tensor (N, {n_features}) of chain states, got shape {got}"
        )
    if not x.is_floating_point():
        raise ValueError(f"{where}: x must be floating point (codes as floats), got {x.dtype}")


def check_feature(i: int, n_features: int, where: str) -> None:
    if not 0 <= i < n_features:
        raise IndexError(f"{where}: feature index {i} out of range 0..{n_features - 1}")


def check_y(fitted: FittedConditionals, y: Tensor | None, n: int, where: str) -> None:
    """Conditioning on y must be consistent with how the model was fitted."""
    if fitted.conditions_on_y and (y is None or y.shape != (n,)):
        got = None if y is None else tuple(y.shape)
        raise ValueError(
            f"{where}: these conditionals were fitted as P(X_i | x_-i, y): pass the chain's y "
            f"as a long tensor ({n},), got {got} (or fit with condition_on_y=False)"
        )


def require_fitted_table(table: Table, where: str) -> None:
    """A training context needs rows of every class it is to predict."""
    if not isinstance(table, Table):
        raise TypeError(f"{where}.fit needs a rimppl.tabrim.data.Table, got {type(table).__name__}")
    counts = np.bincount(table.y, minlength=len(table.classes))
    if len(table) < 2 or (counts == 0).any():
        raise ValueError(
            f"{where}.fit: the training table needs at least one row of every class, got "
            f"{table.class_counts()}"
        )


def smoothed_categorical(probs: Tensor, alpha: float) -> Categorical:
    """Categorical over the last dim with a floor: (1 - alpha) p + alpha / V.

    A category never seen in D_train still gets a little mass, so a chain can always move and
    a folded conditional never has all-zero mass.

    >>> import torch
    >>> smoothed_categorical(torch.tensor([[1.0, 0.0]]), 0.1).probs
    tensor([[0.9500, 0.0500]])
    """
    v = probs.shape[-1]
    # no argument check: a mixture with a floor is a distribution by construction, and the
    # check was a measurable part of a Gibbs sweep on large tables
    return Categorical(probs=(1 - alpha) * probs + alpha / v, validate_args=False)


def expand_columns(probs: Tensor, seen: Tensor, v: int) -> Tensor:
    """(N, K) probabilities over the K seen codes -> (N, V) over all V codes (zeros elsewhere).

    >>> import torch
    >>> expand_columns(torch.tensor([[0.3, 0.7]]), torch.tensor([0, 2]), 3)
    tensor([[0.3000, 0.0000, 0.7000]])
    """
    out = probs.new_zeros(probs.shape[0], v)
    out[:, seen] = probs
    return out


def column_fill(table: Table) -> np.ndarray:
    """(F,) a typical value per feature: the mode of a categorical, the median of a numeric.

    Used to start chains where evidence is missing and to impute training inputs.

    >>> import numpy as np
    >>> t = Table(("a", "b"), ("categorical", "numeric"), (("p", "q"), None),
    ...           np.array([[1, 2.0], [1, np.nan], [0, 4.0]]), np.array([0, 1, 0]), "y", ("n", "p"))
    >>> column_fill(t).tolist()
    [1.0, 3.0]
    """
    fill = np.empty(table.n_features)
    for j, kind in enumerate(table.kinds):  # a loop over features, not rows
        col = table.x[:, j][~np.isnan(table.x[:, j])]
        if col.size == 0:
            raise TaskError(
                f"feature {table.features[j]!r} has no observed training values: drop it "
                "(Table.drop_features) or pass the fill values yourself"
            )
        if kind == CATEGORICAL:
            fill[j] = np.bincount(col.astype(np.int64)).argmax()
        else:
            fill[j] = np.median(col)
    return fill
