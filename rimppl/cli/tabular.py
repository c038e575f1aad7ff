"""``rimppl tabular``: TabRIM against direct prediction and simple baselines on noisy tables.

rimppl tabular --dataset cleveland --backend sklearn --seeds 10
rimppl tabular --dataset ljubljana --backend pfn --form weighted --chains 16
rimppl tabular --data processed.hungarian.data --missing chol=0 --no-verify
rimppl tabular --data heart.csv --target 'num>0' --categorical cp,thal --numeric age,chol

Every flag is checked before anything is loaded or computed (a mistake is one line naming the
flag); the output folder is checked writable first too. Results are written per seed as they
finish; rerunning the same command resumes (see ``rimppl.tabrim.protocol``). Here the flags'
text is only parsed; the protocol's ``Config`` checks the values and names the field at fault,
which :func:`config` reports as its flag. A bar shows each seed's steps (conditionals fitted,
Gibbs sweeps, baselines); without a terminal, a line every half minute.

>>> import argparse
>>> sub = argparse.ArgumentParser().add_subparsers(dest="command")
>>> parser = add_parser(sub)
>>> config(parser.parse_args(["--dataset", "ljubljana", "--seeds", "2"])).seeds
2
>>> config(parser.parse_args(["--levels", "0,x"]))
Traceback (most recent call last):
...
rimppl.cli.app.UsageError: --levels: 'x' is not a number (give fractions like 0,0.1,0.25)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tqdm import tqdm

from rimppl import settings
from rimppl.cli.app import UsageError
from rimppl.errors import RimError
from rimppl.tabrim.data.csvtable import ColumnSpec
from rimppl.tabrim.data.sources import FieldError, Source
from rimppl.tabrim.protocol import Config
from rimppl.tabrim.protocol import run as run_protocol

# the Config fields whose flags add_arguments builds (the rest are parsed here)
MODEL = ("backend", "form", "variant", "chains", "resample", "min_ess", "burn_in", "samples")
PROTOCOL = ("seeds", "noise", "augment_copies", "select", "overwrite", "plot")


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "tabular",
        help="TabRIM vs direct prediction and baselines on a noisy table",
        description=__doc__.split("\n\n")[0].replace("``", ""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _table_flags(p.add_argument_group("the table"))
    _model_flags(p.add_argument_group("the model"))
    _protocol_flags(p.add_argument_group("the protocol"))
    return p


def _table_flags(data) -> None:
    data.add_argument(
        "--dataset", default=None, help="a UCI preset: cleveland (default), ljubljana"
    )
    data.add_argument("--data", default=None, help="the presets' folder, or any data file")
    data.add_argument("--names", default=None, help="the .names file of a UCI-layout --data file")
    data.add_argument("--format", default="auto", help="auto | heart | breast-cancer | csv")
    data.add_argument("--spec", default=None, help="CSV column spec, a JSON file (or JSON text)")
    data.add_argument("--target", default=None, help="CSV target and positive class: 'num>0'")
    data.add_argument("--categorical", default=None, help="CSV categorical columns: a,b,c "
                      "(naming the target declares its values labels: = or != only)")  # fmt: skip
    data.add_argument("--numeric", default=None, help="CSV numeric columns: a,b,c (not the "
                      "target)")  # fmt: skip
    data.add_argument("--drop", default=None, help="columns to leave out: a,b (not the target)")
    data.add_argument("--delimiter", default=None, help="CSV field delimiter: ',' (default), "
                      "';', tab or '|'")  # fmt: skip
    data.add_argument(
        "--missing",
        action="append",
        default=[],
        metavar="COL=V[,V]",
        help="values meaning missing in a column, e.g. chol=0 (repeatable)",
    )
    data.add_argument(
        "--no-verify", action="store_true", help="skip the sha256 check of the UCI files"
    )


def _model_flags(model) -> None:
    settings.add_arguments(model, Config, only=("backend",))
    model.add_argument(
        "--backend-options",
        default="{}",
        help='JSON keyword arguments of the backend, e.g. \'{"model": "boosting"}\'',
    )
    settings.add_arguments(model, Config, only=("form", "variant"))
    model.add_argument("--rate", default="protocol", help="protocol | em | a number in (0, 1)")
    settings.add_arguments(model, Config, only=MODEL[3:])


def _protocol_flags(proto) -> None:
    settings.add_arguments(proto, Config, only=("seeds", "noise"))
    proto.add_argument("--levels", default="0,0.1,0.2,0.3,0.4,0.5", help="levels of the plot")
    proto.add_argument(
        "--baselines",
        default="logreg,logreg-aug,impute-mask",
        help="baselines in the table (comma-separated, or 'none')",
    )
    settings.add_arguments(proto, Config, only=("augment_copies", "select"))
    proto.add_argument("--out", default=None, help="run folder (default results/tabular/...)")
    settings.add_arguments(proto, Config, only=("overwrite", "plot"))
    proto.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def flag(field: str) -> str:
    """The flag of a Config or Source field: ``burn_in`` -> ``--burn-in``."""
    return "--" + field.replace("_", "-")


def config(args: argparse.Namespace):
    """The protocol's Config from the flags; a value it refuses is named by its flag."""
    rate = args.rate if args.rate in ("protocol", "em") else _number("--rate", args.rate)
    options = dict(
        backend_options=_json_object("--backend-options", args.backend_options),
        levels=tuple(_number("--levels", v) for v in args.levels.split(",") if v.strip()),
        rate=rate,
        baselines=() if args.baselines.strip() == "none" else tuple(_names(args.baselines)),
    )
    source = dict(
        dataset=_dataset(args),
        data=args.data,
        names=args.names,
        format=args.format,
        spec=_spec(args),
        missing=_missing(args.missing),
        verify=not args.no_verify,
    )
    try:
        return settings.from_args(
            Config, args, only=MODEL + PROTOCOL, source=Source(**source), out=args.out, **options
        )
    except FieldError as e:
        raise UsageError(f"{flag(e.field)}: {e.problem}") from None
    except RimError as e:
        raise UsageError(str(e)) from None


