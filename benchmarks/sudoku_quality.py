"""Held-out Sudoku quality of the RIM family under one budget: mean ± std over seeds.

Variants (same preset, same optimizer steps, same held-out puzzles; only the program and the
Reweighter change):

    trm         TRM: SimRIM-S, identity Reweighter
    rima        RIMA: gated EMA on z and y (alpha = sigmoid(Linear(candidate)))
    rimformer   RIMformer: k-lookback transformer Reweighter
    ema         fixed-alpha EMA (alpha 0.5)
    learnable   learnable-scalar EMA

Each (variant, seed) is one training run (``rimppl.training.trainer.train``); the table shows
the final EMA-weights evaluation after N_sup supervision steps: exact match and blank-cell
accuracy. The full table (5 variants x 3 seeds on sudoku6-cpu: 6x6 grids with 18 blanks,
500 steps each, EMA 0.99) took about 550 s per run on one thread of a 2-core CPU (RIMformer
900 s), 2.5 h in sequence; slices of it (``--variants trm``, ``--variants rima``, ...) run in
parallel, one per core. ``--smoke`` runs 1 seed x 2 variants for 40 steps.

    python benchmarks/sudoku_quality.py                       # the full table
    python benchmarks/sudoku_quality.py --smoke               # a minute
    python benchmarks/sudoku_quality.py --variants trm rima --seeds 0 1 2 --steps 500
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

from rimppl.training.presets import PRESETS, apply_overrides  # noqa: E402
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="sudoku6-cpu", choices=sorted(PRESETS))
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=500, help="optimizer steps per run")
    # A 500-step budget: an EMA of 0.99 (a 100-step window) forgets the initial weights.
    parser.add_argument("--set", nargs="*", default=["ema_rate=0.99"], metavar="KEY=VALUE")
    parser.add_argument("--smoke", action="store_true", help="1 seed x 2 variants, 40 steps")
    parser.add_argument("--out", default=None, help="write all results as JSON here")
    args = parse_with_threads(parser)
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
                summary = train(cfg, Path(tmp) / f"{variant}-{seed}")
                ev = summary["eval"]
                row = {"seed": seed, "exact": ev["exact"][-1], "blank": ev["blank"][-1],
                       "cell": ev["cell"][-1], "wall_s": time.perf_counter() - t}  # fmt: skip
                results[variant].append(row)
                print(f"{variant:>10} seed {seed}: exact {row['exact']:.4f}  blank "
                      f"{row['blank']:.4f}  ({row['wall_s']:.0f} s)", flush=True)  # fmt: skip
    total = time.perf_counter() - t_all
    print(f"\n{args.preset}, grid {base.grid}, {base.num_blanks} blanks, {base.train_steps} steps, "
          f"batch {base.batch_size}, N_sup {base.max_sup_steps}, seeds {args.seeds}, "
          f"{base.test_size} held-out puzzles")  # fmt: skip
    print(f"{'variant':>10} | {'exact match':>17} | {'blank-cell acc':>17}")
    for variant, rows in results.items():
        em, es = _mean_std([r["exact"] for r in rows])
        bm, bs = _mean_std([r["blank"] for r in rows])
        print(f"{variant:>10} | {em:8.4f} ± {es:6.4f} | {bm:8.4f} ± {bs:6.4f}")
    runs = sum(len(r) for r in results.values())
    print(f"total {total:.0f} s for {runs} runs ({total / max(runs, 1):.0f} s per run)")
    if args.out:
        Path(args.out).write_text(json.dumps({"config": base.to_dict(), "results": results},
                                             indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
