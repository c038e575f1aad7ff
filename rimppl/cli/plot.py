"""``rimppl plot``: accuracy per supervision step (and over training) as PNG."""

from __future__ import annotations

import json
from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("plot", help="accuracy per supervision step PNG from a run directory")
    p.add_argument("run", help="run directory (with metrics.jsonl) or an eval JSON")
    p.add_argument("--out", default=None, help="PNG path (default RUN/accuracy_per_step.png)")
    return p


def plot_accuracy(result: dict, path, title: str = "") -> str:
    """Exact match and cell accuracies against the supervision step, as a PNG (matplotlib,
    the ``plot`` extra); without matplotlib says where the numbers are instead."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return (
            "matplotlib is not installed (pip install 'rimppl[plot]'); the numbers are in eval.csv"
        )
    steps = range(1, len(result["exact"]) + 1)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for key in ("exact", "cell", "blank"):
        if key in result:
            ax.plot(steps, result[key], marker="o", label=key)
    ax.set_xlabel("supervision step")
    ax.set_ylabel("held-out accuracy")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return f"wrote {path}"


def plot_run(run, out=None) -> str:
    from rimppl.training.metrics import read_records

    run = Path(run)
    if run.suffix == ".json":
        result = json.loads(run.read_text())
        return plot_accuracy(result, out or run.with_suffix(".png"))
    evals = [r for r in read_records(run / "metrics.jsonl") if r["kind"] == "eval"]
    if not evals:
        raise SystemExit(f"no eval records in {run / 'metrics.jsonl'}")
    last = evals[-1]
    return plot_accuracy(last, out or run / "accuracy_per_step.png", f"step {last['step']}")


def run(args) -> None:
    print(plot_run(args.run, args.out))
