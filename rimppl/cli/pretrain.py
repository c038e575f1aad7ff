"""``rimppl pretrain-pfn``: pretrain the in-project PFN on synthetic tables (resumable).

rimppl pretrain-pfn --out runs/pfn --tables 200000
rimppl pretrain-pfn --out runs/pfn-more --init models/checkpoints/pfn.safetensors --lr 5e-4

Rerunning the same command resumes from the run folder's state; a finished run or a folder
of another configuration is refused without ``--overwrite``. The model to load afterwards is
``<out>/pfn.safetensors`` (``--backend pfn --backend-options '{"checkpoint": "..."}'``);
``<out>/metrics.jsonl`` holds the curve (held-out AUC vs tables seen, time per 1,000 tables).
The flags are the fields of :class:`~rimppl.tabrim.pretrain.PretrainConfig` (each typed to
refuse what the field refuses); a value only the whole config refuses is named by its flag.

>>> import argparse
>>> sub = argparse.ArgumentParser().add_subparsers(dest="command")
>>> parser = add_parser(sub)
>>> config(parser.parse_args(["--tables", "64", "--no-progress"])).tables
64
>>> config(parser.parse_args(["--min-rows", "90", "--max-rows", "60"]))
Traceback (most recent call last):
...
rimppl.cli.app.UsageError: --min-rows: must be <= max_rows (60), got 90
"""

from __future__ import annotations

import argparse
import json

from rimppl import settings
from rimppl.cli.app import UsageError
from rimppl.tabrim.pretrain import PretrainConfig, PretrainFieldError, pretrain


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "pretrain-pfn",
        help="pretrain the in-project PFN on synthetic tables (resumable)",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )
    settings.add_arguments(p, PretrainConfig)
    return p


def config(args: argparse.Namespace) -> PretrainConfig:
    """The PretrainConfig of the flags; a field it refuses is named by its flag."""
    try:
        return settings.from_args(PretrainConfig, args)
    except PretrainFieldError as e:
        spec = settings.specs(PretrainConfig)[e.field][0]
        raise UsageError(f"{settings.flag_of(e.field, spec)}: {e.problem}") from None


def run(args: argparse.Namespace) -> None:
    summary = pretrain(config(args))
    state = "finished" if summary["finished"] else "stopped (rerun the command to resume)"
    print(f"{state}: {json.dumps(summary)}")
