"""Classical full conditionals: one scikit-learn model per feature, fitted once on D_train.

Each feature X_i gets a model of P(X_i | x_-i [, y]) and the target a model of P(Y | x):

- categorical X_i and the target: a multinomial classifier (``model="logistic"``: an
  L2-regularised logistic regression; ``"boosting"``: histogram gradient boosting);
- numeric X_i: a regressor with a *Gaussian predictive* N(m(x_-i), s_i^2), where the residual
  std s_i is estimated from out-of-fold predictions (in-sample residuals of a flexible model
  are too small, which would make the chain overconfident). A Gaussian is the simplest
  predictive with an exact ``log_prob`` (needed to fold a point-mass emission, see
  ``models/tabular/emission.py``) and cheap batched sampling; quantile bins would capture skew but
  their density is piecewise and the bin count a new knob, not worth it on ~200 rows.

Inputs are one-hot codes of every categorical (all V_j codes, so states holding a category
unseen in D_train still encode), standardised numerics, and y one-hot when conditioning on y;
missing training inputs are imputed with the column's mode / median, training rows whose
X_i is missing are left out of X_i's model. The logistic / ridge models predict in torch from
their coefficients: one matrix product per feature per sweep over all rows x chains.

>>> import numpy as np, torch
>>> from rimppl.tabrim.data.table import Table
>>> rng = np.random.default_rng(0)
>>> a = rng.integers(0, 2, 60); b = a + rng.normal(0, 0.3, 60)
>>> t = Table(("a", "b"), ("categorical", "numeric"), (("0", "1"), None),
...           np.c_[a, b], a, "y", ("n", "p"))
>>> fitted = SklearnBackend().fit(t)
>>> x = torch.tensor([[0.0, 1.1], [1.0, -0.1]])
>>> fitted.feature_conditional(x, 0, torch.tensor([1, 0])).probs.shape
torch.Size([2, 2])
>>> fitted.target_probs(x).sum(-1)
tensor([1., 1.])
"""

from __future__ import annotations

import numpy as np
import torch

from rimppl.models.tabular.extras import require

require("sklearn", "tabular", "the 'sklearn' conditional backend")

from sklearn.ensemble import (  # noqa: E402
    HistGradientBoostingClassifier,
    HistGradientBoostingRegressor,
)
from sklearn.linear_model import LogisticRegression, Ridge  # noqa: E402
from sklearn.model_selection import KFold, cross_val_predict  # noqa: E402
from torch import Tensor  # noqa: E402
from torch.distributions import Distribution, Normal  # noqa: E402

from rimppl.tabrim.data.table import CATEGORICAL, Table  # noqa: E402

from .base import (  # noqa: E402
    TableConditionals,
    check_feature,
    check_state,
    check_y,
    column_fill,
    expand_columns,
    require_fitted_table,
    smoothed_categorical,
)

MODELS = ("logistic", "boosting")


def make_backend(**options) -> SklearnBackend:
    return SklearnBackend(**options)


class SklearnBackend:
    """Per-feature scikit-learn conditionals (see the module docstring).

    Args:
        model: "logistic" (logistic regression + ridge, the default: calibrated and stable on
            a few hundred rows) or "boosting" (histogram gradient boosting).
        C: inverse L2 strength of the logistic models; alpha: ridge strength.
        condition_on_y: fit P(X_i | x_-i, y) (the paper's form) or P(X_i | x_-i).
        smoothing: probability floor alpha / V mixed into every categorical conditional.
        seed: for the out-of-fold split and boosting.
    """

    name = "sklearn"

    def __init__(
        self,
        model: str = "logistic",
        *,
        C: float = 1.0,
        alpha: float = 1.0,
        condition_on_y: bool = True,
        smoothing: float = 1e-3,
        seed: int = 0,
    ):
        if model not in MODELS:
            raise ValueError(f"SklearnBackend(model={model!r}): choose one of {MODELS}")
        if C <= 0 or alpha <= 0 or not 0 <= smoothing < 1:
            raise ValueError("SklearnBackend: C and alpha must be > 0 and smoothing in [0, 1)")
        self.model, self.C, self.alpha = model, C, alpha
        self.condition_on_y, self.smoothing, self.seed = condition_on_y, smoothing, seed

    def fit(self, table: Table, progress=None) -> SklearnConditionals:
        require_fitted_table(table, "SklearnBackend")
        return SklearnConditionals(self, table, progress)


