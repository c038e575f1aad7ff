"""Two UCI tables from the TabRIM experiments: Cleveland heart disease, Ljubljana breast cancer.

Each loader reads the data file and its ``.names`` file from a folder, a path to the data file
(the ``.names`` file beside it) or a UCI archive URL, checks both against the sha256 of the
original files (many copies on the web are altered), and returns a :class:`Table`. Column names
come from the ``.names`` file; the Ljubljana categories too. Malformed rows raise
:class:`DataFormatError`, naming the file, line and column.

The parsers work on text, so they run without files:

>>> names = '''7. Attribute Information:
...    1. Class: no-recurrence-events, recurrence-events
...    2. breast: left, right.
... 8. Missing Attribute Values: (denoted by "?")'''
>>> t = parse_breast_cancer("recurrence-events,left\\nno-recurrence-events,?\\n", names)
>>> t.features, t.x.tolist(), t.y.tolist()
(('breast',), [[0.0], [nan]], [1, 0])
"""

from __future__ import annotations

import csv
import hashlib
import os
import re
import urllib.request
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rimppl.errors import RimError
from rimppl.tabrim.data.table import (
    CATEGORICAL,
    NUMERIC,
    DataWarning,
    Table,
    column_warnings,
    declare_missing,
    row_warnings,
)

UCI_ARCHIVE = "https://archive.ics.uci.edu/ml/machine-learning-databases/"
CLEVELAND_URL = UCI_ARCHIVE + "heart-disease/"
BREAST_CANCER_URL = UCI_ARCHIVE + "breast-cancer/"

MISSING = "?"  # how both files write a missing value

Source = str | os.PathLike


class DataFormatError(RimError, ValueError):
    """A data or ``.names`` file that does not read as the dataset; names the file, line, column.

    >>> str(DataFormatError("x.data", "expected 3 fields, found 2", line=4))
    'x.data, line 4: expected 3 fields, found 2'
    """

    def __init__(
        self, origin: str, problem: str, *, line: int | None = None, column: str | None = None
    ) -> None:
        self.origin, self.problem, self.line, self.column = origin, problem, line, column
        where = origin
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column {column}"
        super().__init__(f"{where}: {problem}")


class ChecksumError(RimError, ValueError):
    """A file whose sha256 differs from the original UCI file's."""


@dataclass(frozen=True)
class _Files:
    data: str
    names: str
    url: str
    sha256: dict[str, str]  # of the UCI originals; see ../shared/data/*/PROVENANCE.md


CLEVELAND_FILES = _Files(
    "processed.cleveland.data",
    "heart-disease.names",
    CLEVELAND_URL,
    {
        "processed.cleveland.data": (
            "a74b7efa387bc9d108d7d0115d831fe9b414b29ae7124f331b622b4efa0427c8"
        ),
        "heart-disease.names": "ec7ed5aa4ed8321097808f47b836301c2a0c36f3bb09c40b8b43b622363e6b61",
    },
)
BREAST_CANCER_FILES = _Files(
    "breast-cancer.data",
    "breast-cancer.names",
    BREAST_CANCER_URL,
    {
        "breast-cancer.data": "ca7d3fa97b62ff967b6894ffbb3acaaf4a51062e0149e5950b3ad6f685970b65",
        "breast-cancer.names": "b6e210111f391d6f90380c0657e443f105c3b350e46833e091af4e96f7d05f33",
    },
)