def _usage(message: str):
    return UsageError(message)


def _integer(name: str, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise _usage(f"{name}: {text!r} is not an integer") from None


def _number(name: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        hint = " (give fractions like 0,0.1,0.25)" if name == "--levels" else ""
        raise _usage(f"{name}: {text!r} is not a number{hint}") from None


def _json_object(name: str, text: str):
    """The JSON value of ``text`` (the Config says whether it is the object it needs)."""
    try:
        return json.loads(text)
    except ValueError as e:
        raise _usage(f"{name}: malformed JSON ({e.msg} at char {e.pos}): {text!r}") from None


def _names(text: str | None) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()] if text else []


def _dataset(args: argparse.Namespace) -> str | None:
    """--dataset, or the default preset when no data file is named."""
    if args.dataset is None and (args.data is None or Path(args.data).is_dir()):
        return "cleveland"
    return args.dataset


def _missing(items: list[str]) -> dict[str, list]:
    missing: dict[str, list] = {}
    for item in items:
        col, eq, values = item.partition("=")
        if not eq or not col.strip() or not values.strip():
            raise _usage(f"--missing {item!r}: write COLUMN=VALUE[,VALUE...], e.g. chol=0")
        missing.setdefault(col.strip(), []).extend(_value(v) for v in values.split(","))
    return missing


def _spec(args: argparse.Namespace) -> dict | None:
    """The CSV column spec of --spec, or of --target / --categorical / --numeric; --drop."""
    spec = None
    if args.spec is not None:
        spec = _spec_json(args.spec)
    elif any((args.target, args.categorical, args.numeric)):
        if args.target is None:
            raise _usage("--categorical / --numeric need --target (e.g. --target 'num>0')")
        spec = {
            "target": args.target,
            "categorical": _names(args.categorical),
            "numeric": _names(args.numeric),
        }
    if args.drop:
        if spec is None:
            raise _usage("--drop applies to CSV files (give --target or --spec too)")
        spec["drop"] = spec.get("drop", []) + _names(args.drop)
    if args.delimiter is not None:
        if spec is None:
            raise _usage("--delimiter applies to CSV files (give --target or --spec too)")
        spec["delimiter"] = _delimiter(args.delimiter)
    return spec


def _delimiter(text: str) -> str:
    """The one character of --delimiter; ``tab`` and ``\\t`` spell a tab."""
    char = "\t" if text.strip().lower() in ("tab", "\\t") else text
    if len(char) != 1 or char in ('"', "\n", "\r"):
        raise _usage(f"--delimiter {text!r}: give one character, e.g. ';' or tab")
    return char


def _value(text: str):
    """A sentinel as a number when it reads as one, else the label text."""
    text = text.strip()
    try:
        return float(text)
    except ValueError:
        return text


def _spec_json(source: str) -> dict:
    try:
        return ColumnSpec.from_json(source).to_dict()
    except RimError as e:
        raise UsageError(f"--spec: {e}") from None


class Display:
    """Shows a run's :class:`~rimppl.tabrim.protocol.Progress`: a tqdm bar in seeds (the current
    seed's steps as its fraction) on a terminal, else a line at most every ``every`` seconds
    and one per seed; nothing when ``enabled`` is False."""

    def __init__(self, enabled: bool = True, stream=None, every: float = 30.0):
        self.stream = stream or sys.stderr
        self.enabled, self.every = enabled, every
        self.bar, self.last = None, float("-inf")

    def __call__(self, event) -> None:
        if not self.enabled:
            return
        if self.stream.isatty():
            self._bar(event)
        elif event.total == 0 or time.monotonic() - self.last >= self.every:
            self.last = time.monotonic()
            step = (
                f"{event.stage}"
                if event.total == 0
                else (f"{event.stage}, step {event.done}/{event.total}")
            )
            print(
                f"{event.name}: seed {event.seed} ({event.finished}/{event.seeds} done): {step}",
                file=self.stream,
                flush=True,
            )

    def _bar(self, event) -> None:
        if self.bar is None:
            fmt = "{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total_fmt} seeds [{elapsed}<{remaining}{postfix}]"  # noqa: E501
            self.bar = tqdm(total=event.seeds, desc=event.name, bar_format=fmt, file=self.stream)
        self.bar.n = event.fraction
        self.bar.set_postfix_str(f"seed {event.seed}: {event.stage}", refresh=False)
        self.bar.refresh()
        if event.finished == event.seeds and event.total == 0:
            self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run(args: argparse.Namespace) -> None:
    cfg = config(args)
    display = Display(enabled=not args.no_progress)
    try:
        run_protocol(cfg, progress=display)
    finally:
        display.close()
