"""``rimppl plot``: the training loss, accuracy per supervision step, and held-out accuracy over
training, as PNG.

rimppl plot runs/s4                       # runs/s4/loss_over_training.png,
                                          # runs/s4/accuracy_per_step.png and
                                          # runs/s4/accuracy_over_training.png
rimppl plot runs/s4/eval-step500/results.json
rimppl plot runs/s4/eval-step500-smc-K16-verifier/results.json   # particles vs baselines

Needs matplotlib (``pip install 'rimppl[plot]'``). The plots name the weights they show (the
EMA copy or the raw weights) and use integer axes for steps.
"""

from __future__ import annotations

import json
from pathlib import Path

from rimppl.cli.app import UsageError
from rimppl.evaluation.compare import ROW_FIELDS
from rimppl.training.metrics import read_records


def add_parser(sub):
    p = sub.add_parser(
        "plot",
        help="loss and accuracy plots (PNG) of a run folder or eval results",
        description="Training loss and accuracy per supervision step and over training, as "
        "PNG files; needs matplotlib (pip install 'rimppl[plot]').",
    )
    p.add_argument("run", help="a run folder (with metrics.jsonl) or an eval results.json")
    p.add_argument("--out", default=None, help="folder for the PNGs (default: beside the input)")
    return p


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.ticker import MaxNLocator
    except ImportError:
        raise UsageError(
            "plotting needs matplotlib: pip install 'rimppl[plot]' (the numbers are in "
            "eval.csv / results.json)"
        ) from None
    return plt, MaxNLocator


def plot_accuracy(results: dict, path, title: str = "") -> str:
    """Each metric against the supervision step; ``results`` is {weights: score_steps()} or
    one score_steps() dict (an eval record)."""
    plt, MaxNLocator = _pyplot()
    if "metrics" in results:
        results = {results.get("weights", "ema"): results}
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for kind, res in results.items():
        steps = range(1, len(res[res["metrics"][0]]) + 1)
        for m in res["metrics"]:
            label = f"{m} ({_weights_label(kind)})"
            ax.plot(
                steps, res[m], marker="o", label=label, linestyle="-" if kind != "raw" else "--"
            )
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("supervision step")
    ax.set_ylabel("held-out accuracy")
    ax.set_ylim(0, 1.02)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return f"wrote {path}"


def plot_training(evals: list[dict], path, title: str = "") -> str:
    """The final-supervision-step value of each metric against the training step."""
    plt, MaxNLocator = _pyplot()
    metrics = evals[-1].get("metrics") or ["exact"]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    steps = [r["step"] for r in evals]
    for m in metrics:
        ax.plot(steps, [r[m][-1] for r in evals], marker="o", label=m)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("training step (optimizer updates)")
    ax.set_ylabel("held-out accuracy, last supervision step")
    ax.set_ylim(0, 1.02)
    weights = {r.get("weights", "ema") for r in evals}
    ax.set_title(title or f"held-out accuracy ({', '.join(map(_weights_label, sorted(weights)))})")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return f"wrote {path}"


def plot_loss(trains: list[dict], path, title: str = "") -> str:
    """The training loss (and its two terms: the answer's cross-entropy, the halting loss)
    against the training step, on a log scale when every value is positive."""
    plt, MaxNLocator = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    steps = [r["step"] for r in trains]
    labels = {"loss": "loss", "lm_loss": "answer cross-entropy", "q_loss": "halting loss"}
    shown = [k for k in labels if all(k in r for r in trains)]
    for key in shown:
        ax.plot(
            steps, [r[key] for r in trains], label=labels[key], linewidth=2 if key == "loss" else 1
        )
    if all(r[k] > 0 for r in trains for k in shown):
        ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("training step (optimizer updates)")
    ax.set_ylabel("training loss (per row)")
    ax.set_title(title or "training loss")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return f"wrote {path}"


def plot_particles(results: dict, path, title: str = "") -> str:
    """One bar per (method, decoder) row of a particle evaluation: its first metric (exact
    match) with the network calls per problem, so equal-compute rows are compared at a glance;
    ``results`` is {weights: rows}."""
    plt, _ = _pyplot()
    kinds = list(results)
    rows = results[kinds[0]]
    metric = next(k for k in rows[0] if k not in ROW_FIELDS)
    colours = {"unroll": "tab:gray", "independent": "tab:blue", "smc": "tab:red"}
    fig, axes = plt.subplots(
        1, len(kinds), figsize=(6.5 * len(kinds), 0.35 * len(rows) + 1.4), squeeze=False
    )
    for ax, kind in zip(axes[0], kinds, strict=True):
        rows = results[kind]
        labels = [
            f"{r['method']} {r['decoder']} (K={r['particles']}, {r['calls']} calls)" for r in rows
        ]
        values = [r[metric] for r in rows]
        ax.barh(
            range(len(rows)), values, color=[colours.get(r["method"], "tab:green") for r in rows]
        )
        ax.set_yticks(range(len(rows)), labels, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlim(0, 1.02)
        ax.set_xlabel(f"held-out {metric}")
        ax.set_title(f"{title} ({_weights_label(kind)})".strip())
        for i, v in enumerate(values):
            ax.text(min(v, 0.9) + 0.01, i, f"{v:.3f}", va="center", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return f"wrote {path}"


def _weights_label(kind: str) -> str:
    return {"ema": "EMA weights", "raw": "raw weights"}.get(kind, kind)


def plot_run(run, out=None) -> list[str]:
    """The plots of a run folder or an eval results.json; returns what was written."""
    run = Path(run)
    if not run.exists():
        raise UsageError(f"{run} does not exist: pass a run folder (the --out of rimppl train) "
                         "or an eval results.json")  # fmt: skip
    if run.is_file() and run.suffix == ".json":
        try:
            payload = json.loads(run.read_text())
            results = payload["results"]
        except (ValueError, KeyError, TypeError):
            raise UsageError(f"{run} is not a results.json that rimppl eval wrote") from None
        folder = Path(out) if out else run.parent
        folder.mkdir(parents=True, exist_ok=True)
        title = f"{payload.get('program', '')} step {payload.get('step', '?')}".strip()
        if "particles" in payload:  # rimppl eval --interpreter smc: rows, not steps
            if not results or not all(isinstance(v, list) and v for v in results.values()):
                raise UsageError(f"{run} holds no particle rows")
            return [plot_particles(results, folder / "particles.png", title)]
        return [plot_accuracy(results, folder / "accuracy_per_step.png", title)]
    if not run.is_dir():
        raise UsageError(f"{run} is neither a run folder nor an eval results.json")
    metrics = run / "metrics.jsonl"
    if not metrics.is_file():
        raise UsageError(
            f"{run} holds no metrics.jsonl, so it is not a training run folder: pass the --out "
            "of rimppl train, or an eval results.json"
        )
    records = read_records(metrics)
    trains = [r for r in records if r["kind"] == "train" and "loss" in r]
    evals = [r for r in records if r["kind"] == "eval"]
    if not trains and not evals:
        raise UsageError(f"{metrics} holds no records yet: has the run logged a step?")
    folder = Path(out) if out else run
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    if trains:
        written.append(plot_loss(trains, folder / "loss_over_training.png"))
    if not evals:
        written.append(f"no accuracy plots: {metrics} holds no eval records yet")
        return written
    last = evals[-1]
    written.append(plot_accuracy(last, folder / "accuracy_per_step.png", f"step {last['step']}"))
    written.append(plot_training(evals, folder / "accuracy_over_training.png"))
    return written


def run(args) -> None:
    for message in plot_run(args.run, args.out):
        print(message)
