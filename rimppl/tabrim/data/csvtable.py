"""Any CSV file with a header as a :class:`Table`, given a small column-type spec.

The spec says which column is the target and how its positive class is defined
(``num>0``, ``class=recurrence-events``; operators ``= != > >= < <=``, numeric when both
sides are numbers), which columns are categorical and which numeric (a column named in
neither is inferred: numeric if every observed value is a number, else categorical, and
reported), which to drop, which strings mean "missing" (``na_values``, default ``?``, empty,
``NA``, ``NaN``) and, per column, which *values* mean missing (``missing``: a cholesterol of
0). A spec is a :class:`ColumnSpec` or its JSON form (the same keys).

Categories are the observed values of a column, sorted (numerically when all are numbers),
so the codes do not depend on row order. Rows without a target value are an error naming
the line, as are values a numeric column cannot read.

>>> text = "age,cp,chol,num\\n63,typical,233,0\\n67,asympt,0,2\\n41,asympt,?,1\\n"
>>> spec = ColumnSpec(target="num>0", categorical=["cp"], missing={"chol": [0]})
>>> t = parse_csv(text, spec)
>>> t.features, t.kinds, t.categories[1], t.classes
(('age', 'cp', 'chol'), ('numeric', 'categorical', 'numeric'), ('asympt', 'typical'), ('num<=0', 'num>0'))
>>> t.x.tolist(), t.y.tolist()
([[63.0, 1.0, 233.0], [67.0, 0.0, nan], [41.0, 0.0, nan]], [0, 1, 1])
"""  # noqa: E501

from __future__ import annotations

import csv
import io
import json
import os
import re
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from rimppl.tabrim.data.table import (
    CATEGORICAL,
    NUMERIC,
    DataWarning,
    Table,
    case_variants,
    column_warnings,
    row_warnings,
)
from rimppl.tabrim.data.uci import DataFormatError
from rimppl.tasks.base import TaskError

NA_VALUES = ("?", "", "NA", "NaN", "nan")
_NEGATE = {"=": "!=", "!=": "=", ">": "<=", ">=": "<", "<": ">=", "<=": ">"}
_DECIMAL_COMMA = re.compile(r"^[+-]?\d*,\d+$")
_TARGET = re.compile(r"^\s*([^=!<>]+?)\s*(!=|>=|<=|=|>|<)\s*([^=!<>\s].*?)\s*$")


@dataclass
class ColumnSpec:
    """How to read a CSV's columns (see the module docstring)."""

    target: str  # "column" (two values) or "column OP value" (positive class)
    categorical: list[str] = field(default_factory=list)
    numeric: list[str] = field(default_factory=list)
    drop: list[str] = field(default_factory=list)
    missing: dict[str, list] = field(default_factory=dict)
    na_values: list[str] = field(default_factory=lambda: list(NA_VALUES))
    delimiter: str = ","

    def __post_init__(self) -> None:
        if not isinstance(self.target, str) or not self.target.strip():
            raise TaskError("the CSV spec needs a target, e.g. target='num>0' or 'class=yes'")
        both = sorted(set(self.categorical) & set(self.numeric))
        if both:
            raise TaskError(f"column(s) {both} are declared both categorical and numeric")
        for key in ("categorical", "numeric", "drop", "na_values"):
            value = getattr(self, key)
            if isinstance(value, str) or not all(isinstance(v, str) for v in value):
                raise TaskError(f"the CSV spec's {key!r} must be a list of column names/strings")
        if not isinstance(self.missing, dict):
            raise TaskError("the CSV spec's 'missing' maps a column to a list of values")
        if (
            not isinstance(self.delimiter, str)
            or len(self.delimiter) != 1
            or self.delimiter in ('"', "\n", "\r")
        ):
            raise TaskError(f"the CSV delimiter {self.delimiter!r} must be one character other "
                            "than a quote or a line break, e.g. ',' ';' or a tab")  # fmt: skip
        self.missing = {k: list(v) if isinstance(v, list) else [v] for k, v in self.missing.items()}
        self._check_target()

    def _check_target(self) -> None:
        """The target column named as a feature is refused (it would be ignored); named
        categorical it is a declaration: its values are labels, compared with = or != only."""
        target, op, _ = parse_target(self.target)
        for key, flag, why in (
            ("numeric", "--numeric", "the target is a class, not a numeric feature"),
            ("drop", "--drop", "the target cannot be left out"),
            ("missing", "--missing", "every row needs its class"),
        ):
            if target in getattr(self, key):
                raise TaskError(f"the target column {target!r} is also in the CSV spec's {key!r} "
                                f"({flag}): {why}; remove it from there")  # fmt: skip
        if target in self.categorical and op not in (None, "=", "!="):
            raise TaskError(
                f"target {self.target!r} orders the values of {target!r}, which is declared "
                f"categorical (--categorical): compare labels with = or !=, or do not declare "
                "the target categorical"
            )

    @classmethod
    def from_json(cls, source: str | os.PathLike) -> ColumnSpec:
        """A spec from a JSON file (or a JSON text starting with ``{``)."""
        text = str(source)
        where = "the JSON spec"
        if not text.lstrip().startswith("{"):
            where = text
            try:
                text = Path(source).read_text()
            except OSError as e:
                raise TaskError(f"cannot read the column spec {source}: {e.strerror}") from None
        try:
            raw = json.loads(text)
        except ValueError as e:
            raise TaskError(f"{where} is not valid JSON: {e}") from None
        if not isinstance(raw, dict):
            raise TaskError(f"{where} must be a JSON object with a 'target' key")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise TaskError(f"{where}: unknown key(s) {unknown}; the keys are {sorted(known)}")
        if "target" not in raw:
            raise TaskError(f'{where} has no \'target\' (e.g. "target": "num>0")')
        return cls(**raw)

    def to_dict(self) -> dict:
        return asdict(self)


