"""``rimppl pretrain-pfn``: pretrain the in-project PFN on synthetic tables (resumable).

rimppl pretrain-pfn --out runs/pfn --tables 200000
rimppl pretrain-pfn --out runs/pfn-more --init models/checkpoints/pfn.safetensors --lr 5e-4

Rerunning the same command resumes from the run folder's state; a finished run or a folder
of another configuration is refused without ``--overwrite``. The model to load afterwards is
``<out>/pfn.safetensors`` (``--backend pfn --backend-options '{"checkpoint": "..."}'``);
``<out>/metrics.jsonl`` holds the curve (held-out AUC vs tables seen, time per 1,000 tables).

>>> import argparse
>>> sub = argparse.ArgumentParser().add_subparsers(dest="command")
>>> add_parser(sub).parse_args(["--tables", "64", "--no-progress"]).tables
64
"""

from __future__ import annotations

import argparse
import json


def add_parser(sub) -> argparse.ArgumentParser:
    from rimppl.tabrim.pretrain import add_arguments

    p = sub.add_parser(
        "pretrain-pfn",
        help="pretrain the in-project PFN on synthetic tables (resumable)",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )
    return add_arguments(p)


def run(args: argparse.Namespace) -> None:
    from rimppl.tabrim.pretrain import config_from, pretrain

    summary = pretrain(config_from(args))
    state = "finished" if summary["finished"] else "stopped (rerun the command to resume)"
    print(f"{state}: {json.dumps(summary)}")
