"""The PFN pretraining curve: held-out AUC and loss vs synthetic tables seen, time per 1,000.

    python benchmarks/pfn_curve.py runs/pfn-v2/metrics.jsonl runs/pfn-v3/metrics.jsonl
    python benchmarks/pfn_curve.py models/checkpoints/pfn.metrics.jsonl --png curve.png

Reads the ``metrics.jsonl`` of ``rimppl pretrain-pfn`` runs (warm starts chain on: their
``tables_seen`` counts the init's tables) and prints one row per evaluation: tables seen,
held-out cross-entropy, accuracy and mean binary ROC AUC on the run's fixed held-out prior
tables, and the seconds per 1,000 training tables of that session on this machine (shared
cores, one thread: the figure includes waiting for the CPU).
"""

from __future__ import annotations

import argparse
import json


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("metrics", nargs="+", help="metrics.jsonl files, in training order")
    p.add_argument("--png", default=None, help="also plot held-out AUC vs tables seen")
    args = p.parse_args(argv)
    records = []
    for path in args.metrics:
        with open(path) as f:
            records += [json.loads(line) | {"run": path} for line in f if line.strip()]
    print("| tables seen | held-out loss | held-out acc | held-out AUC | s / 1k tables | run |")
    print("|---|---|---|---|---|---|")
    for r in records:
        speed = r.get("s_per_1k_tables")
        print(
            f"| {r['tables_seen']} | {r['held_out_loss']:.4f} | {r['held_out_acc']:.4f} | "
            f"{r['held_out_auc']:.4f} | {'-' if speed is None else f'{speed:.0f}'} | {r['run']} |"
        )
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.plot([r["tables_seen"] for r in records], [r["held_out_auc"] for r in records], "o-")
        ax.set_xlabel("synthetic tables seen")
        ax.set_ylabel("held-out ROC AUC")
        fig.tight_layout()
        fig.savefig(args.png, dpi=120)
        print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
