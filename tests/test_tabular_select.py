"""TabRIM's per-table selection (rimppl.tabrim.select): direct when the conditionals carry no
information, TabRIM when the features are strongly dependent, and never a test row seen."""

from __future__ import annotations

import numpy as np
import pytest

from rimppl.models.tabular.conditionals import get_backend
from rimppl.tabrim import select
from rimppl.tabrim.data.table import Table
from rimppl.tabrim.protocol import Config, run_seed
from rimppl.tabrim.protocol.seed import split


def _binary(names, x, y):
    d = len(names)
    return Table(tuple(names), ("categorical",) * d, (("0", "1"),) * d, x, y, "y", ("n", "p"))


def independent(n, seed):
    """Six independent features, each weakly predictive: no feature tells another anything."""
    rng = np.random.default_rng(seed)
    x = rng.integers(0, 2, (n, 6)).astype(float)
    y = (rng.random(n) < 1 / (1 + np.exp(-1.2 * (x - 0.5).sum(1)))).astype(int)
    return _binary("abcdef", x, y)


def dependent(n, seed):
    """Six near-copies (5% flips) of one feature that is y with 15% flips."""
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 2, n)
    a = y ^ (rng.random(n) < 0.15)
    x = np.stack([(a ^ (rng.random(n) < 0.05)).astype(float) for _ in range(6)], 1)
    return _binary("abcdef", x, y)


def test_no_information_in_the_conditionals_falls_back_to_direct():
    choice = select.choose(get_backend("sklearn"), independent(150, 0), 0.25, seed=0)
    assert choice.method == "direct" and np.isnan(choice.rate)
    assert abs(choice.gain) <= choice.se  # the inner folds saw no gain beyond their noise


def test_strongly_dependent_features_pick_tabrim():
    choice = select.choose(get_backend("sklearn"), dependent(150, 0), 0.25, seed=0)
    assert choice.method == "tabrim" and choice.rate == 0.25
    assert choice.gain > choice.se > 0 and choice.scores["tabrim@0.25"] > choice.scores["direct"]


def test_too_few_minority_rows_to_cross_validate_is_direct_and_says_so():
    t = independent(60, 1)
    keep = np.r_[np.flatnonzero(t.y == 0), np.flatnonzero(t.y == 1)[:2]]
    choice = select.choose(get_backend("sklearn"), t.take(keep), 0.25, seed=0)
    assert choice.method == "direct" and "2 minority training rows" in choice.reason


def test_a_large_training_split_is_cross_validated_on_a_stratified_sample_and_says_so():
    seen = []

    class Spy:  # records the rows of every inner fit
        def fit(self, t, progress=None):
            seen.append((len(t), float(t.y.mean())))
            return get_backend("sklearn").fit(t, progress)

    t = dependent(300, 2)
    choice = select.choose(Spy(), t, 0.25, seed=0, max_rows=120, chains=1, burn_in=1, samples=1)
    assert "on 120 of 300 rows" in choice.reason
    assert [n for n, _ in seen] == [80, 80, 80]  # 3 inner folds of the 120 rows
    assert all(abs(m - t.y.mean()) < 0.03 for _, m in seen)  # stratified by the target
    seen.clear()
    select.choose(Spy(), t, 0.25, seed=0, max_rows=None, chains=1, burn_in=1, samples=1)
    assert [n for n, _ in seen] == [200, 200, 200]


def test_the_selection_never_touches_a_test_row(monkeypatch):
    # Sentinel: a row-id column; every table the selection fits on or corrupts is recorded.
    base = dependent(120, 3)
    ids = np.arange(len(base), dtype=float)[:, None]
    table = Table(base.features + ("id",), base.kinds + ("numeric",), base.categories + (None,),
                  np.c_[base.x, ids], base.y, "y", base.classes)  # fmt: skip
    seen = []
    real_corrupt = select.corrupt

    class Spy:
        def __init__(self, backend):
            self.backend = backend

        def fit(self, t, progress=None):
            seen.append(t.x[:, -1].copy())
            return self.backend.fit(t, progress)

    def spy_corrupt(t, *args, **kwargs):
        seen.append(t.x[:, -1].copy())
        return real_corrupt(t, *args, **kwargs)

    real_choose = select.choose
    monkeypatch.setattr(select, "corrupt", spy_corrupt)
    monkeypatch.setattr(
        "rimppl.tabrim.protocol.seed.choose",
        lambda backend, *a, **k: real_choose(Spy(backend), *a, **k),
    )
    cfg = Config(seeds=1, levels=(), select=True, baselines=(), plot=False, chains=1,
                 burn_in=1, samples=1)  # fmt: skip
    rows, notes = run_seed(cfg, table, get_backend("sklearn"), seed=0)
    _, test, _ = split(table, 0)
    assert seen and any("chose" in n for n in notes)
    touched = set(np.concatenate(seen).tolist())
    assert touched and not touched & set(test.x[:, -1].tolist())
    choices = [r["choice"].split("; ") for r in rows if r["method"] == "tabrim"]
    assert {c[0] for c in choices} <= {"direct", "tabrim@0.25"}  # then the backend's own C
    assert all(len(c) == 2 and c[1].startswith("target_C=") for c in choices)


@pytest.mark.parametrize("bad", ["yes", 1])
def test_select_must_be_a_boolean(bad):
    with pytest.raises(Exception, match="select: must be True or False"):
        Config(select=bad)