def load_csv(source: str | os.PathLike, spec: ColumnSpec) -> Table:
    """The table of a CSV file (see the module docstring); warns about suspicious columns."""
    path = Path(source)
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: pass the path of a CSV file with a header")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise DataFormatError(str(path), f"is not UTF-8 text ({e.reason})") from None
    table = parse_csv(text, spec, origin=str(path))
    for message in column_warnings(table) + row_warnings(table):
        warnings.warn(f"{path}: {message}", DataWarning, stacklevel=2)
    return table


def parse_csv(text: str, spec: ColumnSpec, *, origin: str = "<csv>") -> Table:
    """The table of a CSV text (see the module docstring)."""
    rows = list(csv.reader(io.StringIO(text), delimiter=spec.delimiter))
    numbered = [(i, r) for i, r in enumerate(rows, start=1) if any(c.strip() for c in r)]
    if len(numbered) < 2:
        raise DataFormatError(origin, "needs a header line and at least one data row")
    (_, header), body = numbered[0], numbered[1:]
    header = [h.strip() for h in header]
    _check_delimiter(header, spec.delimiter, origin)
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise DataFormatError(origin, f"repeats column name(s) {dup} in its header", line=1)
    for line, r in body:
        if len(r) != len(header):
            raise DataFormatError(
                origin, f"expected {len(header)} fields as in the header, found {len(r)}", line=line
            )
    header, body = _unnamed_out(header, body, origin)
    target, op, value = parse_target(spec.target)
    named = set(spec.categorical) | set(spec.numeric) | set(spec.drop) | set(spec.missing)
    unknown = sorted((named | {target}) - set(header))
    if unknown:
        raise TaskError(f"{origin}: no column(s) {unknown}; the header has {header}")
    na = set(spec.na_values)
    cells = {h: [r[j].strip() for _, r in body] for j, h in enumerate(header)}
    lines = [line for line, _ in body]
    y, classes = _target(cells[target], op, value, target, na, origin, lines)
    features = [h for h in header if h != target and h not in set(spec.drop)]
    if not features:
        raise TaskError(f"{origin}: no feature columns left besides the target")
    kinds, categories, columns = [], [], []
    for name in features:  # a loop over columns, not rows
        sentinels = spec.missing.get(name, [])
        values = _sentinels_out(cells[name], sentinels, name, na, origin, name in spec.categorical)
        kind = _kind(name, values, spec, na, origin, lines)
        col, cats = _column(values, kind, name, na, origin, lines)
        kinds.append(kind)
        categories.append(cats)
        columns.append(col)
    return Table(
        tuple(features), tuple(kinds), tuple(categories), np.stack(columns, 1), y, target, classes
    )


def _unnamed_out(header: list[str], body: list, origin: str) -> tuple[list[str], list]:
    """The header and rows without the columns the header leaves unnamed and no row fills
    (a trailing delimiter on every line), said; an unnamed column with values is refused
    (pandas' ``to_csv`` writes its row index so: an identifier, not a feature)."""
    unnamed = [j for j, h in enumerate(header) if not h]
    if not unnamed:
        return header, body
    filled = [j for j in unnamed if any(r[j].strip() for _, r in body)]
    if filled:
        j = filled[0]
        raise DataFormatError(
            origin,
            f"column {j + 1} of the header has no name but holds values (pandas' to_csv "
            "writes its row index so): name it in the header, or write the file without it "
            "(to_csv(..., index=False))",
            line=1,
        )
    warnings.warn(f"{origin}: column(s) {[j + 1 for j in unnamed]} have no name and no value "
                  "in any row (a delimiter at the end of every line): left out",
                  DataWarning, stacklevel=3)  # fmt: skip
    keep = [j for j in range(len(header)) if j not in set(unnamed)]
    return [header[j] for j in keep], [(line, [r[j] for j in keep]) for line, r in body]


