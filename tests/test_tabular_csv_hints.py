"""CSV files as practitioners export them: ';' or tab separated (with decimal commas), row
identifiers as columns, repeated rows. Each is read as asked, or refused / warned about in one
line naming the fix; nothing is silently re-typed."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from rimppl.cli import main
from rimppl.tabrim.data.csvtable import ColumnSpec, load_csv, parse_csv
from rimppl.tabrim.data.table import DataWarning, Table, column_warnings, row_warnings
from rimppl.tabrim.data.uci import DataFormatError
from rimppl.tasks.base import TaskError

SEMI = "id;age;chol;num\n1;63;233,5;0\n2;67;250,1;1\n3;50;240;1\n4;52;210,2;0\n"


def test_a_semicolon_file_read_with_commas_names_the_delimiter_before_the_field_counts():
    """Its decimal commas make rows two fields long against a one-field header: the message
    used to be 'expected 1 fields as in the header, found 2' at line 2."""
    with pytest.raises(DataFormatError, match=r"line 1: .*one column 'id;age;chol;num' .*"
                       r"looks ';'-separated; pass --delimiter ';'"):  # fmt: skip
        parse_csv(SEMI, ColumnSpec(target="num>0"))
    tab = SEMI.replace(";", "\t").replace(",", ".")
    with pytest.raises(DataFormatError, match="looks tab-separated; pass --delimiter tab"):
        parse_csv(tab, ColumnSpec(target="num>0"))
    t = parse_csv(tab, ColumnSpec(target="num>0", delimiter="\t"))
    assert t.features == ("id", "age", "chol") and t.y.tolist() == [0, 1, 1, 0]
    assert t.x[:, 2].tolist() == [233.5, 250.1, 240.0, 210.2]
    commas = "a,b,num\n1,2,0\n3,4,1\n"  # a comma file read as ';' gets the reverse hint
    with pytest.raises(DataFormatError, match="looks ','-separated"):
        parse_csv(commas, ColumnSpec(target="num>0", delimiter=";"))


def test_decimal_commas_are_refused_not_typed_as_categories():
    """Inferred, '233,5' is not a number, so the column used to become categorical: one
    category per distinct cholesterol value."""
    spec = ColumnSpec(target="num>0", delimiter=";")
    with pytest.raises(DataFormatError, match=r"line 2, column chol: '233,5' reads as a number "
                       r"written with a decimal comma.*--categorical chol"):  # fmt: skip
        parse_csv(SEMI, spec)
    t = parse_csv(SEMI, ColumnSpec(target="num>0", delimiter=";", categorical=["chol"]))
    assert t.kinds[2] == "categorical" and len(t.categories[2]) == 4  # declared: labels
    t = parse_csv(SEMI.replace(",", "."), spec)
    assert t.kinds == ("numeric",) * 3 and t.x[0, 2] == 233.5
    words = "s;num\nlow;0\nhigh,low;1\n"  # a comma inside labels is not a decimal comma
    assert parse_csv(words, spec).kinds == ("categorical",)


@pytest.mark.parametrize("bad", [";;", "", '"', "\n", 3])
def test_a_delimiter_that_is_not_one_character_is_refused(bad):
    with pytest.raises(TaskError, match="delimiter .* must be one character"):
        ColumnSpec(target="y", delimiter=bad)


def test_the_delimiter_flag_reads_the_file_and_a_bad_one_is_one_line(tmp_path, capsys):
    path = tmp_path / "t.csv"
    rows = ["x;c;y"] + [f"{i % 7},{i % 3};{'ab'[i % 2]};{i % 2}" for i in range(40)]
    path.write_text("\n".join(rows) + "\n")
    fast = ["--seeds", "1", "--chains", "1", "--burn-in", "0", "--samples", "1", "--levels",
            "0.25", "--no-plot", "--no-progress", "--baselines", "none"]  # fmt: skip
    base = ["tabular", "--data", str(path), "--target", "y>0", "--out", str(tmp_path / "o")]
    assert main([*base, *fast]) == 2
    assert "pass --delimiter ';'" in capsys.readouterr().err
    assert main([*base, "--delimiter", ";", *fast]) == 2  # now the decimal commas
    assert "column x: '0,0' reads as a number written with a decimal comma" in (
        capsys.readouterr().err
    )
    path.write_text(path.read_text().replace(",", "."))
    assert main([*base, "--delimiter", ";", *fast]) == 0
    assert "the table: 40 rows" in capsys.readouterr().out
    assert main([*base, "--delimiter", "semi", *fast]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["rimppl tabular: error: --delimiter 'semi': give one character, e.g. ';' or tab"]
    assert main(["tabular", "--delimiter", ";", *fast]) == 2  # the UCI preset has no delimiter
    assert "--delimiter applies to CSV files" in capsys.readouterr().err


def _table(x, kinds=None, y=None, categories=None):
    x = np.asarray(x, dtype=float)
    d = x.shape[1]
    kinds = kinds or ("numeric",) * d
    y = np.arange(len(x)) % 2 if y is None else np.asarray(y)
    categories = categories or tuple(None for _ in range(d))
    return Table(tuple(f"f{j}" for j in range(d)), tuple(kinds), categories, x, y, "y", ("n", "p"))


def test_identifier_columns_are_warned_about_and_measurements_are_not():
    rng = np.random.default_rng(0)
    n = 30
    ids = rng.permutation(n) + 101.0  # consecutive whole numbers in any order
    cont = rng.normal(size=n)  # distinct, but a measurement
    spread = np.arange(n) * 3.0  # distinct whole numbers with gaps: ages, counts
    t = _table(np.stack([ids, cont, spread], 1))
    (w,) = column_warnings(t)
    assert w.startswith("column 'f0': every row has its own whole number (101..130): it looks "
                        "like a row identifier") and w.endswith("(--drop f0)")  # fmt: skip
    labels = tuple(f"p{i:03d}" for i in range(n))  # a string ID: a label per row
    t = _table(np.arange(n)[:, None], kinds=("categorical",), categories=(labels,))
    assert column_warnings(t) == ["column 'f0': every row has a label of its own: it looks like "
                                  "a row identifier, which cannot carry over to new rows: leave "
                                  "it out (--drop f0)"]  # fmt: skip
    assert column_warnings(_table(ids[:19, None])) == []  # too few rows to tell
    with_missing = ids.copy()
    with_missing[3] = np.nan  # the observed values still count as the identifier
    assert len(column_warnings(_table(with_missing[:, None]))) == 1
    gaps = np.arange(n) + (np.arange(n) > 20) * 2.0  # two numbers left out: still an identifier
    assert len(column_warnings(_table(gaps[:, None]))) == 1
    dense = np.arange(n) * 1.2  # distinct, not whole: a measurement
    assert column_warnings(_table(np.round(dense, 1)[:, None])) == []


def test_repeated_rows_are_counted_against_an_independent_count():
    rng = np.random.default_rng(1)
    x = rng.integers(0, 3, size=(200, 3)).astype(float)
    x[rng.random(x.shape) < 0.2] = np.nan
    y = rng.integers(0, 2, size=200)
    seen, expected = set(), []
    for i in range(200):  # the oracle: a plain loop over rows, NaN as its own token
        key = (tuple("nan" if np.isnan(v) else v for v in x[i]), int(y[i]))
        if key in seen:
            expected.append(i + 1)
        seen.add(key)
    (w,) = row_warnings(_table(x, y=y))
    assert w.startswith(f"{len(expected)} of 200 rows repeat an earlier row exactly")
    assert f"data rows {', '.join(map(str, expected[:10]))}, ..." in w


def test_a_missing_cell_repeats_only_a_missing_cell_and_the_class_counts():
    x = [[0.0, 1.0], [np.nan, 1.0], [0.0, 1.0], [5.0, 2.0]]
    assert row_warnings(_table(x, y=[0, 0, 1, 1])) == []  # 0 is not NaN; classes differ
    assert "1 of 4 rows" in row_warnings(_table(x, y=[0, 0, 0, 1]))[0]
    cats = (("a", "b"), ("a", "b"))
    same = _table([[0, 1], [0, 1], [1, 1]], kinds=("categorical",) * 2, y=[0, 0, 1],
                  categories=cats)  # fmt: skip
    assert row_warnings(same) == []  # categories alone repeat by chance


def test_load_csv_warns_about_identifiers_and_repeats(tmp_path):
    rows = ["id,age,num"] + [f"{i + 1},{30 + i % 11},{i % 2}" for i in range(25)]
    rows.append("26,30,0")  # repeats row 1 but for its id: not a repeat, and ids stay distinct
    rows.append("26,30,0")  # a true repeat of the line above: ids are no longer distinct
    path = tmp_path / "t.csv"
    path.write_text("\n".join(rows) + "\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load_csv(path, ColumnSpec(target="num>0"))
    messages = [str(w.message) for w in caught if issubclass(w.category, DataWarning)]
    assert any("1 of 27 rows repeat an earlier row exactly" in m and "data rows 27," in m
               for m in messages)  # fmt: skip
    assert not any("identifier" in m for m in messages)
    path.write_text("\n".join(rows[:-1]) + "\n")
    with pytest.warns(DataWarning, match="column 'id': every row has its own whole number"):
        load_csv(path, ColumnSpec(target="num>0"))


def test_unnamed_columns_trailing_delimiters_are_left_out_and_a_pandas_index_is_refused():
    """A delimiter at the end of every line made a feature named '' with no value in any row;
    pandas' to_csv writes its row index as an unnamed first column, which became a numeric
    feature (an identifier)."""
    with pytest.warns(DataWarning, match=r"column\(s\) \[4\] have no name and no value in any "
                      r"row \(a delimiter at the end of every line\): left out"):  # fmt: skip
        t = parse_csv("a,b,y,\n1,2,0,\n2,3,1,\n", ColumnSpec(target="y"))
    assert t.features == ("a", "b") and t.x.tolist() == [[1.0, 2.0], [2.0, 3.0]]
    with pytest.raises(DataFormatError, match=r"line 1: column 1 of the header has no name but "
                       r"holds values \(pandas' to_csv .*index=False"):  # fmt: skip
        parse_csv(",a,b,y\n0,1,2,0\n1,2,3,1\n", ColumnSpec(target="y"))


def test_target_labels_that_differ_only_in_case_are_refused_not_read_as_two_classes(tmp_path):
    """y=yes used to count the 'Yes' rows as negatives without a word."""
    rows = ["x,y"] + [f"{i},{['yes', 'no', 'Yes'][i % 3]}" for i in range(30)]
    text = "\n".join(rows) + "\n"
    for target in ("y=yes", "y!=yes", "y"):
        with pytest.raises(TaskError, match=r"target column 'y' holds labels that differ only "
                           r"in case \('Yes' in 10 rows, 'yes' in 10 rows\)"):  # fmt: skip
            parse_csv(text, ColumnSpec(target=target))
    # variants of the class not compared with do not change the classes: read as asked
    t = parse_csv(text, ColumnSpec(target="y=no"))
    assert t.y.tolist() == [int(i % 3 == 1) for i in range(30)]
    numeric = "x,y\n" + "".join(f"{i},{i % 2}\n" for i in range(6))
    assert parse_csv(numeric, ColumnSpec(target="y=1")).y.sum() == 3  # numbers have no case
    path = tmp_path / "t.csv"
    path.write_text(text)
    fast = ["--seeds", "1", "--chains", "1", "--samples", "1", "--no-plot", "--no-progress"]
    assert main(["tabular", "--data", str(path), "--target", "y=yes", *fast,
                 "--out", str(tmp_path / "o")]) == 2  # fmt: skip


def test_categories_that_differ_only_in_case_are_warned_about():
    t = parse_csv(
        "c,d,y\n"
        + "".join(
            f"{['red', 'Red', 'blue'][i % 3]},{'ab'[i % 2]},{i % 2}\n" for i in range(12)
        ),  # fmt: skip
        ColumnSpec(target="y>0"),
    )
    assert len(t.categories[0]) == 3  # read as written: two categories, said in one line
    assert column_warnings(t) == [
        "column 'c': 'Red' and 'red' differ only in case and are read as different "
        "categories: if they are one, make them one label in the file"
    ]
