"""Held-out quality of the RIM family under one budget on any task preset: mean ± std.

Variants (same preset, same optimizer steps, same held-out split; only the program and the
Reweighter change):

    trm         TRM: SimRIM-S, identity Reweighter
    rima        RIMA: gated EMA on z and y (alpha = sigmoid(Linear(candidate)))
    rimformer   RIMformer: k-lookback transformer Reweighter
    ema         fixed-alpha EMA (alpha 0.5)
    learnable   learnable-scalar EMA

Each (variant, seed) is one training run (``rimppl.training.trainer.train``); the table shows
the task's metrics of the final evaluation (EMA weights) after N_sup supervision steps.
Slices (``--variants trm``, ``--seeds 0``) run in parallel, one per core, and ``--merge``
joins their JSON files into one table. ``--smoke`` runs 1 seed x 2 variants for 40 steps.

    python benchmarks/variant_quality.py --preset sudoku4-cpu --steps 200
    python benchmarks/variant_quality.py --preset maze-cpu --variants trm rima --out a.json
    python benchmarks/variant_quality.py --merge a.json b.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _timing import parse_with_threads  # noqa: E402

from rimppl.training.config import apply_overrides  # noqa: E402
from rimppl.training.presets import PRESETS  # noqa: E402
from rimppl.training.trainer import train  # noqa: E402

VARIANTS = {
    "trm": dict(program="trm", reweighter="identity"),
    "rima": dict(program="rima", reweighter="gated"),
    "rimformer": dict(program="rimformer", reweighter="lookback"),
    "ema": dict(program="rima", reweighter="ema", alpha=0.5),
    "learnable": dict(program="rima", reweighter="learnable"),
}


def _mean_std(xs):
    return statistics.mean(xs), (statistics.stdev(xs) if len(xs) > 1 else 0.0)


def table(config: dict, results: dict[str, list[dict]]) -> str:
    metrics = next(iter(results.values()))[0]["metrics"]
    lines = [
        f"{config['task']} {config['task_options']}, {config['train_steps']} steps, batch "
        f"{config['batch_size']}, N_sup {config['max_sup_steps']}, D={config['dim']}, "
        f"T={config['cycles']}, n={config.get('latent_steps', config.get('steps'))}",
        f"{'variant':>10} | seeds | " + " | ".join(f"{m:>17}" for m in metrics),
    ]
    for variant, rows in results.items():
        cells = []
        for m in metrics:
            mean, std = _mean_std([r[m] for r in rows])
            cells.append(f"{mean:8.4f} ± {std:6.4f}")
        lines.append(f"{variant:>10} | {len(rows):5d} | " + " | ".join(cells))
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="sudoku6-cpu", choices=PRESETS.names())
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=0, help="optimizer steps (0: the preset's)")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument("--smoke", action="store_true", help="1 seed x 2 variants, 40 steps")
    parser.add_argument("--out", default=None, help="write all results as JSON here")
    parser.add_argument("--merge", nargs="*", default=None, help="print the table of JSON files")
    args = parse_with_threads(parser)
    if args.merge:
        config, results = None, {}
        for path in args.merge:
            data = json.loads(Path(path).read_text())
            config = config or data["config"]
            for variant, rows in data["results"].items():
                results.setdefault(variant, []).extend(rows)
        print(table(config, results))
        return
    if args.smoke:
        args.variants, args.seeds, args.steps = args.variants[:2], args.seeds[:1], 40
    base = apply_overrides(PRESETS.build(args.preset), args.set)
    base = replace(base, progress=False, threads=0, checkpoint_every=0, eval_every=0,
                   train_steps=args.steps or base.train_steps)  # fmt: skip
    results: dict[str, list[dict]] = {v: [] for v in args.variants}
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for variant in args.variants:
            for seed in args.seeds:
                cfg = replace(base, seed=seed, **VARIANTS[variant])
                t = time.perf_counter()
                ev = train(cfg, Path(tmp) / f"{variant}-{seed}")["eval"]
                row = {"seed": seed, "metrics": ev["metrics"], "wall_s": time.perf_counter() - t}
                row.update({m: ev[m][-1] for m in ev["metrics"]})
                results[variant].append(row)
                shown = "  ".join(f"{m} {row[m]:.4f}" for m in ev["metrics"])
                print(f"{variant:>10} seed {seed}: {shown}  ({row['wall_s']:.0f} s)", flush=True)
    total = time.perf_counter() - t_all
    print()
    print(table(base.to_dict(), results))
    runs = sum(len(r) for r in results.values())
    print(f"total {total:.0f} s for {runs} runs ({total / max(runs, 1):.0f} s per run)")
    if args.out:
        Path(args.out).write_text(json.dumps({"config": base.to_dict(), "results": results},
                                             indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