# Types and category codes of the 14 Cleveland attributes, keyed by the names that
# heart-disease.names lists (section 7, "Only 14 used"); None marks a numeric attribute.
# Codes are as documented there. ca, "number of major vessels (0-3) colored by fluoroscopy", is
# a count but typed categorical: its 4 values are fixed in advance, and a conditional model of
# it should give probabilities of 0..3 vessels, not a density that samples 1.7 vessels. Its
# labels sort ascending, so code k means k vessels and the column still reads as the count.
_CLEVELAND_CODES: dict[str, tuple[int, ...] | None] = {
    "age": None,
    "sex": (0, 1),  # 0 female, 1 male
    "cp": (1, 2, 3, 4),  # typical angina, atypical angina, non-anginal pain, asymptomatic
    "trestbps": None,
    "chol": None,
    "fbs": (0, 1),  # fasting blood sugar > 120 mg/dl
    "restecg": (0, 1, 2),  # normal, ST-T wave abnormality, left ventricular hypertrophy
    "thalach": None,
    "exang": (0, 1),
    "oldpeak": None,
    "slope": (1, 2, 3),  # upsloping, flat, downsloping
    "ca": (0, 1, 2, 3),
    "thal": (3, 6, 7),  # normal, fixed defect, reversible defect
    "num": (0, 1, 2, 3, 4),  # the target: 0 absence, 1..4 presence of heart disease
}

# breast-cancer.names spells breast-quad's values with hyphens; the data file (and Weka's ARFF)
# with underscores. Exactly these spellings are accepted; anything else is still an error.
_BREAST_CANCER_ALIASES = {
    "breast-quad": {
        "left_up": "left-up",
        "left_low": "left-low",
        "right_up": "right-up",
        "right_low": "right-low",
    }
}


def load_heart(
    source: Source,
    *,
    names: Source | None = None,
    verify: bool = True,
    missing: dict[str, Sequence] | None = None,
) -> Table:
    """Any table of the UCI heart-disease ``processed.*.data`` layout (14 columns, ``?``).

    The four processed files (cleveland, hungarian, switzerland, va) share the layout and
    ``heart-disease.names``. source: the data file (the names file beside it, or at
    ``names``), a folder (its ``processed.cleveland.data``), or a URL. verify: check the
    sha256 of every file whose original's hash is known (Cleveland's data file and the names
    file); a file with no known hash loads with a :class:`DataWarning` saying so. missing:
    per column, values that mean "missing" (e.g. ``{"chol": [0]}``: Switzerland's cholesterol
    is 0 throughout). Constant columns, zeros in physiological columns, identifier columns and
    repeated rows are reported as :class:`DataWarning`
    (:func:`~rimppl.tabrim.data.table.column_warnings`, ``row_warnings``).
    """
    files = _heart_files(source)
    data, names_text, origin, names_origin = _read_pair(source, names, files, verify)
    table = parse_heart(data, names_text, origin=origin, names_origin=names_origin)
    if missing:
        table = declare_missing(table, missing)
    for message in column_warnings(table) + row_warnings(table):
        warnings.warn(f"{origin}: {message}", DataWarning, stacklevel=2)
    return table


def _heart_files(source: Source) -> _Files:
    """The heart layout's files, the data file named as given (a folder: Cleveland's)."""
    text = str(source)
    folder = text.endswith("/") if _is_url(source) else Path(source).is_dir()
    data = CLEVELAND_FILES.data if folder else text.rstrip("/").replace("\\", "/").rsplit("/")[-1]
    return _Files(data, CLEVELAND_FILES.names, CLEVELAND_FILES.url, CLEVELAND_FILES.sha256)


def load_cleveland(source: Source, *, names: Source | None = None, verify: bool = True) -> Table:
    """Cleveland heart disease (``processed.cleveland.data``): 303 rows, 13 features.

    source: a folder holding ``processed.cleveland.data`` and ``heart-disease.names``, the
    data file's path (the ``.names`` file beside it, or at ``names``), or a URL such as
    :data:`CLEVELAND_URL` (fetched with urllib). verify: check both files' sha256 against
    UCI's originals. The target ``num`` (0..4) is binarised: class 1 ("presence") is num > 0.

    >>> t = load_cleveland(CLEVELAND_URL)  # doctest: +SKIP
    >>> t.class_counts()  # doctest: +SKIP
    {'absence': 164, 'presence': 139}
    """
    data, names_text, origin, names_origin = _read_pair(source, names, CLEVELAND_FILES, verify)
    return parse_cleveland(data, names_text, origin=origin, names_origin=names_origin)


