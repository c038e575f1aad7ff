"""Tests of rimppl.tabrim.data (table, uci): the real UCI copies, malformed files, the
noise protocol and stratified splits.

The real-file tests read ../shared/data beside the repository and skip, naming the file, when
it is absent; everything else writes its own small files.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats

from rimppl.tabrim.data import uci
from rimppl.tabrim.data.table import Domain, Table, corrupt, stratified_split
from rimppl.tabrim.data.uci import (
    BREAST_CANCER_FILES,
    CLEVELAND_FILES,
    CLEVELAND_URL,
    ChecksumError,
    DataFormatError,
    breast_cancer_attributes,
    cleveland_attributes,
    load_breast_cancer,
    load_cleveland,
    parse_breast_cancer,
    parse_cleveland,
    sha256,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
HEART = DATA / "uci-heart-disease"
BREAST = DATA / "uci-breast-cancer-ljubljana"

CLEVELAND_COLUMNS = (
    "age sex cp trestbps chol fbs restecg thalach exang oldpeak slope ca thal num".split()
)
CLEVELAND_NAMES = "7. Attribute Information:\n   -- Only 14 used\n" + "\n".join(
    f"      -- {i}. #{i} ({name})" for i, name in enumerate(CLEVELAND_COLUMNS, 1)
)
CLEVELAND_ROWS = [
    "63.0,1.0,1.0,145.0,233.0,1.0,2.0,150.0,0.0,2.3,3.0,0.0,6.0,0",
    "67.0,1.0,4.0,160.0,286.0,0.0,2.0,108.0,1.0,1.5,2.0,?,3.0,2",
]
BREAST_NAMES = """7. Attribute Information:
   1. Class: no-recurrence-events, recurrence-events
   2. age: 10-19, 20-29, 30-39, 40-49,
           50-59.
   3. breast-quad: left-up, left-low, right-up,\tright-low, central.
   4. irradiat:\tyes, no.

