"""``rimppl tabular``: TabRIM against direct prediction on noisy tables.

>>> import argparse
>>> sub = argparse.ArgumentParser().add_subparsers(dest="command")
>>> add_parser(sub).parse_args(["--dataset", "ljubljana", "--seeds", "2"]).seeds
2
"""

from __future__ import annotations

import argparse
import json


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("tabular", help="TabRIM vs direct prediction on noisy Cleveland / Ljubljana")
    p.add_argument("--dataset", default="cleveland", choices=["cleveland", "ljubljana"])
    p.add_argument("--backend", default="sklearn", help="sklearn | tabpfn | pfn (a registry)")
    p.add_argument(
        "--backend-options",
        default="{}",
        help='JSON keyword arguments of the backend, e.g. \'{"classifier_path": "clf.ckpt"}\'',
    )
    p.add_argument("--seeds", type=int, default=10, help="replicates of split and noise")
    p.add_argument("--noise", type=float, default=0.25, help="the level of the main table")
    p.add_argument(
        "--levels", default="0,0.1,0.2,0.3,0.4,0.5", help="noise levels of the plot (CSV)"
    )
    p.add_argument("--form", default="folded", choices=["folded", "weighted"])
    p.add_argument("--variant", default="replace", choices=["replace", "symmetric", "paper"])
    p.add_argument("--rate", default="protocol", help="protocol | em | a number in (0, 1)")
    p.add_argument("--chains", type=int, default=1, help="chains per test row")
    p.add_argument("--burn-in", type=int, default=5)
    p.add_argument("--samples", type=int, default=10, help="kept sweeps per chain")
    p.add_argument("--data", default=None, help="folder holding the UCI dataset folders")
    p.add_argument("--out", default="results/tabular", help="where CSV, markdown, plot go")
    return p


def run(args: argparse.Namespace) -> None:
    from rimppl.tabrim.protocol import Config, run

    rate = args.rate if args.rate in ("protocol", "em") else float(args.rate)
    if args.seeds < 1:
        raise SystemExit("--seeds must be >= 1")
    run(
        Config(
            dataset=args.dataset,
            backend=args.backend,
            backend_options=json.loads(args.backend_options),
            seeds=args.seeds,
            noise=args.noise,
            levels=tuple(float(v) for v in args.levels.split(",") if v.strip()),
            form=args.form,
            variant=args.variant,
            rate=rate,
            chains=args.chains,
            burn_in=args.burn_in,
            samples=args.samples,
            data=args.data,
            out=args.out,
        )
    )
