"""Full conditionals from the in-project PFN (models/tabular/pfn.py), used in context.

Every conditional is one in-context classification task on D_train:

- the target: P(Y | x), the PFN with the features as inputs and y as labels;
- a categorical X_i: the PFN with the other features (and y, when conditioning on y, as one
  more categorical input) as inputs and X_i's codes as labels. Codes seen in D_train are
  relabelled 0..K-1; when more than ``max_classes`` codes are seen, neighbouring codes are
  merged into ``max_classes`` groups (the Ljubljana codes are ordered intervals, so neighbours
  are similar) and a group's probability is shared by its codes in proportion to their
  training counts. The result is expanded to all V_i codes and floored (``smoothing``);
- a numeric X_i: the same, with X_i cut into up to ``n_bins`` quantile bins of its training
  values, and a *piecewise-uniform* density (a mixture of uniforms over the bins, the PFN's
  bin probabilities as weights). The outer bins reach ``margin`` x the range beyond the
  observed min / max; values beyond them are scored as at the nearest edge, so log_prob is
  finite everywhere (test values outside D_train's range occur).

The training rows of each conditional are encoded once (the first time it is asked for) and
cached; every later query (each Gibbs sweep, all rows x chains at once) only runs the query
rows through the network, attending to the cached training rows. Training rows where X_i is
missing are left out of X_i's context; missing inputs stay NaN (the PFN has a missing marker).

>>> import numpy as np, torch
>>> from rimppl.tabrim.data.table import Table
>>> from rimppl.models.tabular.pfn import PFN, PFNConfig
>>> rng = np.random.default_rng(0)
>>> a = rng.integers(0, 2, 40); b = a + rng.normal(0, 0.3, 40)
>>> t = Table(("a", "b"), ("categorical", "numeric"), (("0", "1"), None),
...           np.c_[a, b], a, "y", ("n", "p"))
>>> tiny = PFN(PFNConfig(d_model=16, n_heads=2, n_layers=1, d_ff=32))
>>> fitted = PFNBackend(model=tiny).fit(t)
>>> x = torch.tensor([[0.0, 1.1], [1.0, -0.1]])
>>> fitted.feature_conditional(x, 0, torch.tensor([1, 0])).probs.shape
torch.Size([2, 2])
>>> d = fitted.feature_conditional(x, 1, torch.tensor([1, 0]))
>>> d.sample().shape, bool(torch.isfinite(d.log_prob(x[:, 1])).all())
(torch.Size([2]), True)
>>> p = fitted.target_probs(x)
>>> p.shape, bool(torch.allclose(p.sum(-1), torch.ones(2)))
(torch.Size([2, 2]), True)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch.distributions import Categorical, Distribution, MixtureSameFamily, Uniform

from rimppl.models.tabular.pfn import PFN, Context, load_pfn
from rimppl.tabrim.data.table import CATEGORICAL, Table

from .base import (
    TableConditionals,
    check_feature,
    check_state,
    check_y,
    require_fitted_table,
    smoothed_categorical,
)


def make_backend(**options) -> PFNBackend:
    return PFNBackend(**options)


class PFNBackend:
    """In-context conditionals from a pretrained :class:`~rimppl.models.tabular.pfn.PFN`.

    Args:
        checkpoint: safetensors file (default: the shipped ``models/checkpoints/pfn``).
        model: a PFN to use instead of loading one (tests, experiments).
        condition_on_y: P(X_i | x_-i, y) (the paper's form) or P(X_i | x_-i).
        n_bins: quantile bins of a numeric feature (at most the model's max_classes).
        smoothing: probability floor alpha / V mixed into every categorical conditional.
        margin: how far the outer numeric bins reach beyond the training range (x range).
        chunk: query rows per forward pass (bounds memory for many rows x chains).
    """

    name = "pfn"

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        *,
        model: PFN | None = None,
        condition_on_y: bool = True,
        n_bins: int = 10,
        smoothing: float = 1e-3,
        margin: float = 0.1,
        chunk: int = 2048,
    ):
        self.model = (model if model is not None else load_pfn(checkpoint)[0]).eval()
        max_classes = self.model.cfg.max_classes
        if not 2 <= n_bins <= max_classes or not 0 <= smoothing < 1 or margin < 0:
            raise ValueError(
                f"PFNBackend: n_bins must be in 2..{max_classes}, smoothing in [0, 1), margin >= 0"
            )
        self.condition_on_y, self.n_bins = condition_on_y, n_bins
        self.smoothing, self.margin, self.chunk = smoothing, margin, chunk

    def fit(self, table: Table, progress=None) -> PFNConditionals:
        require_fitted_table(table, "PFNBackend")
        if len(table.classes) > self.model.cfg.max_classes:
            raise ValueError(
                f"PFNBackend.fit: {len(table.classes)} target classes, but the PFN predicts at "
                f"most {self.model.cfg.max_classes}"
            )
        fitted = PFNConditionals(self, table)  # in-context: nothing to fit, contexts cached
        if progress is not None:
            progress(1, 1)
        return fitted


@dataclass
class _Task:
    """One conditional's cached context and how to read its labels back as X_i / Y."""

    ctx: Context
    columns: np.ndarray  # which state columns are inputs
    with_y: bool
    group: Tensor | None = None  # categorical: (K, V) P(code | label), rows sum to 1
    edges: Tensor | None = None  # numeric: (K + 1,) bin edges


class PFNConditionals(TableConditionals):
    """The fitted conditionals of :class:`PFNBackend` (a FittedConditionals)."""

    accepts_missing = True  # NaN query cells get the missing marker, as in the context

    def __init__(self, backend: PFNBackend, table: Table):
        super().__init__(backend, table)
        self.backend, self.table = backend, table
        self._tasks: dict[int | None, _Task] = {}

    def feature_conditional(self, x: Tensor, i: int, y: Tensor | None) -> Distribution:
        """P(X_i | x_-i [, y]): Categorical (N, V_i), or a piecewise-uniform mixture (N,)."""
        where = "PFNConditionals.feature_conditional"
        check_state(x, len(self.kinds), where)
        check_feature(i, len(self.kinds), where)
        check_y(self, y, x.shape[0], where)
        task = self._task(i)
        probs = self._query(task, x, y)  # (N, K)
        if self.kinds[i] == CATEGORICAL:
            return smoothed_categorical(probs @ task.group.to(probs), self.backend.smoothing)
        lo, hi = task.edges[:-1].to(probs), task.edges[1:].to(probs)
        bins = Uniform(lo.expand_as(probs), hi.expand_as(probs), validate_args=False)
        return PiecewiseUniform(Categorical(probs=probs), bins, validate_args=False)

    def target_probs(self, x: Tensor) -> Tensor:
        """(N, C) P(Y | x)."""
        check_state(x, len(self.kinds), "PFNConditionals.target_probs")
        return self._query(self._task(None), x, None)

    def _task(self, i: int | None) -> _Task:
        """The cached context of feature i's conditional (None: the target's), built once."""
        if i not in self._tasks:
            self._tasks[i] = self._fit_target() if i is None else self._fit_feature(i)
        return self._tasks[i]

    def _fit_target(self) -> _Task:
        t = self.table
        columns = np.arange(t.n_features)
        return _Task(self._encode(t.x, t.y, self.n_classes), columns, with_y=False)

    def _fit_feature(self, i: int) -> _Task:
        t = self.table
        rows = ~np.isnan(t.x[:, i])
        columns = np.delete(np.arange(t.n_features), i)
        inputs = t.x[rows][:, columns]
        with_y = self.conditions_on_y
        if with_y:
            inputs = np.c_[inputs, t.y[rows]]
        value = t.x[rows, i]
        if self.kinds[i] == CATEGORICAL:
            max_labels = self.backend.model.cfg.max_classes
            labels, group = _code_groups(value.astype(np.int64), self.cardinalities[i], max_labels)
            ctx = self._encode(inputs, labels, group.shape[0])
            return _Task(ctx, columns, with_y, group=group)
        labels, edges = _quantile_bins(value, self.backend.n_bins, self.backend.margin)
        return _Task(self._encode(inputs, labels, len(edges) - 1), columns, with_y, edges=edges)

    def _encode(self, inputs: np.ndarray, labels: np.ndarray, k: int) -> Context:
        x = torch.as_tensor(inputs, dtype=torch.float32)[None]  # (1, N_train, F')
        y = torch.as_tensor(labels, dtype=torch.long)[None]
        with torch.no_grad():
            return self.backend.model.fit(x, y, max(k, 2))

    def _query(self, task: _Task, x: Tensor, y: Tensor | None) -> Tensor:
        """(N, K) label probabilities of the query rows x (N, F) [, y (N,)]."""
        inputs = x[:, torch.as_tensor(task.columns, dtype=torch.long)].float()
        if task.with_y:
            inputs = torch.cat([inputs, y.float()[:, None]], 1)
        k = int(task.ctx.n_classes.max())
        out = []
        with torch.no_grad():
            for part in inputs.split(self.backend.chunk):  # bounds memory, not a row loop
                out.append(self.backend.model.predict(task.ctx, part[None])[0])
        probs = torch.cat(out) if out else inputs.new_zeros(0, k)
        return probs[:, : self._n_labels(task)].to(x.dtype)

    @staticmethod
    def _n_labels(task: _Task) -> int:
        if task.group is not None:
            return task.group.shape[0]
        if task.edges is not None:
            return len(task.edges) - 1
        return int(task.ctx.n_classes.max())


class PiecewiseUniform(MixtureSameFamily):
    """A mixture of uniforms over bins whose log_prob stays finite outside the bins.

    A value beyond the outer edges (a test value outside D_train's widened range) is scored as
    if at the nearest edge, so a Gibbs chain or an emission fold never meets -inf.

    >>> bins = Uniform(torch.tensor([[0.0, 1.0]]), torch.tensor([[1.0, 3.0]]), validate_args=False)
    >>> mix = Categorical(probs=torch.tensor([[0.5, 0.5]]))
    >>> d = PiecewiseUniform(mix, bins, validate_args=False)
    >>> d.log_prob(torch.tensor([0.5, 2.0, 9.0])).exp()
    tensor([0.5000, 0.2500, 0.2500])
    """

    def log_prob(self, value: Tensor) -> Tensor:
        low = self.component_distribution.low.amin(-1)
        high = self.component_distribution.high.amax(-1)
        # just inside the top edge: a Uniform's support is [low, high)
        inside = torch.minimum(torch.maximum(value, low), high - 1e-6 * (high - low))
        return super().log_prob(inside)


def _code_groups(codes: np.ndarray, v: int, max_labels: int) -> tuple[np.ndarray, Tensor]:
    """Labels (N,) of training codes and (K, V) P(code | label): seen codes, merged if many.

    >>> labels, group = _code_groups(np.array([0, 2, 2, 3]), 4, 2)
    >>> labels.tolist(), (group * 3).round().tolist()
    ([0, 0, 0, 1], [[1.0, 0.0, 2.0, 0.0], [0.0, 0.0, 0.0, 3.0]])
    """
    seen, counts = np.unique(codes, return_counts=True)
    # Contiguous groups of seen codes, as equal in size (count of codes) as possible.
    label_of_seen = np.arange(seen.size) * min(seen.size, max_labels) // seen.size
    labels = label_of_seen[np.searchsorted(seen, codes)]
    k = int(label_of_seen.max()) + 1
    group = torch.zeros(k, v)
    group[torch.as_tensor(label_of_seen), torch.as_tensor(seen)] = torch.as_tensor(
        counts, dtype=torch.float32
    )
    if k == 1:  # one seen code: the PFN needs 2 labels; the second never occurs
        group = torch.cat([group, group], 0)
    return labels, group / group.sum(1, keepdim=True)


def _quantile_bins(values: np.ndarray, n_bins: int, margin: float) -> tuple[np.ndarray, Tensor]:
    """Bin labels (N,) and edges (K + 1,) of quantile bins of values (outer ones widened).

    >>> labels, edges = _quantile_bins(np.array([0.0, 1, 2, 3]), 2, 0.0)
    >>> labels.tolist(), edges[1:].tolist()
    ([0, 0, 1, 1], [1.5, 3.000001])
    """
    edges = np.unique(np.quantile(values, np.linspace(0, 1, n_bins + 1)))
    if edges.size < 3:  # (nearly) constant: two bins around the value
        mid = edges[0] if edges.size == 1 else edges.mean()
        edges = np.array([edges[0], mid, edges[-1]])
    labels = np.clip(np.searchsorted(edges[1:-1], values, side="right"), 0, edges.size - 2)
    span = max(edges[-1] - edges[0], 1e-6)
    edges = edges.astype(np.float64)
    edges[0] -= margin * span + 1e-6  # widened so the observed min / max have density
    edges[-1] += margin * span + 1e-6
    return labels, torch.as_tensor(edges, dtype=torch.float64)