8. Missing Attribute Values: (denoted by "?")
"""
BREAST_ROWS = ["no-recurrence-events,30-39,left_low,no", "recurrence-events,50-59,?,yes"]


def need(path: Path) -> Path:
    if not path.is_file():
        pytest.skip(f"{path} not found (the shared UCI copies are not on this machine)")
    return path


def write(folder: Path, files: uci._Files, rows: list[str], names: str) -> Path:
    (folder / files.data).write_text("\n".join(rows) + "\n")
    (folder / files.names).write_text(names)
    return folder


def provenance_hashes(folder: Path) -> dict[str, str]:
    text = need(folder / "PROVENANCE.md").read_text()
    pairs = re.findall(r"^([0-9a-f]{64})\s+(\S+)$", text, re.M)
    return {name: digest for digest, name in pairs}


def code_counts(table: Table, feature: str) -> list[int]:
    j = table.features.index(feature)
    codes = table.x[:, j][~np.isnan(table.x[:, j])].astype(int)
    return np.bincount(codes, minlength=len(table.categories[j])).tolist()


@pytest.fixture(scope="module")
def cleveland() -> Table:
    need(HEART / CLEVELAND_FILES.data), need(HEART / CLEVELAND_FILES.names)
    return load_cleveland(HEART)


@pytest.fixture(scope="module")
def breast() -> Table:
    need(BREAST / BREAST_CANCER_FILES.data), need(BREAST / BREAST_CANCER_FILES.names)
    return load_breast_cancer(BREAST)


# --- the real files ----------------------------------------------------------------------------


@pytest.mark.parametrize("folder, files", [(HEART, CLEVELAND_FILES), (BREAST, BREAST_CANCER_FILES)])
def test_known_hashes_are_the_provenance_hashes_and_the_files(folder, files):
    recorded = provenance_hashes(folder)
    for name, digest in files.sha256.items():
        assert recorded[name] == digest
        assert sha256(need(folder / name).read_bytes()) == digest


def test_cleveland_shape_columns_and_kinds(cleveland):
    assert cleveland.x.shape == (303, 13)
    assert list(cleveland.features) == CLEVELAND_COLUMNS[:-1]
    assert cleveland.target == "num"
    categorical = {"sex", "cp", "fbs", "restecg", "exang", "slope", "ca", "thal"}
    for name, kind in zip(cleveland.features, cleveland.kinds, strict=True):
        assert kind == ("categorical" if name in categorical else "numeric"), name
    assert cleveland.categories[cleveland.features.index("ca")] == ("0", "1", "2", "3")
    assert cleveland.categories[cleveland.features.index("thal")] == ("3", "6", "7")
    assert cleveland.cardinalities().tolist() == [0, 2, 4, 0, 0, 2, 3, 0, 2, 0, 3, 4, 3]


def test_cleveland_counts(cleveland):
    assert cleveland.class_counts() == {"absence": 164, "presence": 139}
    missing = {k: v for k, v in cleveland.missing_counts().items() if v}
    assert missing == {"ca": 4, "thal": 2}
    assert int(np.isnan(cleveland.x).any(axis=1).sum()) == 6  # spread over 6 rows


def test_cleveland_category_counts(cleveland):
    # As counted in the raw file with cut | sort | uniq -c.
    assert code_counts(cleveland, "cp") == [23, 50, 86, 144]
    assert code_counts(cleveland, "ca") == [176, 65, 38, 20]
    assert code_counts(cleveland, "thal") == [166, 18, 117]


def test_cleveland_values_and_ranges(cleveland):
    # Row 1 of the file: 63.0,1.0,1.0,145.0,233.0,1.0,2.0,150.0,0.0,2.3,3.0,0.0,6.0,0
    assert cleveland.x[0].tolist() == [63, 1, 0, 145, 233, 1, 2, 150, 0, 2.3, 2, 0, 1]
    ranges = dict(zip(cleveland.features, cleveland.numeric_ranges().tolist(), strict=True))
    assert ranges["age"] == [29, 77] and ranges["oldpeak"] == [0, 6.2]
    assert ranges["chol"] == [126, 564]
    decimals = dict(zip(cleveland.features, cleveland.domain().decimals.tolist(), strict=True))
    assert (decimals["age"], decimals["oldpeak"], decimals["cp"]) == (0, 1, -1)


def test_cleveland_attributes_from_the_names_file():
    text = need(HEART / CLEVELAND_FILES.names).read_text()
    assert cleveland_attributes(text) == CLEVELAND_COLUMNS


def test_cleveland_loads_the_same_from_a_file_path(cleveland):
    again = load_cleveland(need(HEART / CLEVELAND_FILES.data))
    np.testing.assert_array_equal(again.x, cleveland.x)
    np.testing.assert_array_equal(again.y, cleveland.y)


def test_breast_cancer_shape_columns_and_categories(breast):
    assert breast.x.shape == (286, 9)
    assert breast.features == (
        "age", "menopause", "tumor-size", "inv-nodes", "node-caps", "deg-malig", "breast",
        "breast-quad", "irradiat",
    )  # fmt: skip
    assert set(breast.kinds) == {"categorical"}
    assert breast.target == "Class"
    assert breast.classes == ("no-recurrence-events", "recurrence-events")
    cats = dict(zip(breast.features, breast.categories, strict=True))
    assert len(cats["age"]) == 9 and cats["age"][0] == "10-19"  # declared, never observed
    assert len(cats["tumor-size"]) == 12 and len(cats["inv-nodes"]) == 13
    assert cats["breast-quad"] == ("left-up", "left-low", "right-up", "right-low", "central")
    # Row 1: no-recurrence-events,30-39,premeno,30-34,0-2,no,3,left,left_low,no
    assert breast.x[0].tolist() == [2, 2, 6, 0, 1, 2, 0, 1, 1] and breast.y[0] == 0


def test_breast_cancer_counts(breast):
    assert breast.class_counts() == {"no-recurrence-events": 201, "recurrence-events": 85}
    missing = {k: v for k, v in breast.missing_counts().items() if v}
    assert missing == {"node-caps": 8, "breast-quad": 1}
    # left-up, left-low, right-up, right-low, central, as counted in the raw file (left_up, ...)
    assert code_counts(breast, "breast-quad") == [97, 110, 33, 24, 21]
    assert code_counts(breast, "node-caps") == [56, 222]  # yes, no


def test_breast_cancer_values_outside_the_names_domain_are_only_the_underscore_quadrants():
    # The real file spells breast-quad with underscores where the .names file has hyphens;
    # every other value of every column is literally one of the declared values.
    names = breast_cancer_attributes(need(BREAST / BREAST_CANCER_FILES.names).read_text())
    rows = [line.split(",") for line in need(BREAST / BREAST_CANCER_FILES.data).read_text().split()]
    undeclared = {
        (name, row[j]) for row in rows for j, (name, values) in enumerate(names)
        if row[j] not in values and row[j] != "?"
    }  # fmt: skip
    assert undeclared == {
        ("breast-quad", v) for v in ("left_up", "left_low", "right_up", "right_low")
    }


def test_breast_cancer_matches_wekas_arff_as_a_multiset(breast):
    # Weka's ARFF is an independent copy: the same rows in another order, class last, quoted.
    text = need(BREAST / "breast-cancer.arff").read_text()
    lines = text.split("@data")[1].split()
    rows = [line.replace("'", "").split(",") for line in lines if not line.startswith("%")]
    csv = "\n".join(",".join(row[-1:] + row[:-1]) for row in rows)
    arff = parse_breast_cancer(csv, need(BREAST / BREAST_CANCER_FILES.names).read_text())

    def row_multiset(t):
        return sorted(map(tuple, np.nan_to_num(np.column_stack([t.y, t.x]), nan=-1).tolist()))

    assert row_multiset(arff) == row_multiset(breast)


def test_altered_copy_fails_the_hash_check_with_an_explanation(tmp_path):
    need(HEART / CLEVELAND_FILES.data)
    shutil.copy(HEART / CLEVELAND_FILES.names, tmp_path)
    original = (HEART / CLEVELAND_FILES.data).read_text()
    (tmp_path / CLEVELAND_FILES.data).write_text(",".join(CLEVELAND_COLUMNS) + "\n" + original)
    with pytest.raises(ChecksumError, match="altered.*header row added.*verify=False"):
        load_cleveland(tmp_path)
    with pytest.raises(
        DataFormatError,
        match=r"line 1, column 1 \(age\): 'age': this line names "
        "the columns, a header row",
    ):
        load_cleveland(tmp_path, verify=False)


# --- malformed files ---------------------------------------------------------------------------


def test_small_files_parse_without_verification(tmp_path):
    folder = write(tmp_path, CLEVELAND_FILES, CLEVELAND_ROWS, CLEVELAND_NAMES)
    t = load_cleveland(folder, verify=False)
    assert t.x.shape == (2, 13) and t.y.tolist() == [0, 1]
    assert np.isnan(t.x[1, 11]) and t.x[1, 2] == 3  # ca missing; cp 4.0 is code 3


def with_field(row: str, column: int, value: str) -> str:
    """``row`` with its field ``column`` (1-based) replaced by ``value``."""
    fields = row.split(",")
    fields[column - 1] = value
    return ",".join(fields)


@pytest.mark.parametrize(
    "column, value, problem",
    [
        (5, "abc", "'abc' is not a number"),
        (5, "nan", "'nan' is not a finite number"),
        (3, "5.0", "'5.0' is not one of the declared categories 1, 2, 3, 4"),
        (3, "one", "'one' is not a number"),
        (14, "?", "the target is missing"),
    ],
)
def test_cleveland_bad_fields_name_file_line_and_column(tmp_path, column, value, problem):
    rows = [CLEVELAND_ROWS[0], with_field(CLEVELAND_ROWS[0], column, value)]
    folder = write(tmp_path, CLEVELAND_FILES, rows, CLEVELAND_NAMES)
    name = CLEVELAND_COLUMNS[column - 1]
    where = f"{CLEVELAND_FILES.data}, line 2, column {column} \\({name}\\)"
    with pytest.raises(DataFormatError, match=f"{where}: {problem}") as e:
        load_cleveland(folder, verify=False)
    assert str(tmp_path) in str(e.value)  # the full path of the file
    assert (e.value.line, e.value.column) == (2, f"{column} ({name})")
    assert isinstance(e.value, ValueError)


@pytest.mark.parametrize(
    "column, value, problem",
    [
        (3, "left_upp", "'left_upp' is not one of the declared categories left-up, left-low"),
        (2, "60-69", "'60-69' is not one of the declared categories 10-19"),
        (1, "recurrence", "'recurrence' is not one"),
        (1, "?", "the target is missing"),
    ],
)
def test_breast_cancer_bad_fields_name_file_line_and_column(tmp_path, column, value, problem):
    rows = [BREAST_ROWS[0], with_field(BREAST_ROWS[1], column, value)]
    folder = write(tmp_path, BREAST_CANCER_FILES, rows, BREAST_NAMES)
    name = ["Class", "age", "breast-quad", "irradiat"][column - 1]
    where = f"{BREAST_CANCER_FILES.data}, line 2, column {column} \\({name}\\)"
    with pytest.raises(DataFormatError, match=f"{where}: {problem}"):
        load_breast_cancer(folder, verify=False)


@pytest.mark.parametrize(
    "files, rows, names, n",
    [
        (CLEVELAND_FILES, CLEVELAND_ROWS, CLEVELAND_NAMES, 14),
        (BREAST_CANCER_FILES, BREAST_ROWS, BREAST_NAMES, 4),
    ],
)
def test_wrong_field_count_names_file_and_line(tmp_path, files, rows, names, n):
    short = rows[1].rsplit(",", 1)[0]
    load = load_cleveland if files is CLEVELAND_FILES else load_breast_cancer
    write(tmp_path, files, [rows[0], rows[1], short], names)
    message = f"{files.data}, line 3: expected {n} comma-separated fields, found {n - 1}"
    with pytest.raises(DataFormatError, match=message):
        load(tmp_path, verify=False)


def test_breast_cancer_small_file_uses_declared_labels():
    t = parse_breast_cancer("\n".join(BREAST_ROWS), BREAST_NAMES)
    assert t.categories == (
        ("10-19", "20-29", "30-39", "40-49", "50-59"),
        ("left-up", "left-low", "right-up", "right-low", "central"),
        ("yes", "no"),
    )
    np.testing.assert_array_equal(t.x, [[2, 1, 1], [4, np.nan, 0]])
    assert t.y.tolist() == [0, 1]


def test_blank_lines_and_crlf_keep_line_numbers(tmp_path):
    rows = [CLEVELAND_ROWS[0] + "\r", "", CLEVELAND_ROWS[1].replace("160.0", "x") + "\r"]
    with pytest.raises(DataFormatError, match=r"line 3, column 4 \(trestbps\)"):
        load_cleveland(write(tmp_path, CLEVELAND_FILES, rows, CLEVELAND_NAMES), verify=False)
    t = parse_cleveland("\r\n".join(CLEVELAND_ROWS) + "\r\n\r\n", CLEVELAND_NAMES)
    assert len(t) == 2


def test_names_file_that_disagrees_with_the_typing_is_an_error():
    names = CLEVELAND_NAMES.replace("(chol)", "(cholesterol)")
    with pytest.raises(DataFormatError, match="heart-disease.names: lists the attributes"):
        parse_cleveland("\n".join(CLEVELAND_ROWS), names)
    with pytest.raises(DataFormatError, match="no '-- Only 14 used'"):
        parse_cleveland("\n".join(CLEVELAND_ROWS), "nothing here")
    with pytest.raises(DataFormatError, match="numbered"):
        breast_cancer_attributes(BREAST_NAMES.replace("3. breast-quad", "5. breast-quad"))


def test_missing_files_say_what_to_pass(tmp_path):
    (tmp_path / CLEVELAND_FILES.data).write_text(CLEVELAND_ROWS[0])
    with pytest.raises(FileNotFoundError, match="heart-disease.names.*names=PATH"):
        load_cleveland(tmp_path / CLEVELAND_FILES.data)
    (tmp_path / "my.names").write_text(CLEVELAND_NAMES)
    t = load_cleveland(tmp_path / CLEVELAND_FILES.data, names=tmp_path / "my.names", verify=False)
    assert len(t) == 1


def test_url_source_fetches_both_files_from_the_folder_url(monkeypatch):
    served = {
        CLEVELAND_URL + CLEVELAND_FILES.data: "\n".join(CLEVELAND_ROWS).encode(),
        CLEVELAND_URL + CLEVELAND_FILES.names: CLEVELAND_NAMES.encode(),
    }
    asked = []

    class Response:
        def __init__(self, url):
            asked.append(url)
            self.body = served[url]

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def read(self):
            return self.body

    monkeypatch.setattr(uci.urllib.request, "urlopen", lambda url, timeout: Response(url))
    assert len(load_cleveland(CLEVELAND_URL, verify=False)) == 2
    assert len(load_cleveland(CLEVELAND_URL + CLEVELAND_FILES.data, verify=False)) == 2
    assert asked == list(served) * 2
    with pytest.raises(ChecksumError, match=CLEVELAND_FILES.data):
        load_cleveland(CLEVELAND_URL)


# --- the table type ----------------------------------------------------------------------------


def test_table_rejects_inconsistent_schemas():
    x, y = np.array([[0.0, 1.0]]), np.array([0])
    with pytest.raises(ValueError, match="codes must be integers 0..1"):
        Table(("a", "b"), ("categorical", "numeric"), (("u", "v"), None), x + 2, y, "t", ("n", "p"))
    with pytest.raises(ValueError, match="kind must be"):
        Table(("a", "b"), ("categorical", "ordinal"), (("u", "v"), None), x, y, "t", ("n", "p"))
    with pytest.raises(ValueError, match="categories are given iff"):
        Table(("a", "b"), ("categorical", "numeric"), (None, None), x, y, "t", ("n", "p"))
    with pytest.raises(ValueError, match="class indices"):
        Table(("a", "b"), ("categorical", "numeric"), (("u", "v"), None), x, y + 2, "t", ("n", "p"))


# --- the noise protocol ------------------------------------------------------------------------


def mixed_table(n: int = 40, seed: int = 0) -> Table:
    """Two categoricals (3 and 2 values), a 0.1-resolution numeric, a continuous one; ~10% NaN."""
    g = np.random.default_rng(seed)
    tenths = np.round(g.uniform(1, 5, n), 1)
    x = np.column_stack([g.integers(0, 3, n), g.integers(0, 2, n), tenths, g.normal(size=n)])
    x[g.random(x.shape) < 0.1] = np.nan
    return Table(
        ("c3", "c2", "tenths", "real"), ("categorical", "categorical", "numeric", "numeric"),
        (("a", "b", "c"), ("n", "y"), None, None), x, np.arange(n) % 2, "t", ("neg", "pos"),
    )  # fmt: skip


@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.25, 0.5, 1.0])
def test_corrupt_chooses_exactly_the_fraction_of_observed_cells(fraction):
    t = mixed_table()
    observed = ~np.isnan(t.x)
    noisy, mask = corrupt(t, fraction, rng=1)
    assert mask.sum() == np.floor(fraction * observed.sum() + 0.5)
    assert not (mask & ~observed).any()  # missing cells are never chosen ...
    np.testing.assert_array_equal(np.isnan(noisy), ~observed)  # ... and stay missing
    np.testing.assert_array_equal(noisy[~mask], t.x[~mask])
    assert np.isnan(t.x).any()  # the table really has missing cells


def test_corrupted_values_stay_in_the_training_domain():
    t = mixed_table(400)
    train, test = stratified_split(t, 0.5, seed=0)
    domain = train.domain()
    noisy, mask = corrupt(test, 1.0, rng=2, domain=domain)
    for j, card in enumerate(domain.cardinality):
        values = noisy[mask[:, j], j]
        if card:
            assert set(values) <= set(range(card))
        else:
            assert values.min() >= domain.low[j] and values.max() <= domain.high[j]
    tenths = noisy[mask[:, 2], 2]
    np.testing.assert_array_equal(tenths, np.round(tenths, 1))  # on the data's 0.1 grid
    assert not np.array_equal(noisy[mask[:, 3], 3], np.round(noisy[mask[:, 3], 3], 3))


def test_corrupt_is_deterministic_under_a_seed_and_the_same_for_numpy_and_torch():
    t = mixed_table()
    a, mask_a = corrupt(t, 0.25, rng=7)
    b, mask_b = corrupt(t.x, 0.25, rng=np.random.default_rng(7), domain=t.domain())
    c, mask_c = corrupt(torch.tensor(t.x, dtype=torch.float64), 0.25, rng=7, domain=t.domain())
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(mask_a, mask_b)
    assert isinstance(c, torch.Tensor) and c.dtype == torch.float64 and mask_c.dtype == torch.bool
    np.testing.assert_array_equal(c.numpy(), a)
    d, _ = corrupt(t, 0.25, rng=8)
    assert not np.array_equal(np.nan_to_num(a), np.nan_to_num(d))
    e, _ = corrupt(t, 0.25, rng=torch.Generator().manual_seed(3))
    f, _ = corrupt(t, 0.25, rng=torch.Generator().manual_seed(3))
    np.testing.assert_array_equal(e, f)


def test_chosen_cells_are_uniform_over_the_matrix():
    # Over many draws each of the 20 cells is chosen with probability 5/20.
    x, d = np.zeros((4, 5)), Domain(*(np.full(5, v) for v in (2, np.nan, np.nan, -1)))
    hits = sum(corrupt(x, 0.25, rng=seed, domain=d)[1].astype(int) for seed in range(4000))
    assert hits.sum() == 4000 * 5
    chi2 = ((hits - 1000) ** 2 / 1000).sum()
    assert stats.chi2.sf(chi2, df=19) > 1e-4


@pytest.mark.parametrize(
    "cardinality, low, high, decimals, bins",
    [(5, np.nan, np.nan, -1, 5), (0, -2.0, 7.0, 0, 10), (0, 0.0, 0.4, 1, 5), (0, 2.0, 4.0, -1, 10)],
)
def test_replacement_values_are_uniform_on_the_domain(cardinality, low, high, decimals, bins):
    d = Domain(*(np.array([v]) for v in (cardinality, low, high, decimals)))
    noisy, mask = corrupt(np.zeros((20000, 1)), 0.5, rng=0, domain=d)
    values = noisy[mask]
    if decimals >= 0 or cardinality:  # one bin per possible value
        grid = np.arange(cardinality) if cardinality else np.round(np.linspace(low, high, bins), 1)
        assert set(np.unique(values)) == set(grid)
        counts = np.array([(values == v).sum() for v in grid])
    else:
        counts = np.histogram(values, bins=bins, range=(low, high))[0]
    assert counts.sum() == values.size == 10000
    assert stats.chisquare(counts).pvalue > 1e-4


def test_corrupt_rejects_bad_arguments():
    t = mixed_table()
    with pytest.raises(ValueError, match="fraction"):
        corrupt(t, 1.5)
    with pytest.raises(ValueError, match="domain="):
        corrupt(t.x, 0.25)
    with pytest.raises(ValueError, match="D = 4"):
        corrupt(t.x[:, :2], 0.25, domain=t.domain())


def test_corrupt_real_cleveland_test_rows(cleveland):
    train, test = stratified_split(cleveland, 0.3, seed=0)
    noisy, mask = corrupt(test, 0.25, rng=0, domain=train.domain())
    assert mask.sum() == round(0.25 * (~np.isnan(test.x)).sum())
    age = cleveland.features.index("age")
    assert np.all(noisy[:, age] == np.round(noisy[:, age]))  # ages stay whole years
    thal = noisy[:, cleveland.features.index("thal")]
    assert set(thal[~np.isnan(thal)]) <= {0, 1, 2}


# --- stratified splits -------------------------------------------------------------------------


@pytest.mark.parametrize("test_size", [0.3, 0.5, 60])
def test_split_preserves_class_ratios(cleveland, test_size):
    train, test = stratified_split(cleveland, test_size, seed=3)
    n_test = test_size if isinstance(test_size, int) else round(test_size * len(cleveland))
    assert len(test) == n_test and len(train) + len(test) == len(cleveland)
    share = np.mean(cleveland.y)
    for part in (train, test):
        assert abs(part.y.sum() - share * len(part)) <= 1  # within one row of proportional
    both = np.vstack([train.x, test.x])  # the split is a partition of the rows

    def rows(x):
        return sorted(map(tuple, np.nan_to_num(x, nan=-1).tolist()))

    assert rows(both) == rows(cleveland.x)


def test_split_is_deterministic_under_a_seed():
    t = mixed_table(100)
    a, b, c = (stratified_split(t, 0.25, seed=s)[1].x for s in (5, 5, 6))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(np.nan_to_num(a), np.nan_to_num(c))


@pytest.mark.parametrize("seed", range(5))
def test_split_shares_rows_by_largest_remainder_over_three_classes(seed):
    y = np.array([0] * 7 + [1] * 5 + [2] * 3)
    t = Table(("a",), ("numeric",), (None,), np.arange(15.0)[:, None], y, "t", ("x", "y", "z"))
    train, test = stratified_split(t, 5, seed=seed)
    # quotas 7/3, 5/3, 1 -> floors 2, 1, 1 and the leftover row to the largest remainder (5/3)
    assert test.class_counts() == {"x": 2, "y": 2, "z": 1}
    assert sorted(train.x[:, 0].tolist() + test.x[:, 0].tolist()) == list(range(15))
    np.testing.assert_array_equal(test.y, y[test.x[:, 0].astype(int)])  # rows keep their class
    with pytest.raises(ValueError, match="leaves no rows"):
        stratified_split(t, 0.0)
