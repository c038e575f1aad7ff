"""Simple baselines of the noisy-table protocol, on the same splits and noisy rows as TabRIM.

- ``logreg``: logistic regression on one-hot categoricals (every code of the feature's
  domain) and standardised numerics, fitted on the clean training rows; a missing cell (in
  training or test rows) is mean-imputed in the design: 0 for a standardised numeric, the
  training frequencies for a one-hot block.
- ``logreg-aug``: the same classifier fitted on the training rows plus ``copies`` noisy
  copies of them, corrupted by the protocol's own channel at the test noise level (the
  strongest simple defence against known noise: the model learns what noisy rows look like).
- ``impute-mask``: an imputation pipeline that is *told which cells were replaced*: those
  cells become missing, scikit-learn's IterativeImputer (fitted on the training rows) fills
  them, categoricals rounded to the nearest code, then ``logreg``. No deployable method knows
  the noise mask: this is a reference for what removing the noise would be worth, not a
  competitor.

Every function returns (N,) scores P(class 1) of the test rows. Binary targets only.

>>> import numpy as np
>>> from rimppl.tabrim.data.table import Table
>>> rng = np.random.default_rng(0)
>>> y = rng.integers(0, 2, 120); a = (y ^ (rng.random(120) < 0.2)).astype(float)
>>> t = Table(("a", "b"), ("categorical", "numeric"), (("0", "1"), None),
...           np.c_[a, y + rng.normal(0, 1, 120)], y, "y", ("n", "p"))
>>> p = logreg(t, t.x)
>>> p.shape, bool(((p > 0.5) == (y == 1)).mean() > 0.7)
((120,), True)
"""

from __future__ import annotations

import warnings

import numpy as np

from rimppl.models.tabular.extras import require
from rimppl.tabrim.data.table import CATEGORICAL, Table, corrupt

BASELINES = ("logreg", "logreg-aug", "impute-mask")


class Design:
    """Rows (N, F) with NaN -> design (N, K): one-hot codes, standardised numerics, imputed."""

    def __init__(self, train: Table):
        self.kinds, self.card = list(train.kinds), train.cardinalities().tolist()
        x = train.x
        num = np.array([k != CATEGORICAL for k in self.kinds])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column: mean NaN
            self.mean = np.where(num, np.nanmean(x, 0), 0.0)
            self.std = np.where(num, np.maximum(np.nanstd(x, 0), 1e-6), 1.0)
        raw = self._raw(x)
        self.fill = np.nan_to_num(np.nanmean(raw, 0)) if len(raw) else np.zeros(raw.shape[1])

    def _raw(self, x: np.ndarray) -> np.ndarray:
        blocks = []
        for j, kind in enumerate(self.kinds):  # a loop over features, not rows
            col = x[:, j]
            if kind == CATEGORICAL:
                one_hot = (col[:, None] == np.arange(self.card[j])).astype(float)
                blocks.append(np.where(np.isnan(col)[:, None], np.nan, one_hot))
            else:
                blocks.append(((col - self.mean[j]) / self.std[j])[:, None])
        return np.concatenate(blocks, 1)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        raw = self._raw(np.asarray(x, dtype=np.float64))
        return np.where(np.isnan(raw), self.fill, raw)


def _fit_logreg(design: Design, x: np.ndarray, y: np.ndarray, seed: int = 0):
    linear_model = require("sklearn.linear_model", "tabular", "the logistic-regression baseline")
    model = linear_model.LogisticRegression(C=1.0, max_iter=5000, random_state=seed)
    return model.fit(design(x), y)


def logreg(train: Table, x_test: np.ndarray) -> np.ndarray:
    """(N,) P(class 1) from logistic regression on the clean training rows."""
    design = Design(train)
    return _fit_logreg(design, train.x, train.y).predict_proba(design(x_test))[:, 1]


def logreg_augmented(
    train: Table, x_test: np.ndarray, level: float, rng: np.random.Generator, copies: int = 10
) -> np.ndarray:
    """(N,) P(class 1) from logistic regression on the training rows + noisy copies of them."""
    design = Design(train)
    if level <= 0 or copies <= 0:
        return _fit_logreg(design, train.x, train.y).predict_proba(design(x_test))[:, 1]
    stacked = np.concatenate([train.x] * copies)
    noisy, _ = corrupt(stacked, level, rng=rng, domain=train.domain())
    x = np.concatenate([train.x, noisy])
    y = np.concatenate([train.y] * (copies + 1))
    return _fit_logreg(design, x, y).predict_proba(design(x_test))[:, 1]


def impute_mask(train: Table, x_test: np.ndarray, mask: np.ndarray, seed: int = 0) -> np.ndarray:
    """(N,) P(class 1) after IterativeImputer refills the cells the noise replaced (mask)."""
    require("sklearn", "tabular", "the imputation baseline")
    from sklearn.experimental import enable_iterative_imputer  # noqa: F401
    from sklearn.impute import IterativeImputer

    observed = ~np.isnan(train.x).all(0)  # the imputer drops all-NaN columns; keep them apart
    imputer = IterativeImputer(max_iter=10, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # convergence chatter on small tables
        imputer.fit(train.x[:, observed])
        x_train, x_te = train.x.copy(), np.where(mask, np.nan, x_test)
        x_train[:, observed] = imputer.transform(train.x[:, observed])
        x_te[:, observed] = imputer.transform(x_te[:, observed])
    for j, kind in enumerate(train.kinds):  # imputed codes back onto the domain
        if kind == CATEGORICAL:
            top = train.cardinalities()[j] - 1
            for x in (x_train, x_te):
                x[:, j] = np.where(np.isnan(x[:, j]), np.nan, np.clip(np.rint(x[:, j]), 0, top))
    design = Design(train)
    return _fit_logreg(design, x_train, train.y).predict_proba(design(x_te))[:, 1]