class Encoder:
    """Chain states (N, F) [+ y] -> design matrix (N, K): one-hot codes, standardised numerics."""

    def __init__(self, table: Table, n_classes: int):
        self.kinds = list(table.kinds)
        self.card = table.cardinalities().tolist()
        self.n_classes = n_classes
        num = [j for j, k in enumerate(self.kinds) if k != CATEGORICAL]
        x = table.x[:, num]
        self.mean = np.zeros(len(self.kinds))
        self.std = np.ones(len(self.kinds))
        self.mean[num] = np.nanmean(x, 0) if num else 0.0
        self.std[num] = np.maximum(np.nanstd(x, 0), 1e-6) if num else 1.0
        # columns of each feature's block in the design matrix; y's block last
        widths = [v if k == CATEGORICAL else 1 for k, v in zip(self.kinds, self.card, strict=True)]
        edges = np.cumsum([0] + widths + [n_classes])
        self.blocks = [np.arange(edges[j], edges[j + 1]) for j in range(len(widths) + 1)]
        self.width = int(edges[-1])

    def columns(self, drop: int | None, with_y: bool) -> Tensor:
        """Indices of the design columns seen by a model of feature ``drop`` (None: target)."""
        keep = [b for j, b in enumerate(self.blocks[:-1]) if j != drop]
        if with_y:
            keep.append(self.blocks[-1])
        return torch.as_tensor(np.concatenate(keep), dtype=torch.long)

    def __call__(self, x: Tensor, y: Tensor | None) -> Tensor:
        """(N, F) states, (N,) y or None -> (N, K) float design (y block zero without y)."""
        parts = []
        for j, kind in enumerate(self.kinds):  # a loop over features, not rows
            if kind == CATEGORICAL:
                code = x[:, j].long().clamp(0, self.card[j] - 1)
                parts.append(torch.nn.functional.one_hot(code, self.card[j]).to(x.dtype))
            else:
                parts.append(((x[:, j] - self.mean[j]) / self.std[j])[:, None])
        if y is None:
            parts.append(x.new_zeros(x.shape[0], self.n_classes))
        else:
            parts.append(torch.nn.functional.one_hot(y.long(), self.n_classes).to(x.dtype))
        return torch.cat(parts, 1)


class _Head:
    """One fitted conditional: predicts class probabilities (N, V) or (mean, std) from Z."""

    def __init__(self, cols: Tensor, est, seen: np.ndarray | None, scale: float = 0.0):
        self.cols, self.est, self.scale = cols, est, scale
        self.seen = None if seen is None else torch.as_tensor(seen, dtype=torch.long)
        self.linear = isinstance(est, (LogisticRegression, Ridge))
        if self.linear:
            self.w = torch.as_tensor(np.atleast_2d(est.coef_), dtype=torch.float32)  # (K', D)
            self.b = torch.as_tensor(np.atleast_1d(est.intercept_), dtype=torch.float32)

    def raw(self, z: Tensor) -> Tensor:
        z = z[:, self.cols]
        if self.linear:
            return z @ self.w.to(z.dtype).T + self.b.to(z.dtype)  # (N, K')
        z_np = z.detach().cpu().double().numpy()
        out = self.est.predict_proba(z_np) if self.seen is not None else self.est.predict(z_np)
        return torch.as_tensor(out, dtype=z.dtype, device=z.device)

    def probs(self, z: Tensor, v: int) -> Tensor:
        """(N, v) probabilities over all codes (unseen codes 0 before smoothing)."""
        if self.est is None:  # a single class in D_train
            return expand_columns(z.new_ones(z.shape[0], 1), self.seen, v)
        out = self.raw(z)
        if self.linear:
            if out.shape[1] == 1:  # sklearn's binary logistic: one logit for the second class
                out = torch.cat([torch.zeros_like(out), out], 1)
            out = torch.softmax(out, -1)
        return expand_columns(out, self.seen, v)

    def normal(self, z: Tensor) -> tuple[Tensor, Tensor]:
        loc = self.raw(z).reshape(-1)
        return loc, torch.full_like(loc, self.scale)


