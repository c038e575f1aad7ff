"""Where the protocol's table comes from: a shipped UCI preset, or any file the user names.

A :class:`Source` is a table of the development suite (``dataset="suite:birthwt"``, see
:mod:`~rimppl.tabrim.data.suite`), a preset (``dataset="cleveland"`` or ``"ljubljana"``, read
from the UCI folders under ``data``, by default ``../shared/data`` or ``$RIMPPL_DATA``) or a file
(``data=FILE``) in one of three layouts (``format``): ``heart`` (the UCI heart-disease
``processed.*.data`` layout with ``heart-disease.names`` beside it or at ``names``),
``breast-cancer`` (the Ljubljana layout) or ``csv`` (a header line and a
:class:`~rimppl.tabrim.data.csvtable.ColumnSpec`); ``auto`` picks ``csv`` for a ``.csv``
file or when a spec is given, ``heart`` for a ``processed.*.data`` file or a names file
listing "Only 14 used", ``breast-cancer`` for a names file with "Attribute Information".

:func:`load` returns the table, its name (the preset, or the file's stem), the sha256 of the
data file (recorded with the results) and the loader's warnings as lines (constant columns,
sentinel-looking zeros, an unverified file), which the protocol logs and records.

>>> Source(dataset="cleveland").name
'cleveland'
>>> Source(data="/x/processed.hungarian.data").name
'processed.hungarian'
"""

from __future__ import annotations

import os
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

from rimppl.tabrim.data.csvtable import ColumnSpec, inferred_kinds, load_csv
from rimppl.tabrim.data.suite import PREFIX as SUITE_PREFIX
from rimppl.tabrim.data.suite import SUITE, load_suite
from rimppl.tabrim.data.table import Table, declare_missing
from rimppl.tabrim.data.uci import (
    BREAST_CANCER_FILES,
    load_breast_cancer,
    load_cleveland,
    load_heart,
    sha256,
)
from rimppl.tasks.base import TaskError


class FieldError(TaskError):
    """A field of a :class:`Source` or a protocol ``Config`` with a value it cannot take.

    ``field`` names the field (a command line maps it to its flag), ``problem`` says what is
    wrong with the value; the message is ``"<field>: <problem>"``.
    """

    def __init__(self, field: str, problem: str):
        super().__init__(f"{field}: {problem}")
        self.field, self.problem = field, problem


PRESETS = {
    "cleveland": (load_cleveland, "uci-heart-disease", "processed.cleveland.data"),
    "ljubljana": (load_breast_cancer, "uci-breast-cancer-ljubljana", BREAST_CANCER_FILES.data),
}
FORMATS = ("auto", "heart", "breast-cancer", "csv")
DEFAULT_DATA = Path(__file__).resolve().parents[3].parent / "shared" / "data"


@dataclass
class Source:
    """A table to run the protocol on (see the module docstring)."""

    dataset: str | None = None  # a preset name, or None with data=FILE
    data: str | None = None  # the presets' folder, or a data file
    names: str | None = None  # the .names file of a UCI-layout file
    format: str = "auto"
    spec: dict | None = None  # a ColumnSpec as a dict (CSV)
    missing: dict[str, list] = field(default_factory=dict)  # sentinel values per column
    verify: bool = True

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise FieldError("format", f"{self.format!r} is not one of {', '.join(FORMATS)}")
        if self.dataset is not None and self.dataset not in PRESETS and not self.is_suite():
            raise FieldError(
                "dataset",
                f"{self.dataset!r} is not one of {', '.join(sorted(PRESETS))} or a suite table "
                f"({', '.join(SUITE_PREFIX + n for n in SUITE)})",
            )
        if self.dataset is None and self.data is None:
            raise FieldError(
                "dataset", f"give a preset ({', '.join(sorted(PRESETS))}) or a data file (data)"
            )
        if self.spec is not None:
            ColumnSpec(**self.spec)  # fail early on a malformed spec

    def is_suite(self) -> bool:
        """A table of the development suite (:mod:`~rimppl.tabrim.data.suite`)."""
        return (
            self.dataset is not None
            and self.dataset.startswith(SUITE_PREFIX)
            and (self.dataset.removeprefix(SUITE_PREFIX) in SUITE)
        )

    def is_file(self) -> bool:
        """A file of any layout (no preset); with a preset, ``data`` is its folder or file."""
        return self.dataset is None

    @property
    def name(self) -> str:
        if self.dataset is not None:
            return self.dataset.removeprefix(SUITE_PREFIX)
        return Path(self.data).stem

    def layout(self) -> str:
        """The file's layout: the format, or what ``auto`` detects."""
        if self.format != "auto":
            return self.format
        path = Path(self.data)
        if path.suffix.lower() == ".csv" or self.spec is not None:
            return "csv"
        if path.name.startswith("processed.") and path.suffix == ".data":
            return "heart"
        names = Path(self.names) if self.names else None
        for candidate in [names] if names else sorted(path.parent.glob("*.names")):
            try:
                text = candidate.read_text(errors="replace")
            except OSError:
                continue
            if "Only 14 used" in text:
                return "heart"
            if "Attribute Information" in text:
                return "breast-cancer"
        raise TaskError(
            f"cannot tell the layout of {path}: pass --format heart|breast-cancer|csv (csv "
            "needs --target and column types)"
        )

    def to_dict(self) -> dict:
        return asdict(self)


def load(source: Source) -> tuple[Table, str, str, list[str]]:
    """(table, name, sha256 of the data file, warning lines) of a source."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        table, data_file = _load(source)
    notes = [str(w.message) for w in caught]
    digest = sha256(Path(data_file).read_bytes()) if Path(data_file).is_file() else ""
    return table, source.name, digest, notes


def _load(source: Source) -> tuple[Table, str]:
    if source.is_suite():
        table = load_suite(source.dataset)
        table = declare_missing(table, source.missing) if source.missing else table
        return table, ""  # no file: the package's version pins the data
    if not source.is_file():
        loader, folder, filename = PRESETS[source.dataset]
        root = Path(source.data or os.environ.get("RIMPPL_DATA", DEFAULT_DATA))
        where = root / folder if (root / folder).is_dir() else root
        table = loader(where, verify=source.verify)
        table = declare_missing(table, source.missing) if source.missing else table
        return table, str(where / filename if where.is_dir() else where)
    path = Path(source.data)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: --data takes a data file or the presets' folder"
        )
    layout = source.layout()
    if layout == "csv":
        if source.spec is None:
            raise TaskError(
                f"{path} is a CSV: give its target and column types (--target 'num>0' "
                "--categorical a,b --numeric c,d, or --spec spec.json)"
            )
        spec = ColumnSpec(**source.spec)
        if source.missing:
            spec.missing = {**spec.missing, **source.missing}
        table = load_csv(path, spec)
        inferred = inferred_kinds(table, spec)
        if inferred:
            warnings.warn(
                f"{path}: column kinds inferred (not in the spec): {inferred}", stacklevel=2
            )
        return table, str(path)
    if layout == "heart":
        missing = source.missing or None
        return load_heart(path, names=source.names, verify=source.verify, missing=missing), str(
            path
        )
    table = load_breast_cancer(path, names=source.names, verify=source.verify)
    table = declare_missing(table, source.missing) if source.missing else table
    return table, str(path)