def _check_delimiter(header: list[str], delimiter: str, origin: str) -> None:
    """A header read as one column that another delimiter would split is the wrong
    delimiter, said before the rows' field counts (a ';' file with decimal commas would
    otherwise read as rows longer than their header)."""
    if len(header) != 1:
        return
    for other, flag in ((";", "';'"), ("\t", "tab"), ("|", "'|'"), (",", "','")):
        if other != delimiter and other in header[0]:
            raise DataFormatError(
                origin,
                f"its header reads as the one column {header[0][:60]!r} with the delimiter "
                f"{delimiter!r}, and holds {flag}: the file looks {flag}-separated; pass "
                f'--delimiter {flag} ("delimiter" in --spec)',
                line=1,
            )


def parse_target(target: str) -> tuple[str, str | None, str | None]:
    """("num", ">", "0") from "num>0"; ("class", None, None) from a bare column name.

    >>> parse_target("class = recurrence-events"), parse_target("y")
    (('class', '=', 'recurrence-events'), ('y', None, None))
    """
    m = _TARGET.match(target)
    if m is None:
        if any(c in target for c in "=<>!"):
            raise TaskError(
                f"target {target!r} does not read as COLUMN OP VALUE (OP one of = != > >= < <=)"
            )
        return target.strip(), None, None
    return m[1], m[2], m[3]


def inferred_kinds(table: Table, spec: ColumnSpec) -> dict[str, str]:
    """The kinds of the columns the spec did not name (for the run's log)."""
    named = set(spec.categorical) | set(spec.numeric)
    return {f: k for f, k in zip(table.features, table.kinds, strict=True) if f not in named}


def _target(values, op, value, name, na, origin, lines) -> tuple[np.ndarray, tuple[str, str]]:
    for v, line in zip(values, lines, strict=True):
        if v in na:
            raise DataFormatError(
                origin, "the target is missing; rows need a class", line=line, column=name
            )
    variants = case_variants(set(values)) if op in (None, "=", "!=") else []
    if op is not None:  # only the class compared with matters: 'No' beside 'no' is negative
        variants = [g for g in variants if g[0].strip().casefold() == value.strip().casefold()]
    if variants:
        # 'Yes' beside 'yes' would be silently negative under y=yes (or a third class)
        g = variants[0]
        counts = ", ".join(f"{v!r} in {sum(x == v for x in values)} rows" for v in g)
        raise TaskError(
            f"target column {name!r} holds labels that differ only in case ({counts}): they "
            "would be read as different classes; make them one label in the file"
        )
    if op is None:
        distinct = _sorted_labels(set(values))
        if len(distinct) == 1:
            raise TaskError(
                f"target column {name!r} holds one value, {distinct[0]!r}, in every row: the "
                "protocol needs rows of both classes"
            )
        if len(distinct) != 2:
            numbers = all(_number(v) is not None for v in distinct)  # labels cannot be ordered
            example = f"'{name}>0' or " if numbers else ""
            raise TaskError(
                f"target column {name!r} has {len(distinct)} values; define the positive class, "
                f"e.g. {example}'{name}={distinct[-1]}' (that class against the rest)"
            )
        return np.array([distinct.index(v) for v in values]), tuple(distinct)
    positive = np.array(
        [_compare(v, op, value, name, origin, line) for v, line in zip(values, lines, strict=True)]
    )
    if positive.all() or not positive.any():
        raise TaskError(
            f"target {name}{op}{value} holds for {'every' if positive.all() else 'no'} row: "
            "the table needs both classes"
        )
    return positive.astype(np.int64), (f"{name}{_NEGATE[op]}{value}", f"{name}{op}{value}")


def _compare(v: str, op: str, value: str, name: str, origin: str, line: int) -> bool:
    a, b = _number(v), _number(value)
    if op in ("=", "!="):
        same = a == b if a is not None and b is not None else v == value
        return same if op == "=" else not same
    if a is None or b is None:
        raise DataFormatError(
            origin,
            f"{v!r} cannot be compared with {op} {value!r}: not a number",
            line=line,
            column=name,
        )
    return {">": a > b, ">=": a >= b, "<": a < b, "<=": a <= b}[op]