def load_breast_cancer(
    source: Source, *, names: Source | None = None, verify: bool = True
) -> Table:
    """Ljubljana breast cancer (``breast-cancer.data``): 286 rows, 9 categorical features.

    source, names, verify: as for :func:`load_cleveland`, with ``breast-cancer.data``,
    ``breast-cancer.names`` and :data:`BREAST_CANCER_URL`. Class 1 is "recurrence-events".

    >>> t = load_breast_cancer(BREAST_CANCER_URL)  # doctest: +SKIP
    >>> t.class_counts()  # doctest: +SKIP
    {'no-recurrence-events': 201, 'recurrence-events': 85}
    """
    files = BREAST_CANCER_FILES
    data, names_text, origin, names_origin = _read_pair(source, names, files, verify)
    return parse_breast_cancer(data, names_text, origin=origin, names_origin=names_origin)


def parse_heart(
    data: str,
    names: str,
    *,
    origin: str = "processed.cleveland.data",
    names_origin: str = "heart-disease.names",
) -> Table:
    """A heart-disease table (Cleveland's or one of the same layout) from the text of the data
    file and of ``heart-disease.names``.

    >>> used = "age sex cp trestbps chol fbs restecg thalach exang oldpeak slope ca thal num"
    >>> names = "-- Only 14 used\\n" + "\\n".join(
    ...     f"-- {i}. #0 ({a})" for i, a in enumerate(used.split(), 1))
    >>> t = parse_cleveland("63.0,1.0,1.0,145.0,233.0,1.0,2.0,150.0,0.0,2.3,3.0,0.0,?,2", names)
    >>> t.x[0, [0, 1, 2, 12]].tolist(), t.y.tolist()   # cp 1.0 is code 0; thal missing
    ([63.0, 1.0, 0.0, nan], [1])
    """
    attributes = cleveland_attributes(names, origin=names_origin)
    if attributes != list(_CLEVELAND_CODES):
        raise DataFormatError(
            names_origin,
            f"lists the attributes {attributes}, but this loader types {list(_CLEVELAND_CODES)}",
        )
    codes = list(_CLEVELAND_CODES.values())
    categories = [None if c is None else tuple(str(v) for v in c) for c in codes]
    decoders = [_parse_number if c is None else _category_decoder(c, numeric=True) for c in codes]
    x = _decode(_rows(data, origin, len(codes)), decoders, attributes, origin, target=-1)
    return Table(
        features=tuple(attributes[:-1]),
        kinds=tuple(NUMERIC if c is None else CATEGORICAL for c in codes[:-1]),
        categories=tuple(categories[:-1]),
        x=x[:, :-1],
        y=(x[:, -1] > 0).astype(np.int64),  # codes of num are num itself: 0..4
        target="num",
        classes=("absence", "presence"),
    )


parse_cleveland = parse_heart  # the layout is Cleveland's; the name the first loader had


def parse_breast_cancer(
    data: str,
    names: str,
    *,
    origin: str = "breast-cancer.data",
    names_origin: str = "breast-cancer.names",
) -> Table:
    """The Ljubljana table from the text of the data file and of ``breast-cancer.names``.

    The categories of every attribute are the values listed in the names file's attribute
    information, in that order (some never occur, e.g. age 10-19); the first attribute is the
    class, as in the data file.
    """
    attributes = breast_cancer_attributes(names, origin=names_origin)
    columns = [name for name, _ in attributes]
    decoders = [
        _category_decoder(values, aliases=_BREAST_CANCER_ALIASES.get(name))
        for name, values in attributes
    ]
    x = _decode(_rows(data, origin, len(attributes)), decoders, columns, origin, target=0)
    (target, classes), features = attributes[0], attributes[1:]
    return Table(
        features=tuple(columns[1:]),
        kinds=(CATEGORICAL,) * len(features),
        categories=tuple(values for _, values in features),
        x=x[:, 1:],
        y=x[:, 0].astype(np.int64),
        target=target,
        classes=classes,
    )


