"""Every particle method tuned alike: per checkpoint, each (method, decoder) picks its best
setting on a validation split drawn apart from the test split, and is reported on test.

For each checkpoint and each point of the grid (``--grid noise=0.1,0.3 move_steps=0,2``: the
product of ParticleConfig fields' values, over ``--base`` settings), :func:`compare` runs on
``--validation`` rows (:func:`rimppl.evaluation.validation.validation_split`); for every
(method, decoder) row the setting with the best headline metric on validation (ties: the
first in grid order) is then run on the test split, and the table shows the chosen setting,
its validation and test scores. The deterministic unroll has no setting and is reported as
it is. Runs are kept in ``--results`` (JSON lines, one per (checkpoint, split, setting)) and
skipped when already there, so an interrupted run resumes and slices of a grid run apart
merge into one file.

    python benchmarks/smc_tune.py --checkpoints runs/a/checkpoint.safetensors runs/b \\
        --validation 128 --test-size 256 --particles 16 --grid noise=0.1,0.3,0.5 \\
        --results benchmarks/results/smc-tune/results.jsonl
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from pathlib import Path

import torch

from rimppl.evaluation.compare import compare
from rimppl.evaluation.particles import ParticleConfig
from rimppl.evaluation.validation import validation_split
from rimppl.training.trained import load_trained, resolve_checkpoint

FIELDS = {f.name: f for f in dataclasses.fields(ParticleConfig)}


def parse_grid(items: list[str]) -> list[dict]:
    """``["noise=0.1,0.3", "move_steps=0,2"]`` -> every combination, typed by the field."""
    axes = []
    for item in items:
        name, _, values = item.partition("=")
        if name not in FIELDS or not values:
            raise SystemExit(f"smc_tune: --grid {item}: want FIELD=V1,V2 with a ParticleConfig "
                             f"field ({', '.join(FIELDS)})")  # fmt: skip
        kind = type(FIELDS[name].default) if FIELDS[name].default is not None else float
        axes.append([(name, kind(v)) for v in values.split(",")])
    return [dict(combo) for combo in itertools.product(*axes)] or [{}]


def key(checkpoint: str, split: str, setting: dict) -> str:
    return json.dumps([checkpoint, split, setting], sort_keys=True)


def load_results(path: Path) -> dict[str, list[dict]]:
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                done[rec["key"]] = rec["rows"]
    return done


def run_one(args, trained, model, split, setting: dict, sup_steps: int) -> list[dict]:
    cfg = ParticleConfig(**{**args.base_settings, "particles": args.particles, **setting})
    return compare(model, trained.task, split, cfg, sup_steps=sup_steps,
                   batch_size=args.problems_per_batch)  # fmt: skip


def rows_for(args, done, path, ckpt, trained, model, split, setting, sup_steps) -> list[dict]:
    """The rows of one (checkpoint, split, setting), from the results file or run now."""
    k = key(ckpt, split.name, setting)
    if k not in done:
        done[k] = run_one(args, trained, model, split, setting, sup_steps)
        with path.open("a") as f:
            f.write(json.dumps({"key": k, "rows": done[k]}) + "\n")
    return done[k]


def tune_checkpoint(args, ckpt: str, grid: list[dict], done, path) -> list[dict]:
    trained = load_trained(resolve_checkpoint(ckpt))
    if args.test_size:
        trained = trained.with_task_overrides([f"task.test_size={args.test_size}"])
    model = trained.reasoner("ema" if trained.has_ema else "raw").eval()
    task, head = trained.task, trained.task.headline
    sup_steps = trained.config.test_time(args.sup_steps)[0]
    val, test = validation_split(task, args.validation), task.test_split()
    scored: dict[tuple, list] = {}
    for setting in grid:
        for r in rows_for(args, done, path, ckpt, trained, model, val, setting, sup_steps):
            scored.setdefault((r["method"], r["decoder"]), []).append((r[head], setting))
    out = []
    for (method, decoder), tries in scored.items():
        best_val, best = max(tries, key=lambda t: t[0])  # max keeps the first of ties
        best = {} if method == "unroll" else best
        rows = rows_for(args, done, path, ckpt, trained, model, test, best, sup_steps)
        test_row = next(r for r in rows if (r["method"], r["decoder"]) == (method, decoder))
        out.append(dict(checkpoint=ckpt, method=method, decoder=decoder, calls=test_row["calls"],
                        setting=best, validation=best_val, test=test_row[head]))  # fmt: skip
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoints", nargs="+", required=True)
    p.add_argument("--grid", nargs="*", default=[], metavar="FIELD=V1,V2")
    p.add_argument("--base", nargs="*", default=[], metavar="FIELD=V",
                   help="settings shared by every grid point (e.g. weight=verifier)")  # fmt: skip
    p.add_argument("--validation", type=int, default=128, help="validation rows")
    p.add_argument("--test-size", type=int, default=None)
    p.add_argument("--particles", type=int, default=16)
    p.add_argument("--sup-steps", type=int, default=None)
    p.add_argument("--problems-per-batch", type=int, default=16)
    p.add_argument("--results", default="benchmarks/results/smc-tune/results.jsonl")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    args.base_settings = parse_grid(args.base)[0] if args.base else {}
    grid = parse_grid(args.grid)
    path = Path(args.results)
    path.parent.mkdir(parents=True, exist_ok=True)
    done = load_results(path)
    table = [row for c in args.checkpoints for row in tune_checkpoint(args, c, grid, done, path)]
    print(f"{'method':>11} {'decoder':>20} {'calls':>6} {'val':>7} {'test':>7}  setting")
    for r in table:
        print(f"{r['method']:>11} {r['decoder']:>20} {r['calls']:>6} {r['validation']:7.4f} "
              f"{r['test']:7.4f}  {json.dumps(r['setting'])}   [{r['checkpoint']}]")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
