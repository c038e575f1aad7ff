"""TabPFN full conditionals (the paper's backend), offline from a local checkpoint.

One TabPFN per conditional, each fitted once on D_train with ``fit_mode="fit_with_cache"`` (the
encoded context is reused by every sweep): a ``TabPFNClassifier`` for categorical features and
the target, a ``TabPFNRegressor`` for numeric features whose bar distribution (logits over
buckets) gives samples and log-densities (:class:`BarConditional`). Inputs are the other
features (+ y as one more categorical column when conditioning on y), with the categorical
columns declared to TabPFN; missing training values are left to TabPFN (NaN is native).

Needs the optional extra (``pip install rimppl[tabpfn]``) and local checkpoints: no hub
download is ever attempted (``HF_HUB_OFFLINE=1`` is set before tabpfn is imported).

>>> import pytest
>>> _ = pytest.importorskip("tabpfn")
>>> TabPFNBackend(classifier_path="/nonexistent.ckpt")
Traceback (most recent call last):
...
FileNotFoundError: TabPFNBackend: classifier checkpoint /nonexistent.ckpt not found; ...
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch.distributions import Distribution

from rimppl.models.tabular.extras import require
from rimppl.tabrim.data.table import CATEGORICAL, Table
from rimppl.tasks.base import TaskError

from .base import (
    TableConditionals,
    check_feature,
    check_state,
    check_y,
    expand_columns,
    require_fitted_table,
    smoothed_categorical,
)

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # never reach for a model hub


def make_backend(**options) -> TabPFNBackend:
    return TabPFNBackend(**options)


def _import_tabpfn():
    return require("tabpfn", "tabpfn", "the 'tabpfn' conditional backend")


class TabPFNBackend:
    """TabPFN conditionals from local checkpoints.

    Args:
        classifier_path: a TabPFN classifier checkpoint (.ckpt); default $RIMPPL_TABPFN_CLF.
        regressor_path: a regressor checkpoint, needed only for numeric features; default
            $RIMPPL_TABPFN_REG.
        n_estimators: TabPFN's ensemble size per conditional. device: "cpu", "cuda", ...
        condition_on_y: fit P(X_i | x_-i, y) (the paper) or P(X_i | x_-i).
        smoothing: probability floor of categorical conditionals. seed: TabPFN's random_state.
    """

    name = "tabpfn"

    def __init__(
        self,
        classifier_path: str | os.PathLike | None = None,
        regressor_path: str | os.PathLike | None = None,
        *,
        n_estimators: int = 1,
        device: str = "cpu",
        condition_on_y: bool = True,
        smoothing: float = 1e-3,
        seed: int = 0,
    ):
        self.classifier_path = _checkpoint(classifier_path, "RIMPPL_TABPFN_CLF", "classifier")
        reg = regressor_path or os.environ.get("RIMPPL_TABPFN_REG")
        self.regressor_path = None if reg is None else _checkpoint(reg, "", "regressor")
        if n_estimators < 1:
            raise ValueError(f"TabPFNBackend(n_estimators={n_estimators}) must be >= 1")
        self.n_estimators, self.device, self.seed = n_estimators, device, seed
        self.condition_on_y, self.smoothing = condition_on_y, smoothing

    def fit(self, table: Table, progress=None) -> TabPFNConditionals:
        require_fitted_table(table, "TabPFNBackend")
        if self.regressor_path is None and any(k != CATEGORICAL for k in table.kinds):
            raise ValueError(
                "TabPFNBackend: this table has numeric features; pass regressor_path= (a "
                "TabPFNRegressor checkpoint) or set RIMPPL_TABPFN_REG"
            )
        return TabPFNConditionals(self, table, progress)

    def _model(self, regressor: bool, categorical: list[int]):
        tabpfn = _import_tabpfn()
        cls = tabpfn.TabPFNRegressor if regressor else tabpfn.TabPFNClassifier
        return cls(
            model_path=str(self.regressor_path if regressor else self.classifier_path),
            device=self.device,
            n_estimators=self.n_estimators,
            fit_mode="fit_with_cache",
            categorical_features_indices=categorical,
            random_state=self.seed,
        )


_SCALAR = torch.Size()


class BarConditional(Distribution):
    """A numeric conditional from TabPFN's bar distribution: (N, buckets) logits."""

    arg_constraints: dict = {}
    has_rsample = False

    def __init__(self, criterion, logits: Tensor):
        self.criterion, self.logits = criterion, logits
        super().__init__(batch_shape=logits.shape[:1], validate_args=False)

    def sample(self, sample_shape: torch.Size = _SCALAR) -> Tensor:
        if sample_shape != _SCALAR:
            raise ValueError("BarConditional.sample draws one value per row")
        return self.criterion.sample(self.logits).reshape(-1).float()

    def log_prob(self, value: Tensor) -> Tensor:
        return -self.criterion(self.logits, value.to(self.logits)).reshape(-1).float()

    @property
    def mean(self) -> Tensor:
        return self.criterion.mean(self.logits).reshape(-1).float()


