"""Tables a practitioner brings to ``rimppl tabular``: stray strings in numeric columns,
sentinels, one-class and many-class targets, tables too small to split, UCI files with a BOM,
quotes or a header row, sparse numeric columns. Each works (checked against an independent
count or computation) or fails before any seed with one line naming the problem and the fix."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from rimppl.cli import main
from rimppl.models.tabular.conditionals import get_backend
from rimppl.tabrim.data.csvtable import ColumnSpec, parse_csv
from rimppl.tabrim.data.table import Table, column_warnings, corrupt, stratified_split
from rimppl.tabrim.data.uci import DataFormatError, load_breast_cancer
from rimppl.tabrim.protocol import Config, run_seed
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


# -- UCI-layout files ----------------------------------------------------------------------------
NAMES = """7. Attribute Information:
   1. Class: neg, pos
   2. colour: red, green, blue
   3. size: small, large

8. Missing Attribute Values: (denoted by "?")
"""
ROWS = ["neg,red,small", "pos,green,large", "neg,?,small", "pos,blue,large"] * 3


def uci_files(tmp_path, rows=ROWS, names=NAMES, prefix="", name="toy.data"):
    (tmp_path / "toy.names").write_text(names)
    path = tmp_path / name
    path.write_bytes((prefix + "\r\n".join(rows) + "\r\n").encode("utf-8"))
    return path


def test_a_uci_file_with_a_bom_or_quoted_fields_reads_as_the_plain_file(tmp_path):
    """A byte-order mark glued onto the first field and quotes were 'not a declared category'."""
    plain = load_breast_cancer(uci_files(tmp_path), names=tmp_path / "toy.names", verify=False)
    quoted = [", ".join(f'"{v}"' for v in r.split(",")) for r in ROWS]
    for kw in (dict(prefix="\ufeff", name="bom.data"), dict(rows=quoted, name="q.data")):
        t = load_breast_cancer(uci_files(tmp_path, **kw), names=tmp_path / "toy.names",
                               verify=False)  # fmt: skip
        assert np.array_equal(t.x, plain.x, equal_nan=True) and t.y.tolist() == plain.y.tolist()
    assert plain.y.tolist() == [0, 1, 0, 1] * 3 and np.isnan(plain.x[2, 0])


def test_a_header_row_or_an_empty_field_in_a_uci_file_is_named_with_its_fix(tmp_path):
    path = uci_files(tmp_path, rows=["Class,colour,size"] + ROWS)
    with pytest.raises(DataFormatError, match="line 1, column 1 .*names the columns, a header "
                       "row; the data file has none .*remove it"):  # fmt: skip
        load_breast_cancer(path, names=tmp_path / "toy.names", verify=False)
    path = uci_files(tmp_path, rows=ROWS[:2] + ["neg,,small"])
    problem = (r"line 3, column 2 \(colour\): '' is not one of the declared categories red, "
               r"green, blue \(missing values are written '\?'\)")  # fmt: skip
    with pytest.raises(DataFormatError, match=problem):
        load_breast_cancer(path, names=tmp_path / "toy.names", verify=False)


def run_cli(args, capsys):
    fast = ["--seeds", "2", "--chains", "1", "--burn-in", "0", "--samples", "1", "--levels",
            "0.25", "--no-plot", "--no-progress", "--baselines", "none"]  # fmt: skip
    rc = main(["tabular", *args, *fast])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize(
    "case, problem",
    [
        ("three", r"the target 'Class' has 3 classes \{'neg': 6, 'pos': 3, 'mid': 3\}: the "
                  "protocol scores a two-class target"),
        ("one", r"the table's 12 rows hold \{'neg': 12, 'pos': 0\}: .* leaves no row of class "
                "'pos' in the training rows"),
        ("tiny", r"the table's 3 rows hold \{'n': 2, 'p': 1\}: its 75% / 25% split \(the same "
                 r"class counts for every seed\) leaves no row of class 'p' in the test rows"),
    ],
)  # fmt: skip
def test_a_table_the_protocol_cannot_score_is_refused_before_any_seed(case, problem, tmp_path,
                                                                     capsys):  # fmt: skip
    """They used to lose every seed (a 3-class target to sklearn's 'multi_class must be in
    ('ovo', 'ovr')'), writing a .lost file per seed, before the same error at the end."""
    if case == "tiny":
        data = tmp_path / "t.csv"
        data.write_text("a,y\n1,p\n2,n\n3,n\n")
        args = ["--data", str(data), "--target", "y"]
    else:
        names = NAMES.replace("Class: neg, pos", "Class: neg, pos, mid")
        if case == "three":
            rows = [("mid" + r[3:]) if i % 4 == 3 else r for i, r in enumerate(ROWS)]
        else:
            names, rows = NAMES, ["neg" + r[3:] for r in ROWS]
        data = uci_files(tmp_path, rows=rows, names=names)
        args = ["--data", str(data), "--names", str(tmp_path / "toy.names"), "--no-verify"]
    out = tmp_path / "run"
    rc, stdout, err = run_cli(args + ["--out", str(out)], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert re.search(problem, err), err
    assert "lost" not in stdout and not list(out.glob("seed-*"))


# -- sparse columns ------------------------------------------------------------------------------
def sparse_table(n=48, seed=0):
    """A learnable table whose numeric 'rare' is observed in the first row only."""
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 2, n)
    a = (y ^ (rng.random(n) < 0.2)).astype(float)
    rare = np.full(n, np.nan)
    rare[0] = 3.5
    return Table(("a", "u", "rare"), ("categorical", "numeric", "numeric"), (("0", "1"), None,
                 None), np.c_[a, y + rng.normal(0, 1, n), rare], y, "y", ("n", "p"))  # fmt: skip


def test_a_numeric_feature_with_one_training_value_is_dropped_for_the_seed_and_said():
    """KFold(1) used to lose the seed ('n_splits=2 or more, got n_splits=1')."""
    t = sparse_table()
    seed = next(s for s in range(20) if 0 in split_rows(t, s))  # the one value in training
    for select in (False, True):
        cfg = Config(seeds=1, levels=(0.25,), chains=1, burn_in=0, samples=1, plot=False,
                     baselines=("logreg",), select=select)  # fmt: skip
        rows, notes = run_seed(cfg, t, get_backend("sklearn"), seed)
        assert {r["dropped"] for r in rows} == {"rare"}
        assert any("dropped ['rare']" in n for n in notes)
        assert all(np.isfinite(r["auc_roc"]) for r in rows)


def test_the_sklearn_backend_names_a_numeric_feature_with_one_observed_value():
    with pytest.raises(TaskError, match=r"numeric feature\(s\) \['rare'\] have a single observed "
                       "training value: .* drop them"):  # fmt: skip
        get_backend("sklearn").fit(sparse_table())


def split_rows(table, seed):
    """The row indices of the training split (an independent reading: rows by content)."""
    tagged = Table(table.features + ("row",), table.kinds + ("numeric",),
                   table.categories + (None,), np.c_[table.x, np.arange(len(table))], table.y,
                   table.target, table.classes)  # fmt: skip
    train, _ = stratified_split(tagged, 0.25, seed)
    return set(train.x[:, -1].astype(int).tolist())


def test_the_run_says_how_many_rows_it_read_fitted_and_scored(tmp_path, capsys):
    """Counted independently: the file's data lines (missing cells and all) and the 25% split."""
    rng = np.random.default_rng(0)
    lines = ["a,c,y"] + [f"{'?' if i % 9 == 0 else round(rng.normal(), 2)},"
                         f"{'xyz'[i % 3]},{'pn'[i % 5 == 0]}" for i in range(50)]  # fmt: skip
    data = tmp_path / "t.csv"
    data.write_text("\r\n".join(lines) + "\r\n")
    n = len(lines) - 1
    positives = sum(line.endswith(",p") for line in lines)
    n_test = int(np.floor(n * 0.25 + 0.5))
    rc, stdout, _ = run_cli(["--data", str(data), "--target", "y=p", "--out", str(tmp_path / "r")],
                            capsys)  # fmt: skip
    assert rc == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    (note,) = [m for m in summary["notes"] if m.startswith("the table:")]
    assert note.startswith(f"the table: {n} rows {{'y!=p': {n - positives}, 'y=p': {positives}}}, "
                           "2 features (1 numeric, 1 categorical); each seed fits "
                           f"{n - n_test} training rows and scores {n_test} test rows")  # fmt: skip
    assert note in stdout


def test_a_zero_one_indicator_is_not_warned_about_as_a_sentinel():
    """'38 of 80 values are 0, the others 1..1: if 0 means missing, declare it' was said of
    every 0/1 column a CSV reader types numeric."""
    x = np.array([[0.0, 0, 0.1], [1, 230, 0], [0, 250, 2.5], [1, 0, 9]])
    t = Table(("flag", "chol", "n"), ("numeric",) * 3, (None,) * 3, x, np.array([0, 1, 0, 1]),
              "y", ("n", "p"))  # fmt: skip
    assert [w.split(":")[0] for w in column_warnings(t)] == ["column 'chol'"]