def cleveland_attributes(names: str, *, origin: str = "heart-disease.names") -> list[str]:
    """The 14 attribute names of the processed data, from the names file's "Only 14 used" list.

    >>> cleveland_attributes("-- Only 14 used\\n   -- 1. #3 (age)\\n   -- 2. #58 (num)")
    ['age', 'num']
    """
    found = re.search(r"--\s*Only 14 used(.*?)(?:--\s*Complete attribute|\Z)", names, re.S)
    if found is None:
        raise DataFormatError(origin, "has no '-- Only 14 used' attribute list")
    entries = re.findall(r"--\s*(\d+)\.\s*#\d+\s*\((\w+)\)", found.group(1))
    _check_numbering([int(i) for i, _ in entries], origin)
    return [name for _, name in entries]


def breast_cancer_attributes(
    names: str, *, origin: str = "breast-cancer.names"
) -> list[tuple[str, tuple[str, ...]]]:
    """(name, declared values) of each attribute, from the names file's attribute information.

    >>> breast_cancer_attributes('''Attribute Information:
    ...    1. deg-malig: 1, 2,
    ...                  3.
    ... 8. Missing Attribute Values''')
    [('deg-malig', ('1', '2', '3'))]
    """
    found = re.search(
        r"Attribute Information:(.*?)^\s*\d+\.\s*Missing Attribute Values", names, re.S | re.M
    )
    if found is None:
        raise DataFormatError(origin, "has no 'Attribute Information' section before 'Missing'")
    entries: list[list] = []  # [number, name, values text]
    for line in found.group(1).splitlines():
        head = re.match(r"\s*(\d+)\.\s*([A-Za-z][\w-]*):(.*)", line)
        if head:
            entries.append([int(head[1]), head[2], head[3]])
        elif entries:  # a value list wrapped onto the next line
            entries[-1][2] += "," + line
    _check_numbering([number for number, _, _ in entries], origin)
    return [(name, _value_list(text)) for _, name, text in entries]


def sha256(data: bytes) -> str:
    """Hex sha256 of some bytes (what the loaders compare with the originals).

    >>> sha256(b"")[:16]
    'e3b0c44298fc1c14'
    """
    return hashlib.sha256(data).hexdigest()


def _value_list(text: str) -> tuple[str, ...]:
    # "left-up, left-low, right-up,\tright-low, central." -> the five labels
    return tuple(v.strip().rstrip(".").strip() for v in text.split(",") if v.strip(" \t."))


def _check_numbering(numbers: list[int], origin: str) -> None:
    if not numbers or numbers != list(range(1, len(numbers) + 1)):
        raise DataFormatError(origin, f"attribute list numbered {numbers}, expected 1, 2, ...")


def _rows(text: str, origin: str, n_fields: int) -> list[tuple[int, list[str]]]:
    """(line number, fields) of each non-blank line; the field count is checked."""
    rows = []
    for line_no, line in enumerate(text.split("\n"), start=1):  # not splitlines: keep numbering
        if not line.strip():
            continue
        # csv: a quoted field ("left-up", "a,b") is its text, as in the CSV reader
        fields = [f.strip() for f in next(csv.reader([line.rstrip("\r")], skipinitialspace=True))]
        if len(fields) != n_fields:
            raise DataFormatError(
                origin,
                f"expected {n_fields} comma-separated fields, found {len(fields)}",
                line=line_no,
            )
        rows.append((line_no, fields))
    if not rows:
        raise DataFormatError(origin, "has no data rows")
    return rows


def _decode(
    rows: list[tuple[int, list[str]]],
    decoders: Sequence[Callable[[str], float]],
    columns: Sequence[str],
    origin: str,
    *,
    target: int,
) -> np.ndarray:
    """(N, C) float matrix of decoded fields; a failure names the line and the column."""
    out = np.empty((len(rows), len(decoders)))
    target %= len(decoders)
    for i, (line_no, fields) in enumerate(rows):
        for j, (value, decode) in enumerate(zip(fields, decoders, strict=True)):
            try:
                if value == MISSING and j == target:
                    raise ValueError("the target is missing; rows need a class")
                out[i, j] = np.nan if value == MISSING else decode(value)
            except ValueError as e:
                column = f"{j + 1} ({columns[j]})"
                problem = str(e)
                if i == 0 and _names_columns(fields, columns):
                    problem = (
                        f"{value!r}: this line names the columns, a header row; the "
                        "data file has none (the .names file names them): remove it"
                    )
                raise DataFormatError(origin, problem, line=line_no, column=column) from None
    return out


