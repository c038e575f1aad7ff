"""A table whose split leaves one class in the training or test rows is refused in one line
(it used to score NaN AUCs without a word); a 3-class target is refused when it is read."""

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
    with pytest.raises(TaskError, match="has 3 values; define the positive class"):
        parse_csv(text, ColumnSpec(target="c", numeric=["a"]))
