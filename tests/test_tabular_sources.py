"""Tables from any file: the UCI heart layout (hungarian, switzerland, va written here in that
layout), sentinel values, column warnings, the checksum bypass, and CSV files with a column
spec (target conditions, kinds, errors naming the line and column)."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from rimppl.cli import main
from rimppl.tabrim.data.csvtable import ColumnSpec, load_csv, parse_csv, parse_target
from rimppl.tabrim.data.table import DataWarning, Table, column_warnings, declare_missing
from rimppl.tabrim.data.uci import ChecksumError, DataFormatError, load_cleveland, load_heart
from rimppl.tasks.base import TaskError

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
HEART = DATA / "uci-heart-disease"
COLUMNS = "age sex cp trestbps chol fbs restecg thalach exang oldpeak slope ca thal num".split()
NAMES = "7. Attribute Information:\n   -- Only 14 used\n" + "\n".join(
    f"      -- {i}. #{i} ({name})" for i, name in enumerate(COLUMNS, 1)
)
# Switzerland-like rows: cholesterol 0 throughout, '?' in slope/ca, a negative oldpeak.
SWISS = [
    "32,1,1,95,0,?,0,127,0,.7,1,?,?,1",
    "34,1,4,115,0,?,?,154,0,.2,1,?,?,1",
    "35,1,4,?,0,?,0,130,1,?,?,?,7,3",
    "36,1,4,110,0,?,0,125,1,1,2,?,6,1",
    "38,0,4,110,0,0,0,156,0,0,2,?,3,0",
    "38,1,3,100,0,?,0,179,0,-1.1,1,?,?,0",
]


def heart_file(tmp_path, name="processed.switzerland.data", rows=SWISS) -> Path:
    """A data file with a names file beside it (not the original: load with verify=False)."""
    (tmp_path / "heart-disease.names").write_text(NAMES)
    path = tmp_path / name
    path.write_text("\n".join(rows) + "\n")
    return path


def test_a_heart_layout_file_loads_with_its_warnings(tmp_path):
    path = heart_file(tmp_path)
    with pytest.raises(ChecksumError, match="heart-disease.names: sha256"):
        with pytest.warns(DataWarning, match="no reference sha256 is known"):
            load_heart(path)  # the names file is verified, whatever the data file
    with pytest.warns(DataWarning) as caught:
        t = load_heart(path, verify=False)
    messages = [str(w.message) for w in caught]
    assert any("column 'chol': constant (every observed value is 0)" in m for m in messages)
    assert any("column 'fbs': constant" in m for m in messages)  # only one observed value
    assert t.x.shape == (6, 13) and t.y.tolist() == [1, 1, 1, 1, 0, 0]
    assert t.x[5, COLUMNS.index("oldpeak")] == -1.1 and np.isnan(t.x[0, COLUMNS.index("ca")])


def test_sentinels_become_missing_and_say_nothing_more(tmp_path):
    path = heart_file(tmp_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t = load_heart(path, missing={"chol": [0]}, verify=False)
    assert np.isnan(t.x[:, COLUMNS.index("chol")]).all()
    assert any("'chol': no observed value at all" in str(w.message) for w in caught)
    with pytest.raises(TaskError, match=r"unknown column\(s\) \['cholesterol'\]"):
        load_heart(path, missing={"cholesterol": [0]}, verify=False)
    with pytest.raises(TaskError, match="sentinel '9' is not one of its categories"):
        load_heart(path, missing={"cp": ["9"]}, verify=False)


def test_zero_heavy_physiological_columns_are_warned_about():
    x = np.array([[0.0, 0.0], [230, 0.1], [250, 1.2], [0, 2.3]])
    t = Table(("chol", "oldpeak"), ("numeric", "numeric"), (None, None), x, np.array([0, 1, 0, 1]),
              "y", ("n", "p"))  # fmt: skip
    (warning,) = column_warnings(t)  # oldpeak's zeros are real: 0 mm of ST depression
    assert "column 'chol': 2 of 4 values are 0, the others 230..250" in warning
    assert "--missing chol=0" in warning
    assert np.isnan(declare_missing(t, {"chol": [0]}).x[[0, 3], 0]).all()


@pytest.mark.skipif(
    not (HEART / "heart-disease.names").is_file(),
    reason=f"needs {HEART / 'heart-disease.names'} (the UCI names file)",
)
def test_a_file_without_a_known_hash_loads_with_a_warning(tmp_path):
    path = heart_file(tmp_path)
    shutil.copy(HEART / "heart-disease.names", tmp_path)  # the original names file
    with pytest.warns(DataWarning) as caught:
        assert len(load_heart(path)) == 6
    assert any("no reference sha256 is known for processed.switzerland" in str(w.message)
               for w in caught)  # fmt: skip


@pytest.mark.skipif(
    not (HEART / "processed.cleveland.data").is_file(),
    reason=f"needs {HEART / 'processed.cleveland.data'} (the UCI Cleveland file)",
)
def test_an_altered_cleveland_copy_needs_no_verify(tmp_path, capsys):
    shutil.copy(HEART / "heart-disease.names", tmp_path)
    lines = (HEART / "processed.cleveland.data").read_text().splitlines()
    (tmp_path / "processed.cleveland.data").write_text("\n".join(lines[:-1]) + "\n")  # a row short
    with pytest.raises(ChecksumError, match=r"--no-verify \(verify=False in Python\)"):
        load_cleveland(tmp_path)
    assert len(load_cleveland(tmp_path, verify=False)) == 302
    assert len(load_heart(tmp_path / "processed.cleveland.data", verify=False)) == 302
    base = ["tabular", "--data", str(tmp_path), "--seeds", "1", "--levels", "0.25", "--no-plot",
            "--no-progress", "--baselines", "none", "--samples", "1", "--burn-in", "0"]  # fmt: skip
    assert main(base + ["--out", str(tmp_path / "a")]) == 2
    assert "--no-verify" in capsys.readouterr().err
    assert main(base + ["--out", str(tmp_path / "b"), "--no-verify"]) == 0


def test_cli_reads_another_heart_table_with_a_sentinel(tmp_path, capsys):
    rng = np.random.default_rng(0)
    rows = []
    for i in range(80):  # a learnable heart-layout table (Hungarian-like, '?' and zeros)
        y = int(rng.random() < 0.4)
        cp = 4 if y and rng.random() < 0.8 else int(rng.integers(1, 4))
        chol = 0 if rng.random() < 0.2 else int(200 + 40 * y + rng.normal(0, 20))
        rows.append(f"{40 + i % 30},{i % 2},{cp},{120 + 10 * y},{chol},0,0,{150 - 20 * y},{y},"
                    f"{y * 1.5:.1f},?,?,?,{y * (1 + i % 3)}")  # fmt: skip
    path = heart_file(tmp_path, "processed.hungarian.data", rows)
    out = tmp_path / "run"
    args = ["tabular", "--data", str(path), "--missing", "chol=0", "--seeds", "2", "--levels",
            "0.25", "--out", str(out), "--no-plot", "--no-progress", "--baselines", "logreg",
            "--no-verify"]  # fmt: skip
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "dropped ['slope', 'ca', 'thal']" in text  # never observed: dropped, and said
    assert "### processed.hungarian:" in text
    assert (out / "seed-001.csv").is_file()


# -- CSV -----------------------------------------------------------------------------------------
def test_target_conditions_and_kinds():
    text = "a,b,class\n1,x,recurrence\n2,y,none\n3,x,none\n"
    t = parse_csv(text, ColumnSpec(target="class=recurrence"))
    assert t.y.tolist() == [1, 0, 0] and t.classes == ("class!=recurrence", "class=recurrence")
    assert t.kinds == ("numeric", "categorical")  # inferred
    assert parse_csv(text, ColumnSpec(target="a>=2")).y.tolist() == [0, 1, 1]
    assert parse_csv(text, ColumnSpec(target="a!=2", categorical=["a"])).features == ("b", "class")
    t = parse_csv("v,y\n1,no\n1.0,yes\n2,no\n", ColumnSpec(target="y", categorical=["v"]))
    assert t.categories == (("1", "2"),) and t.x[:, 0].tolist() == [0, 0, 1]  # "1" is "1.0"
    assert t.y.tolist() == [0, 1, 0] and t.classes == ("no", "yes")
    assert parse_target("num >= 1") == ("num", ">=", "1")


def test_a_target_declared_categorical_is_compared_as_labels():
    """Naming the target in ``categorical`` declares its values labels: = and != compare them
    (numbers written alike are one label, as in a categorical feature); an order is refused."""
    text = "a,y\n1,2\n2,2.0\n3,10\n4,10\n"
    t = parse_csv(text, ColumnSpec(target="y=2", categorical=["y"]))
    assert t.y.tolist() == [1, 1, 0, 0] and t.features == ("a",)
    assert t.y.tolist() == parse_csv(text, ColumnSpec(target="y=2")).y.tolist()
    assert parse_csv(text, ColumnSpec(target="y>2")).y.tolist() == [0, 0, 1, 1]
    with pytest.raises(TaskError, match="declared categorical .*compare labels with = or !="):
        ColumnSpec(target="y>2", categorical=["y"])


@pytest.mark.parametrize(
    "text, spec, error, problem",
    [
        ("a,y\n1,0\n2,?\n", dict(target="y>0"), DataFormatError, "line 3, column y: the target"),
        ("a,y\n1,0\nq,1\n", dict(target="y>0", numeric=["a"]), DataFormatError, "column a: 'q'"),
        ("a,y\n1,0\n2\n", dict(target="y>0"), DataFormatError, r"line 3: expected 2 fields"),
        ("a,y\n1,0\n2,1\n", dict(target="z>0"), TaskError, r"no column\(s\) \['z'\]"),
        ("a,y\n1,0\n2,1\n", dict(target="y>>0"), TaskError, "does not read as COLUMN OP VALUE"),
        ("a,y\n1,0\n2,1\n", dict(target="y>5"), TaskError, "holds for no row"),
        ("a,y\n1,0\n2,1\n3,2\n", dict(target="y"), TaskError, "has 3 values; define the"),
        ("a,a,y\n1,1,0\n", dict(target="y"), DataFormatError, r"repeats column name\(s\) \['a'\]"),
        ("a,y\n", dict(target="y"), DataFormatError, "needs a header line and at least one"),
        ("a,y\n1,0\n", dict(target="y", categorical=["a"], numeric=["a"]), TaskError, "both categ"),
        ("a,y\n1,0\n", dict(target="y>0", numeric=["y"]), TaskError, r"'numeric' \(--numeric\)"),
        ("a,y\n1,0\n", dict(target="y", drop=["y"]), TaskError, "the target cannot be left out"),
        ("a,y\n1,0\n", dict(target="y", missing={"y": 0}), TaskError, "'missing' .*its class"),
        ("a,y\n1,0\n", dict(target="y>0", categorical=["y"]), TaskError, "orders the values"),
    ],
)  # fmt: skip
def test_csv_errors_name_what_and_where(text, spec, error, problem):
    with pytest.raises(error, match=problem):
        parse_csv(text, ColumnSpec(**spec))


def test_csv_spec_from_json_and_file_errors(tmp_path):
    spec_file = tmp_path / "spec.json"
    spec_file.write_text('{"target": "num>0", "categorical": ["cp"], "missing": {"chol": 0}}')
    spec = ColumnSpec.from_json(spec_file)
    assert spec.missing == {"chol": [0]} and spec.categorical == ["cp"]
    with pytest.raises(TaskError, match=r"unknown key\(s\) \['categoricals'\]"):
        ColumnSpec.from_json('{"target": "y", "categoricals": []}')
    with pytest.raises(TaskError, match="has no 'target'"):
        ColumnSpec.from_json('{"numeric": []}')
    with pytest.raises(TaskError, match="must be a list"):
        ColumnSpec(target="y", categorical="cp")
    data = tmp_path / "t.csv"
    data.write_text("cp,chol,num\na,0,0\nb,230,1\na,250,2\n")
    with pytest.warns(DataWarning, match="column 'chol': 1 of 3 values are 0"):
        load_csv(data, ColumnSpec(target="num>0"))
    assert np.isnan(load_csv(data, spec).x[0, 1])
    with pytest.raises(FileNotFoundError, match="CSV file with a header"):
        load_csv(tmp_path / "absent.csv", spec)