def _sentinels_out(values: list, sentinels: list, name, na: set, origin: str, labels: bool) -> list:
    """The column's cells with its declared sentinels (``missing``) as ``None`` (missing).

    Done before the column is typed, so a sentinel is never a category (the noise would
    draw it as a value of the feature's domain) and a text sentinel of a numeric column
    (``--missing age=unknown``) reads as missing. A cell matches as a label does: the same
    text, or the same number ("0" and "0.0"). A sentinel that matches no cell is refused
    (a typo would do nothing) unless it is a number and the column is not declared
    categorical (``labels``): a numeric sentinel may simply not occur, as ``chol=0``.
    """
    if not sentinels:
        return values
    out = list(values)
    for s in sentinels:  # a loop over the declared sentinels, not rows
        hit = [i for i, v in enumerate(out) if v is not None and v not in na and _same(v, s)]
        if not hit and (labels or _number(str(s)) is None):
            seen = _sorted_labels({_label(v) for v in out if v is not None and v not in na})
            shown = seen if len(seen) <= 10 else seen[:10] + ["..."]
            raise TaskError(f"{origin}: column {name!r}: sentinel {s!r} (--missing) is not one of "
                            f"its values {shown}")  # fmt: skip
        for i in hit:
            out[i] = None
    return out


def _same(cell: str, sentinel) -> bool:
    """Whether a cell is written as the sentinel: the same text or the same number."""
    if cell == str(sentinel):
        return True
    a, b = _number(cell), _number(str(sentinel))
    return a is not None and b is not None and a == b


def _kind(name: str, values: Sequence, spec: ColumnSpec, na: set, origin: str, lines) -> str:
    """The declared kind, or numeric if every observed value is a number, else categorical.

    A column whose observed values are mostly numbers but not all is refused, naming the first
    other value: typed categorical it would become a category per distinct number (a typo or
    an undeclared missing marker is far likelier than a categorical written in numbers).
    """
    if name in spec.categorical:
        return CATEGORICAL
    if name in spec.numeric:
        return NUMERIC
    observed = [(v, line) for v, line in zip(values, lines, strict=True) if v is not None
                and v not in na]  # fmt: skip
    others = [(v, line) for v, line in observed if _number(v) is None]
    if not others:
        return NUMERIC if observed else CATEGORICAL
    if all(_DECIMAL_COMMA.match(v) for v, _ in others):  # the numbers among them: integers
        (v, line) = others[0]
        raise DataFormatError(
            origin,
            f"{v!r} reads as a number written with a decimal comma, as does every value of "
            "the column that is not a whole number: write decimal points (1.5), or declare "
            f"the column categorical (--categorical {name}) if its values are labels",
            line=line,
            column=name,
        )
    if 2 * len(others) < len(observed):
        (v, line), k = others[0], len(observed) - len(others)
        more = f" ({len(others)} such cells)" if len(others) > 1 else ""
        raise DataFormatError(
            origin,
            f"{v!r} is not a number, though {k} of the column's {len(observed)} values are"
            f"{more}: if it means missing, declare it (--missing {name}={v}); if the column "
            f"is categorical, declare it (--categorical {name})",
            line=line,
            column=name,
        )
    return CATEGORICAL


def _column(values, kind, name, na, origin, lines) -> tuple[np.ndarray, tuple[str, ...] | None]:
    if kind == NUMERIC:
        out = np.empty(len(values))
        for i, (v, line) in enumerate(zip(values, lines, strict=True)):
            number = np.nan if v is None or v in na else _number(v)
            if number is None or np.isinf(number):
                raise DataFormatError(
                    origin,
                    f"{v!r} is not a finite number: if it means missing, declare it (--missing "
                    f"{name}={v}); else declare the column categorical (--categorical {name})",
                    line=line,
                    column=name,
                )
            out[i] = number
        return out, None
    missing = [v is None or v in na for v in values]
    labels = _sorted_labels({_label(v) for v, m in zip(values, missing, strict=True) if not m})
    if len(labels) < 2:
        labels = labels + [f"<unseen {k}>" for k in range(2 - len(labels))]  # a domain of 2
    code = {label: k for k, label in enumerate(labels)}
    codes = [np.nan if m else code[_label(v)] for v, m in zip(values, missing, strict=True)]
    return np.array(codes, dtype=np.float64), tuple(labels)


def _number(v: str) -> float | None:
    try:
        x = float(v)
    except ValueError:
        return None
    return None if np.isnan(x) else x


def _label(v: str) -> str:
    """Numbers written alike ("1", "1.0") are one category."""
    x = _number(v)
    return v if x is None else f"{x:g}"


def _sorted_labels(labels: set) -> list[str]:
    if labels and all(_number(v) is not None for v in labels):
        return sorted(labels, key=lambda v: float(v))
    return sorted(labels)
