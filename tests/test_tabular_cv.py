"""The logistic models' C chosen by inner cross-validation (models/tabular/conditionals/cv.py)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import log_loss
from sklearn.model_selection import StratifiedKFold, cross_val_predict

from rimppl.models.tabular.conditionals import get_backend
from rimppl.models.tabular.conditionals.cv import choose_C
from rimppl.tabrim.data.table import Table

GRID = (0.01, 0.1, 1.0, 10.0)


def noisy_logistic(n: int = 90, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(n, 6))
    y = (z[:, 0] - 0.5 * z[:, 1] + rng.normal(0, 1.5, n) > 0).astype(np.int64)
    return z, y


def test_choice_equals_a_brute_force_loop_over_the_grid():
    """The oracle: sklearn's own cross_val_predict on the same folds, log_loss per C."""
    z, y = noisy_logistic()
    c, scores = choose_C(z, y, GRID, seed=3, folds=3)
    folds = StratifiedKFold(3, shuffle=True, random_state=3)
    want = {}
    for g in GRID:  # the grid, brute force
        p = cross_val_predict(LogisticRegression(C=g, max_iter=2000), z, y, cv=folds,
                              method="predict_proba")  # fmt: skip
        want[g] = -log_loss(y, p)
    assert scores.keys() == want.keys()
    assert np.allclose([scores[g] for g in GRID], [want[g] for g in GRID], rtol=1e-9)
    assert c == max(GRID, key=want.get)
    assert len(set(np.round(list(want.values()), 6))) > 1  # the grid's scores differ


def test_a_class_too_rare_to_fold_falls_back():
    z, y = noisy_logistic()
    y = np.zeros_like(y)
    y[0] = 1  # one positive row: nothing to cross-validate
    assert choose_C(z, y, GRID, fallback=0.5) == (0.5, {})


def small_table(seed: int = 0) -> Table:
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 2, 150)
    a = np.where(rng.random(150) < 0.7, y, rng.integers(0, 3, 150))
    u = y + rng.normal(0, 1.5, 150)
    return Table(("a", "u"), ("categorical", "numeric"), (("p", "q", "r"), None),
                 np.c_[a, u].astype(float), y, "y", ("n", "p"))  # fmt: skip


def test_target_C_1_is_the_first_default_bit_for_bit_and_cv_fits_the_chosen_C():
    import torch

    table = small_table()
    first = get_backend("sklearn", target_C=1.0).fit(table)
    z = first.encoder(torch.as_tensor(table.x), torch.as_tensor(table.y)).numpy()
    cols = first.target_head.cols.numpy()
    ref = LogisticRegression(C=1.0, max_iter=2000).fit(z[:, cols], table.y)  # the old target
    assert np.array_equal(first.target_head.est.coef_, ref.coef_) and first.chosen == {}
    assert np.array_equal(get_backend("sklearn", target_C=None).fit(table).target_head.est.coef_,
                          ref.coef_)  # fmt: skip
    want_target, _ = choose_C(z[:, cols], table.y, GRID, seed=0)
    want_a, _ = choose_C(z[:, first.heads[0].cols.numpy()], table.x[:, 0].astype(int), GRID)
    cv = get_backend("sklearn", C="cv", C_grid=GRID).fit(table)
    assert cv.chosen == {"C[a]": want_a, "target_C": want_target}
    assert cv.target_head.est.C == want_target and cv.heads[0].est.C == want_a
    default = get_backend("sklearn", C_grid=GRID).fit(table)  # the default: target_C="cv"
    assert default.chosen == {"target_C": want_target}
    assert np.array_equal(default.heads[0].est.coef_, first.heads[0].est.coef_)
    boosted = get_backend("sklearn", model="boosting").fit(table)
    assert boosted.chosen == {}  # boosting has no C to choose


@pytest.mark.parametrize(
    "options, match",
    [
        ({"C": "auto"}, "C must be > 0 or 'cv'"),
        ({"C": 0}, "C must be > 0 or 'cv'"),
        ({"target_C": -1}, "target_C must be None, a number > 0 or 'cv'"),
        ({"target_C": True}, "target_C must be None, a number > 0 or 'cv'"),
        ({"C_grid": []}, "C_grid must be one or more positive numbers"),
        ({"C_grid": [1, -2]}, "C_grid must be one or more positive numbers"),
    ],
)
def test_bad_C_options_fail_early(options, match):
    with pytest.raises(ValueError, match=match):
        get_backend("sklearn", **options)
