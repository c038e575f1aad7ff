"""``rimppl tabular``: TabRIM against direct prediction and simple baselines on noisy tables.

rimppl tabular --dataset cleveland --backend sklearn --seeds 10
rimppl tabular --dataset ljubljana --backend pfn --form weighted --chains 16
rimppl tabular --data processed.hungarian.data --missing chol=0 --no-verify
rimppl tabular --data heart.csv --target 'num>0' --categorical cp,thal --numeric age,chol

Every flag is checked before anything is loaded or computed (a mistake is one line naming the
flag); the output folder is checked writable first too. Results are written per seed as they
finish; rerunning the same command resumes (see ``rimppl.tabrim.protocol``).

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
from pathlib import Path

FORMS = ("folded", "weighted")
VARIANTS = ("replace", "symmetric", "paper")


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "tabular",
        help="TabRIM vs direct prediction and baselines on a noisy table",
        description=__doc__.split("\n\n")[0].replace("``", ""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    data = p.add_argument_group("the table")
    data.add_argument(
        "--dataset", default=None, help="a UCI preset: cleveland (default), ljubljana"
    )
    data.add_argument("--data", default=None, help="the presets' folder, or any data file")
    data.add_argument("--names", default=None, help="the .names file of a UCI-layout --data file")
    data.add_argument("--format", default="auto", help="auto | heart | breast-cancer | csv")
    data.add_argument("--spec", default=None, help="CSV column spec, a JSON file (or JSON text)")
    data.add_argument("--target", default=None, help="CSV target and positive class: 'num>0'")
    data.add_argument("--categorical", default=None, help="CSV categorical columns: a,b,c")
    data.add_argument("--numeric", default=None, help="CSV numeric columns: a,b,c")
    data.add_argument("--drop", default=None, help="columns to leave out: a,b")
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
    model = p.add_argument_group("the model")
    model.add_argument("--backend", default="sklearn", help="sklearn | pfn | tabpfn (a registry)")
    model.add_argument(
        "--backend-options",
        default="{}",
        help='JSON keyword arguments of the backend, e.g. \'{"model": "boosting"}\'',
    )
    model.add_argument("--form", default="folded", help="folded | weighted")
    model.add_argument("--variant", default="replace", help="replace | symmetric | paper")
    model.add_argument("--rate", default="protocol", help="protocol | em | a number in (0, 1)")
    model.add_argument("--chains", default="4", help="chains per test row")
    model.add_argument(
        "--resample", default="never", help="weighted form: never | adaptive | always"
    )
    model.add_argument(
        "--min-ess", default="5", help="weighted form: refuse a lower median ESS (0: accept)"
    )
    model.add_argument("--burn-in", default="5", help="sweeps discarded per chain")
    model.add_argument("--samples", default="10", help="kept sweeps per chain")
    proto = p.add_argument_group("the protocol")
    proto.add_argument("--seeds", default="10", help="replicates of split, noise and chains")
    proto.add_argument("--noise", default="0.25", help="the noise level of the main table")
    proto.add_argument("--levels", default="0,0.1,0.2,0.3,0.4,0.5", help="levels of the plot")
    proto.add_argument(
        "--baselines",
        default="logreg,logreg-aug,impute-mask",
        help="baselines in the table (comma-separated, or 'none')",
    )
    proto.add_argument("--out", default=None, help="run folder (default results/tabular/...)")
    proto.add_argument(
        "--overwrite", action="store_true", help="replace a folder of another configuration"
    )
    proto.add_argument("--no-plot", action="store_true", help="skip the AUC-vs-noise plot")
    proto.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def config(args: argparse.Namespace):
    """The protocol's Config from the flags, every flag checked; nothing loaded yet."""
    from rimppl.cli.app import UsageError
    from rimppl.errors import RimError
    from rimppl.tabrim.datasets import FORMATS, PRESETS, Source
    from rimppl.tabrim.protocol import Config

    def choice(flag, value, choices):
        if value not in choices:
            raise UsageError(f"{flag}: {value!r} is not one of {', '.join(choices)}")
        return value

    def integer(flag, text, low):
        try:
            value = int(text)
        except ValueError:
            raise UsageError(f"{flag}: {text!r} is not an integer") from None
        if value < low:
            raise UsageError(f"{flag} must be >= {low}, got {value}")
        return value

    def fraction(flag, text, *, open_interval=False):
        try:
            value = float(text)
        except ValueError:
            raise UsageError(
                f"{flag}: {text!r} is not a number (give fractions like 0,0.1,0.25)"
            ) from None
        ok = 0.0 < value < 1.0 if open_interval else 0.0 <= value <= 1.0
        if not ok:
            span = "(0, 1)" if open_interval else "[0, 1]"
            raise UsageError(f"{flag}: {value:g} is outside {span}")
        return value

    def number(flag, text):
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f"{flag}: {text!r} is not a number") from None
        if not value >= 0:
            raise UsageError(f"{flag} must be >= 0, got {text}")
        return value

    def json_object(flag, text):
        try:
            value = json.loads(text)
        except ValueError as e:
            raise UsageError(
                f"{flag}: malformed JSON ({e.msg} at char {e.pos}): {text!r}"
            ) from None
        if not isinstance(value, dict):
            raise UsageError(f"{flag} must be a JSON object like '{{\"key\": 1}}', got {text!r}")
        return value

    def names(text):
        return [v.strip() for v in text.split(",") if v.strip()] if text else []

    levels = tuple(fraction("--levels", v) for v in args.levels.split(",") if v.strip())
    rate = args.rate
    if rate not in ("protocol", "em"):
        rate = fraction("--rate", rate, open_interval=True)
    missing = {}
    for item in args.missing:
        col, eq, values = item.partition("=")
        if not eq or not col.strip() or not values.strip():
            raise UsageError(f"--missing {item!r}: write COLUMN=VALUE[,VALUE...], e.g. chol=0")
        missing.setdefault(col.strip(), []).extend(_value(v) for v in values.split(","))
    dataset = args.dataset
    if dataset is not None:
        choice("--dataset", dataset, sorted(PRESETS))
    elif args.data is None or Path(args.data).is_dir():
        dataset = "cleveland"
    choice("--format", args.format, FORMATS)
    from rimppl.models.tabular.conditionals import BACKENDS

    choice("--backend", args.backend, BACKENDS.names())
    spec = None
    csv_flags = (args.target, args.categorical, args.numeric)
    if args.spec is not None:
        spec = _spec_json(args.spec)
    elif any(csv_flags):
        if args.target is None:
            raise UsageError("--categorical / --numeric need --target (e.g. --target 'num>0')")
        spec = {"target": args.target, "categorical": names(args.categorical),
                "numeric": names(args.numeric)}  # fmt: skip
    if args.drop:
        if spec is None:
            raise UsageError("--drop applies to CSV files (give --target or --spec too)")
        spec["drop"] = spec.get("drop", []) + names(args.drop)
    baselines = () if args.baselines.strip() == "none" else tuple(names(args.baselines))
    try:
        source = Source(dataset=dataset, data=args.data, names=args.names, format=args.format,
                        spec=spec, missing=missing, verify=not args.no_verify)  # fmt: skip
        return Config(
            source=source,
            backend=args.backend,
            backend_options=json_object("--backend-options", args.backend_options),
            seeds=integer("--seeds", args.seeds, 1),
            noise=fraction("--noise", args.noise),
            levels=levels,
            form=choice("--form", args.form, FORMS),
            variant=choice("--variant", args.variant, VARIANTS),
            rate=rate,
            chains=integer("--chains", args.chains, 1),
            resample=choice("--resample", args.resample, ("never", "adaptive", "always")),
            min_ess=number("--min-ess", args.min_ess),
            burn_in=integer("--burn-in", args.burn_in, 0),
            samples=integer("--samples", args.samples, 1),
            baselines=baselines,
            out=args.out,
            overwrite=args.overwrite,
            plot=not args.no_plot,
            progress=not args.no_progress,
        )
    except UsageError:
        raise
    except RimError as e:
        raise UsageError(str(e)) from None


def _value(text: str):
    """A sentinel as a number when it reads as one, else the label text."""
    text = text.strip()
    try:
        return float(text)
    except ValueError:
        return text


def _spec_json(source: str) -> dict:
    from rimppl.cli.app import UsageError
    from rimppl.errors import RimError
    from rimppl.tasks.tabular.csvtable import ColumnSpec

    try:
        return ColumnSpec.from_json(source).to_dict()
    except RimError as e:
        raise UsageError(f"--spec: {e}") from None


def run(args: argparse.Namespace) -> None:
    from rimppl.tabrim.protocol import run

    run(config(args))
