"""The inverse L2 strength C of a logistic model, chosen by inner cross-validated log-likelihood.

A logistic conditional fitted on a few hundred rows with a fixed C = 1 can be too sure of
itself or too timid for the table at hand, and TabRIM reads its probabilities (to weigh the
evidence against the other features, and as P(Y | x)). :func:`choose_C` picks C from a grid by
the mean held-out log-likelihood of the training rows alone: stratified K-fold (fewer folds
when the rarest class has fewer rows; no folds at all, hence the grid's ``fallback``, when it
has fewer than 2), each candidate refitted per fold. Nothing here sees a test row. On more than
``max_rows`` rows the folds are drawn from a stratified ``max_rows`` of them (seeded): the
search is folds x grid fits, and a few thousand rows tell the candidates apart.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> z = rng.normal(size=(200, 5)); y = (z[:, 0] + rng.normal(0, 2, 200) > 0).astype(int)
>>> c, scores = choose_C(z, y, (0.01, 1.0, 100.0), seed=0)
>>> c in (0.01, 1.0, 100.0), sorted(scores) == [0.01, 1.0, 100.0]
(True, True)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import StratifiedKFold, train_test_split

C_GRID = (0.03, 0.1, 0.3, 1.0, 3.0)  # a decade and a half either side of sklearn's C = 1
CV_FOLDS = 3
CV_ROWS = 2000  # the rows the sklearn backend's C search reads at most (stratified, seeded)


def check_grid(grid: Sequence[float], name: str = "C grid") -> tuple[float, ...]:
    """The grid as a sorted tuple of positive floats, or a ValueError naming the problem.

    >>> check_grid([1, 0.1])
    (0.1, 1.0)
    >>> check_grid([])
    Traceback (most recent call last):
    ...
    ValueError: C grid must be one or more positive numbers, got []
    """
    try:
        values = tuple(sorted(float(c) for c in grid))
    except (TypeError, ValueError):
        values = ()
    if not values or not all(np.isfinite(c) and c > 0 for c in values):
        raise ValueError(f"{name} must be one or more positive numbers, got {list(grid)!r}")
    return values


def choose_C(
    z: np.ndarray,
    y: np.ndarray,
    grid: Sequence[float] = C_GRID,
    *,
    seed: int = 0,
    folds: int = CV_FOLDS,
    fallback: float = 1.0,
    max_rows: int | None = None,
) -> tuple[float, dict[float, float]]:
    """(C, {C: mean held-out log-likelihood per row}) of a logistic model of y on z.

    The largest mean log-likelihood wins (ties: the smaller C, the stronger prior). A class
    of y with fewer than 2 rows leaves nothing to cross-validate: ``fallback``, scores empty.
    Labels held out of a fold's training rows get the fold's smoothed floor (1e-6), so a rare
    class never makes a log-likelihood infinite.
    """
    grid = check_grid(grid)
    if max_rows is not None and len(y) > max_rows:
        _, counts = np.unique(y, return_counts=True)
        if counts.min() >= 2:  # a stratified subsample needs two rows of each class
            keep, _ = train_test_split(np.arange(len(y)), train_size=max_rows, stratify=y,
                                       random_state=seed)  # fmt: skip
            z, y = z[np.sort(keep)], y[np.sort(keep)]
    _, counts = np.unique(y, return_counts=True)
    k = int(min(folds, counts.min())) if counts.size > 1 else 0
    if k < 2:
        return float(fallback), {}
    split = StratifiedKFold(k, shuffle=True, random_state=seed)
    total = dict.fromkeys(grid, 0.0)
    for tr, va in split.split(z, y):  # folds x grid fits, not rows
        for c in grid:
            est = LogisticRegression(C=c, max_iter=2000).fit(z[tr], y[tr])
            p = np.full((len(va), int(y.max()) + 1), 1e-6)
            p[:, est.classes_] = np.maximum(est.predict_proba(z[va]), 1e-6)
            total[c] += float(np.log(p[np.arange(len(va)), y[va]]).sum())
    scores = {c: total[c] / len(y) for c in grid}
    best = max(grid, key=lambda c: (scores[c], -c))
    return best, scores
