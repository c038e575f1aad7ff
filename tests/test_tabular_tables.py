"""Tables a practitioner brings to ``rimppl tabular``: stray strings in numeric columns,
sentinels, one-class and many-class targets, tables too small to split, UCI files with a BOM,
quotes or a header row, sparse numeric columns. Each works (checked against an independent
count or computation) or fails before any seed with one line naming the problem and the fix."""

from __future__ import annotations

import numpy as np
import pytest

from rimppl.tabrim.data.csvtable import ColumnSpec, parse_csv
from rimppl.tabrim.data.table import corrupt
from rimppl.tabrim.data.uci import DataFormatError
from rimppl.tasks.base import TaskError


# -- CSV columns ---------------------------------------------------------------------------------
def test_a_numeric_column_with_one_stray_string_is_refused_naming_the_line_and_the_fix():
    """Inferred, it used to become categorical: one category per distinct age."""
    text = "age,c,y\n41,a,0\n52,b,1\nabc,a,0\n63,b,1\n"
    with pytest.raises(DataFormatError, match=r"line 4, column age: 'abc' is not a number, "
                       r"though 3 of the column's 4 values are.*--missing age=abc.*"
                       r"--categorical age"):  # fmt: skip
        parse_csv(text, ColumnSpec(target="y"))
    t = parse_csv(text, ColumnSpec(target="y", missing={"age": ["abc"]}))  # the named fix
    assert t.kinds[0] == "numeric" and np.isnan(t.x[2, 0])
    assert t.x[[0, 1, 3], 0].tolist() == [41.0, 52.0, 63.0]
    t = parse_csv(text, ColumnSpec(target="y", categorical=["age"]))  # the other fix
    assert t.categories[0] == ("41", "52", "63", "abc")
    # mostly words with a number among them: a categorical, as before
    t = parse_csv("s,y\nlow,0\nhigh,1\n3,0\nlow,1\n", ColumnSpec(target="y"))
    assert t.kinds == ("categorical",) and t.categories[0] == ("3", "high", "low")


def test_a_declared_categorical_sentinel_is_missing_and_not_a_category_of_the_domain():
    """It used to stay a category that no row holds: the noise drew it as a value."""
    text = "c,y\na,0\nb,1\nunknown,0\na,1\nb,0\nunknown,1\n"
    t = parse_csv(text, ColumnSpec(target="y", missing={"c": ["unknown"]}))
    assert t.categories == (("a", "b"),)
    assert np.isnan(t.x[[2, 5], 0]).all() and t.x[[0, 1, 3, 4], 0].tolist() == [0, 1, 0, 1]
    noisy, mask = corrupt(np.zeros((4000, 1)), 1.0, rng=0, domain=t.domain())
    assert set(np.unique(noisy)) == {0.0, 1.0}  # replaced cells draw a or b, never "unknown"
    # numbers match as numbers ("0" is 0.0), in categorical and numeric columns alike
    spec = ColumnSpec(target="y", categorical=["k"], missing={"k": [0.0], "v": [0]})
    t = parse_csv("k,v,y\n0,0.0,0\n1,5,1\n2,0,0\n", spec)
    assert t.categories[0] == ("1", "2") and np.isnan(t.x[[0], 0]).all()
    assert np.isnan(t.x[[0, 2], 1]).all() and t.x[1, 1] == 5.0


def test_a_sentinel_that_matches_no_cell_is_refused_unless_a_number_may_not_occur():
    text = "c,v,y\na,1,0\nb,2,1\n"
    with pytest.raises(TaskError, match=r"column 'c': sentinel 'unknwon' \(--missing\) is not "
                       r"one of its values \['a', 'b'\]"):  # fmt: skip
        parse_csv(text, ColumnSpec(target="y", missing={"c": ["unknwon"]}))
    with pytest.raises(TaskError, match="column 'c': sentinel '9'"):
        parse_csv(text, ColumnSpec(target="y", categorical=["c"], missing={"c": ["9"]}))
    assert not np.isnan(parse_csv(text, ColumnSpec(target="y", missing={"v": [0]})).x).any()


def test_a_one_value_target_says_the_table_needs_both_classes():
    with pytest.raises(TaskError, match=r"holds one value, 'yes', in every row: the protocol "
                       "needs rows of both classes"):  # fmt: skip
        parse_csv("a,y\n1,yes\n2,yes\n", ColumnSpec(target="y"))