class SklearnConditionals(TableConditionals):
    """The fitted conditionals of :class:`SklearnBackend` (a FittedConditionals)."""

    def __init__(self, backend: SklearnBackend, table: Table, progress=None):
        super().__init__(backend, table)
        self.encoder = Encoder(table, self.n_classes)
        fill = column_fill(table)
        x = np.where(np.isnan(table.x), fill, table.x)  # imputed inputs (N, F)
        z = self.encoder(torch.as_tensor(x), torch.as_tensor(table.y)).numpy()
        f = len(self.kinds)
        self.heads = []
        for i in range(f):  # one model per feature: the fit's long part, so told one by one
            self.heads.append(self._fit_feature(backend, table, z, i))
            if progress is not None:
                progress(i + 1, f + 1)
        cols = self.encoder.columns(None, with_y=False)
        est, seen = self._classifier(backend, z[:, cols.numpy()], table.y)
        self.target_head = _Head(cols, est, seen)
        if progress is not None:
            progress(f + 1, f + 1)

    def _fit_feature(self, backend: SklearnBackend, table: Table, z: np.ndarray, i: int) -> _Head:
        cols = self.encoder.columns(i, with_y=backend.condition_on_y)
        rows = ~np.isnan(table.x[:, i])
        zi, target = z[rows][:, cols.numpy()], table.x[rows, i]
        if self.kinds[i] == CATEGORICAL:
            est, seen = self._classifier(backend, zi, target.astype(np.int64))
            return _Head(cols, est, seen)
        if backend.model == "logistic":
            est = Ridge(alpha=backend.alpha)
        else:
            est = HistGradientBoostingRegressor(max_iter=100, random_state=backend.seed)
        folds = KFold(min(5, len(target)), shuffle=True, random_state=backend.seed)
        oof = cross_val_predict(est, zi, target, cv=folds)
        scale = float(np.sqrt(np.mean((target - oof) ** 2)))
        est.fit(zi, target)
        return _Head(cols, est, None, scale=max(scale, 1e-6))

    @staticmethod
    def _classifier(backend: SklearnBackend, z: np.ndarray, target: np.ndarray):
        seen = np.unique(target)
        if seen.size == 1:
            return None, seen
        if backend.model == "logistic":
            est = LogisticRegression(C=backend.C, max_iter=2000)
        else:
            est = HistGradientBoostingClassifier(max_iter=100, random_state=backend.seed)
        return est.fit(z, target), seen

    def feature_conditional(self, x: Tensor, i: int, y: Tensor | None) -> Distribution:
        """P(X_i | x_-i [, y]): Categorical (N, V_i) or Normal (N,) (see module docstring)."""
        check_state(x, len(self.kinds), "SklearnConditionals.feature_conditional")
        check_feature(i, len(self.kinds), "SklearnConditionals.feature_conditional")
        check_y(self, y, x.shape[0], "SklearnConditionals.feature_conditional")
        z = self.encoder(x, y if self.conditions_on_y else None)
        head = self.heads[i]
        if self.kinds[i] == CATEGORICAL:
            return smoothed_categorical(head.probs(z, self.cardinalities[i]), self.smoothing)
        return Normal(*head.normal(z))

    def target_probs(self, x: Tensor) -> Tensor:
        """(N, C) P(Y | x)."""
        check_state(x, len(self.kinds), "SklearnConditionals.target_probs")
        z = self.encoder(x, None)
        return self.target_head.probs(z, self.n_classes)
