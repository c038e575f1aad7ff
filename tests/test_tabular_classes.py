"""A table whose split leaves one class in the training or test rows is refused in one line
(it used to score NaN AUCs without a word); a 3-class target is refused when it is read; real
missing cells go through the same machinery as the noise."""

from __future__ import annotations

import numpy as np
import pytest

from rimppl.models.tabular.conditionals import get_backend
from rimppl.tabrim.data.csvtable import ColumnSpec, parse_csv
from rimppl.tabrim.data.table import Table
from rimppl.tabrim.protocol import Config, run_seed
from rimppl.tasks.base import TaskError


def test_a_split_with_one_class_in_its_test_rows_is_refused_naming_the_counts():
    y = np.array([0] * 7 + [1])  # the one positive stays in training: a one-class test split
    t = Table(("a",), ("numeric",), (None,), np.arange(8.0)[:, None], y, "y", ("n", "p"))
    cfg = Config(seeds=1, levels=(), baselines=(), plot=False)
    with pytest.raises(TaskError, match=r"test rows hold only class 'n'.*'p': 1"):
        run_seed(cfg, t, get_backend("sklearn"), seed=0)


def test_a_three_class_target_is_refused_naming_the_fix():
    text = "a,c\n1,x\n2,y\n3,z\n4,x\n"
    with pytest.raises(TaskError, match="has 3 values; define the positive class, e.g. 'c=z' "
                       r"\(that class against the rest\)$"):  # fmt: skip
        parse_csv(text, ColumnSpec(target="c", numeric=["a"]))  # labels: no 'c>0' suggested
    with pytest.raises(TaskError, match="has 4 values; .*e.g. 'a>0' or 'a=4'"):
        parse_csv(text, ColumnSpec(target="a", categorical=["c"]))  # numbers: either form


def test_a_split_with_one_class_in_its_training_rows_is_refused_naming_the_counts(monkeypatch):
    from rimppl.tabrim.protocol import seed as seed_module

    y = np.array([0] * 12 + [1] * 4)
    t = Table(("a",), ("numeric",), (None,), np.arange(16.0)[:, None], y, "y", ("n", "p"))
    # a split that leaves every positive in the test rows (stratified splits never do; a
    # caller's own split might)
    monkeypatch.setattr(
        seed_module,
        "stratified_split",
        lambda table, size, seed: (table.take(range(8)), table.take(range(8, 16))),
    )
    cfg = Config(seeds=1, levels=(), baselines=(), plot=False, select=True)
    with pytest.raises(TaskError, match=r"training rows hold only class 'n'.*'p': 4"):
        run_seed(cfg, t, get_backend("sklearn"), seed=0)


def test_real_missing_cells_in_training_and_test_rows_meet_the_selection_and_the_chains():
    rng = np.random.default_rng(0)
    n = 160
    y = rng.integers(0, 2, n)
    a = (y ^ (rng.random(n) < 0.15)).astype(float)
    x = np.c_[a, a, y + rng.normal(0, 0.7, n)]
    x[rng.random(x.shape) < 0.15] = np.nan  # real missing values, everywhere
    t = Table(("a", "b", "u"), ("categorical", "categorical", "numeric"),
              (("0", "1"), ("0", "1"), None), x, y, "y", ("n", "p"))  # fmt: skip
    for select in (True, False):
        cfg = Config(seeds=1, levels=(), plot=False, select=select, chains=2)
        rows, _ = run_seed(cfg, t, get_backend("sklearn"), seed=0)
        noisy = [r for r in rows if r["noise"] > 0]
        assert {r["method"] for r in noisy} >= {"direct", "tabrim", "logreg", "impute-mask"}
        assert all(0.5 < r["auc_roc"] <= 1.0 for r in noisy)  # finite and informative
