"""Ridge regressions of many targets on column subsets of one design, from one Gram matrix.

The sklearn backend models each numeric feature X_i by a ridge regression on the design
without X_i's own column, plus the out-of-fold residual std (K-fold). Fitting these one
``sklearn.linear_model.Ridge`` at a time costs six fits per feature of mostly scikit-learn's
per-call overhead (8 of 36 s of a 1000 x 50 seed). A ridge fit on centred data is the linear
solve (Zc' Zc + alpha I) w = Zc' tc; every feature with the same training rows shares Zc' Zc
of the whole design, so per fold there is one Gram matrix and one small solve per feature.
The numbers are sklearn's ``Ridge(alpha)`` (intercept unpenalised, fitted by centring; the
same K folds as ``cross_val_predict`` with ``KFold``), to rounding.

>>> import numpy as np
>>> from sklearn.linear_model import Ridge
>>> rng = np.random.default_rng(0)
>>> z = rng.normal(size=(30, 4)); t = z @ [1.0, 2.0, 0.0, -1.0] + 3.0
>>> coef, icpt = ridge([z], [t], [np.array([0, 1, 3])], alpha=1.0)[0]
>>> ref = Ridge(alpha=1.0).fit(z[:, [0, 1, 3]], t)
>>> bool(np.allclose(coef, ref.coef_) and np.isclose(icpt, ref.intercept_))
True
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def ridge(
    designs: Sequence[np.ndarray],
    targets: Sequence[np.ndarray],
    columns: Sequence[np.ndarray],
    alpha: float,
) -> list[tuple[np.ndarray, float]]:
    """(coef, intercept) of each target on its columns of its design; designs that are the
    same object share one Gram matrix (pass the same array for targets with the same rows)."""
    out, grams = [], {}
    for z, t, cols in zip(designs, targets, columns, strict=True):  # targets, not rows
        if id(z) not in grams:
            mean = z.mean(0)
            zc = z - mean
            grams[id(z)] = (mean, zc, zc.T @ zc)
        mean, zc, gram = grams[id(z)]
        tc = t - t.mean()
        a = gram[np.ix_(cols, cols)] + alpha * np.eye(len(cols))
        coef = np.linalg.solve(a, zc[:, cols].T @ tc)
        out.append((coef, float(t.mean() - mean[cols] @ coef)))
    return out


def out_of_fold_scale(
    z: np.ndarray,
    targets: Sequence[np.ndarray],
    columns: Sequence[np.ndarray],
    alpha: float,
    folds,
) -> list[float]:
    """Each target's root-mean-square out-of-fold residual over the splits of ``folds`` (a
    scikit-learn splitter, e.g. ``KFold``): the same rows for every target."""
    sq = [np.zeros(len(z)) for _ in targets]
    for tr, va in folds.split(z):  # folds, each one Gram matrix for every target
        fits = ridge([z[tr]] * len(targets), [t[tr] for t in targets], columns, alpha)
        for k, ((coef, icpt), t, cols) in enumerate(zip(fits, targets, columns, strict=True)):
            sq[k][va] = (t[va] - z[va][:, cols] @ coef - icpt) ** 2
    return [float(np.sqrt(s.mean())) for s in sq]


class LinearFit:
    """A fitted linear model as the sklearn backend's heads read it: ``coef_``, ``intercept_``.

    >>> LinearFit(np.array([2.0]), 1.0).predict(np.array([[3.0]])).tolist()
    [7.0]
    """

    def __init__(self, coef: np.ndarray, intercept: float):
        self.coef_, self.intercept_ = np.asarray(coef, dtype=np.float64), float(intercept)

    def predict(self, z: np.ndarray) -> np.ndarray:
        return z @ self.coef_ + self.intercept_