def _names_columns(fields: Sequence[str], columns: Sequence[str]) -> bool:
    """Whether a row's fields are mostly the column names (a header row)."""
    same = sum(f.lower() == c.lower() for f, c in zip(fields, columns, strict=True))
    return same >= max(1, len(columns) // 2)


def _parse_number(value: str) -> float:
    try:
        number = float(value)
    except ValueError:
        raise ValueError(
            f"{value!r} is not a number (missing values are written {MISSING!r})"
        ) from None
    if not np.isfinite(number):  # float() accepts "nan" and "inf"; these files never use them
        raise ValueError(f"{value!r} is not a finite number (missing values are {MISSING!r})")
    return number


def _category_decoder(
    labels: Sequence, *, numeric: bool = False, aliases: dict[str, str] | None = None
) -> Callable[[str], float]:
    """A field -> category code function. Numeric labels match by value ("1.0" is 1)."""
    key = float if numeric else str
    codes = {key(label): k for k, label in enumerate(labels)}
    codes |= {key(alias): codes[key(label)] for alias, label in (aliases or {}).items()}
    declared = ", ".join(str(label) for label in labels)

    def decode(value: str) -> float:
        k = codes.get(_parse_number(value) if numeric else value)
        if k is None:
            raise ValueError(f"{value!r} is not one of the declared categories {declared} "
                             f"(missing values are written {MISSING!r})")  # fmt: skip
        return float(k)

    return decode


def _read_pair(
    source: Source, names: Source | None, files: _Files, verify: bool
) -> tuple[str, str, str, str]:
    """Texts of the data and names files, and their locations (for messages)."""
    data_at, names_at = _locate(source, names, files)
    data, names_bytes = _read(data_at, files), _read(names_at, files)
    if verify:
        for content, name, at in (
            (data, files.data, data_at),
            (names_bytes, files.names, names_at),
        ):
            if name in files.sha256:
                _verify(content, name, at, files)
            else:
                warnings.warn(
                    f"{at}: no reference sha256 is known for {name}; loaded unverified",
                    DataWarning,
                    stacklevel=3,
                )
    # utf-8-sig: a byte-order mark (as some editors save) would glue onto the first field
    text, names_text = data.decode("utf-8-sig"), names_bytes.decode("utf-8-sig")
    return text, names_text, str(data_at), str(names_at)


def _locate(source: Source, names: Source | None, files: _Files) -> tuple[Source, Source]:
    if _is_url(source):
        base = str(source).removesuffix(files.data)
        base = base if base.endswith("/") else base + "/"
        return base + files.data, names if names is not None else base + files.names
    path = Path(source)
    data = path / files.data if path.is_dir() else path
    return data, Path(names) if names is not None else data.parent / files.names


def _read(location: Source, files: _Files) -> bytes:
    if _is_url(location):
        # Only reached when the caller passed a URL: loading never touches the network itself.
        with urllib.request.urlopen(str(location), timeout=60) as response:
            return response.read()
    path = Path(location)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: pass a folder holding {files.data} and {files.names}, the path "
            f"of {files.data} (with {files.names} beside it or names=PATH), or {files.url}"
        )
    return path.read_bytes()


def _verify(content: bytes, filename: str, location: Source, files: _Files) -> None:
    got, expected = sha256(content), files.sha256[filename]
    if got != expected:
        raise ChecksumError(
            f"{location}: sha256 {got} differs from the original UCI {filename} ({expected}). "
            "Many copies of these files on the web are altered (a header row added, rows "
            "dropped, labels changed, line endings converted, or another dataset under the "
            f"same name). Use the original from {files.url}, or load this copy anyway with "
            "--no-verify (verify=False in Python)."
        )


def _is_url(source: Source) -> bool:
    return str(source).startswith(("http://", "https://"))