class TabPFNConditionals(TableConditionals):
    """The fitted conditionals of :class:`TabPFNBackend` (a FittedConditionals)."""

    accepts_missing = True  # TabPFN reads NaN natively, in contexts and queries alike

    def __init__(self, backend: TabPFNBackend, table: Table, progress=None):
        super().__init__(backend, table)
        cat = table.categorical_indices()
        f = len(self.kinds)
        self.models, self.seen = [], []
        for i in range(f):  # one model per feature, fitted once
            others = [j for j in range(f) if j != i]
            inputs = table.x[:, others]
            cat_i = [others.index(j) for j in cat if j != i]
            if self.conditions_on_y:
                inputs = np.c_[inputs, table.y]
                cat_i.append(inputs.shape[1] - 1)
            rows = ~np.isnan(table.x[:, i])
            target = table.x[rows, i]
            regressor = self.kinds[i] != CATEGORICAL
            seen = None if regressor else np.unique(target).astype(np.int64)
            model = None
            if regressor or seen.size > 1:
                model = backend._model(regressor, cat_i)
                model.fit(inputs[rows], target if regressor else target.astype(np.int64))
            self.models.append(model)
            self.seen.append(seen)
            if progress is not None:
                progress(i + 1, f + 1)
        self.target_model = backend._model(False, cat).fit(table.x, table.y)
        self.target_seen = np.asarray(self.target_model.classes_, dtype=np.int64)
        if progress is not None:
            progress(f + 1, f + 1)

    def _inputs(self, x: Tensor, i: int, y: Tensor | None) -> np.ndarray:
        keep = [j for j in range(len(self.kinds)) if j != i]
        out = x[:, keep].detach().cpu().double().numpy()
        if self.conditions_on_y:
            out = np.c_[out, y.detach().cpu().numpy()]
        return out

    def feature_conditional(self, x: Tensor, i: int, y: Tensor | None) -> Distribution:
        """P(X_i | x_-i [, y]): Categorical (N, V_i) or a BarConditional (N,)."""
        check_state(x, len(self.kinds), "TabPFNConditionals.feature_conditional")
        check_feature(i, len(self.kinds), "TabPFNConditionals.feature_conditional")
        check_y(self, y, x.shape[0], "TabPFNConditionals.feature_conditional")
        model, inputs = self.models[i], self._inputs(x, i, y)
        if self.kinds[i] != CATEGORICAL:
            out = model.predict(inputs, output_type="full")
            return BarConditional(out["criterion"], out["logits"])
        seen = torch.as_tensor(self.seen[i])
        if model is None:
            probs = x.new_ones(x.shape[0], 1)
        else:
            probs = torch.as_tensor(model.predict_proba(inputs), dtype=x.dtype)
            seen = torch.as_tensor(np.asarray(model.classes_, dtype=np.int64))
        probs = expand_columns(probs, seen, self.cardinalities[i])
        return smoothed_categorical(probs, self.smoothing)

    def target_probs(self, x: Tensor) -> Tensor:
        """(N, C) P(Y | x)."""
        check_state(x, len(self.kinds), "TabPFNConditionals.target_probs")
        probs = self.target_model.predict_proba(x.detach().cpu().double().numpy())
        probs = torch.as_tensor(probs, dtype=x.dtype, device=x.device)
        return expand_columns(probs, torch.as_tensor(self.target_seen), self.n_classes)


def _checkpoint(path, env: str, what: str) -> Path:
    path = path or (os.environ.get(env) if env else None)
    if path is None:
        raise TaskError(
            f"TabPFNBackend needs a local {what} checkpoint: pass {what}_path= or set ${env} "
            "(no hub download is attempted)"
        )
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"TabPFNBackend: {what} checkpoint {path} not found; pass the path of a local "
            "TabPFN .ckpt file (no hub download is attempted)"
        )
    return path
