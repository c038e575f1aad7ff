"""The protocol's report: the rows as CSV, the summary as markdown and JSON, the plot.

A run folder holds ``seed-NNN.csv`` per finished seed (:func:`write_rows`; read back by
:func:`read_rows` when a rerun resumes) and, rewritten after every seed, ``results.csv``,
``summary.md`` (:func:`markdown`: the table with the paper's numbers beside), ``summary.json``
and ``auc_vs_noise.png`` (:func:`plot`).

>>> rows = [dict(seed=0, noise=0.25, method="tabrim", auc_roc=0.9, auc_pr=0.8, rate=0.25,
...              seconds=1.0, ess=float("nan"), dropped="")]
>>> read_rows(write_rows(rows))[0]["auc_roc"]
0.9
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from rimppl.files import atomic_write_text
from rimppl.models.tabular.extras import require
from rimppl.tabrim.protocol.config import METHODS, Config
from rimppl.tabrim.protocol.seed import FIELDS, TEXT_FIELDS
from rimppl.tabrim.protocol.stats import summarise

# The paper's table (TabPFN backend, 25% noise): (AUC-ROC, AUC-PR)
PAPER = {
    "cleveland": {"direct": (0.85, 0.83), "tabrim": (0.87, 0.84)},
    "ljubljana": {"direct": (0.63, 0.42), "tabrim": (0.74, 0.54)},
}


def write_rows(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(FIELDS), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def read_rows(text: str) -> list[dict]:
    out = []
    for r in csv.DictReader(io.StringIO(text)):
        # A field a file of an older version lacks (choice) reads as "" / NaN.
        out.append({k: (r.get(k) or "" if k in TEXT_FIELDS else float(r.get(k) or "nan"))
                    for k in FIELDS})  # fmt: skip
        out[-1]["seed"] = int(out[-1]["seed"])
    return out


LABELS = {
    "clean": "clean rows (backend, no noise)",
    "direct": "direct (backend on noisy rows)",
    "tabrim": "TabRIM",
    "logreg": "logistic regression",
    "logreg-aug": "logistic regression, noise-augmented",
    "impute-mask": "IterativeImputer + logreg (told the noise mask)",
}


def markdown(summary: dict) -> str:
    """The summary as a markdown table, the paper's numbers beside."""
    cfg = summary["config"]
    name, level = summary["dataset"], summary["noise"]
    paper = PAPER.get(name, {})
    lost = summary["seeds_lost"]
    lines = [
        f"### {name}: backend {cfg['backend']}, {cfg['form']} TabRIM ({cfg['variant']}, rate "
        f"{cfg['rate']}), noise {level:.0%}, {summary['seeds_done']} seeds"
        + (f" ({len(lost)} lost: {', '.join(lost)})" if lost else " (none lost)")
        + f", {cfg['chains']} chain(s), {cfg['burn_in']} burn-in + {cfg['samples']} kept sweeps"
        + (f", resample {cfg['resample']}" if cfg["form"] == "weighted" else ""),
        "",
        "| method | AUC-ROC | AUC-PR | gap recovered (ROC) | paper (TabPFN) ROC / PR |",
        "|---|---|---|---|---|",
    ]
    for method, st in summary["methods"].items():
        ref = paper.get(method)
        gap = (st.get("gap_recovered") or {}).get("auc_roc")
        gap_txt = "-" if gap is None or method == "clean" else f"{gap:+.0%}"
        ref_txt = f"{ref[0]:.2f} / {ref[1]:.2f}" if ref else "-"
        lines.append(
            f"| {LABELS.get(method, method)} | {_pm(st['auc_roc'])} | {_pm(st['auc_pr'])} | "
            f"{gap_txt} | {ref_txt} |"
        )
    if "paired" in summary:
        p = summary["paired"]
        roc, pr = p["auc_roc"], p["auc_pr"]
        lines += [
            "",
            "TabRIM − direct, paired over seeds (mean ± standard error): AUC-ROC "
            f"{_pm_se(roc)}, AUC-PR {_pm_se(pr)} "
            f"(n = {roc['n']}). Gap recovered: (method − direct) / (clean − direct).",
        ]
    vs = {m: d for m, d in summary.get("paired_vs", {}).items() if m != "direct"}
    if vs:
        parts = [f"{m} {_pm_se(d)}" for m, d in vs.items()]
        lines.append("TabRIM − baseline, AUC-ROC paired over seeds: " + ", ".join(parts) + ".")
    if summary.get("tabrim_seconds"):
        s = summary["tabrim_seconds"]
        lines.append(f"TabRIM time per run: {s['mean']:.2f}{_spread(s, '.2f')} s.")
    if summary.get("tabrim_median_ess"):
        e = summary["tabrim_median_ess"]
        kept = cfg["chains"] * cfg["samples"]
        lines.append(f"Weighted form: median ESS per row {e['mean']:.1f} (of {kept} kept states).")
    levels = summary.get("levels", {})
    if levels:
        lvs = list(next(iter(levels.values())))
        lines += [
            "",
            "AUC-ROC by noise level:",
            "",
            "| method | " + " | ".join(lvs) + " |",
            "|---|" + "---|" * len(lvs),
        ]
        for method, vals in levels.items():
            lines.append(f"| {method} | " + " | ".join(f"{vals[lv]:.3f}" for lv in lvs) + " |")
    if summary["notes"]:
        lines += ["", "Notes:"] + [f"- {n}" for n in dict.fromkeys(summary["notes"])]
    return "\n".join(lines) + "\n"


def _pm(stats: dict) -> str:
    """mean ± std; one seed has no spread, and says so rather than '± 0.000'."""
    if stats["n"] < 2:
        return f"{stats['mean']:.3f} (1 seed)"
    return f"{stats['mean']:.3f}{_spread(stats, '.3f')}"


def _spread(stats: dict, fmt: str) -> str:
    """' ± std', or nothing for one seed (a std it does not have)."""
    return f" ± {stats['std']:{fmt}}" if stats["n"] > 1 else ""


def _pm_se(paired: dict) -> str:
    """mean ± standard error of a paired difference; one seed has none ('± nan' before)."""
    if paired["n"] < 2:
        return f"{paired['mean']:+.3f} (1 seed: no standard error)"
    return f"{paired['mean']:+.3f} ± {paired['se']:.3f}"


def strict_json(value):
    """``value`` with every non-finite float (a one-seed standard error is NaN) as None, so
    the file is JSON that strict readers accept (null, not NaN).

    >>> strict_json({"se": float("nan"), "xs": [1.0, float("inf")], "n": 1})
    {'se': None, 'xs': [1.0, None], 'n': 1}
    """
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_aggregates(out: Path, cfg, name, rows, lost, notes, record) -> dict:
    summary = summarise(cfg, name, rows, lost, notes, record)
    atomic_write_text(out / "results.csv", write_rows(sorted(rows, key=lambda r: r["seed"])))
    text = json.dumps(strict_json(summary), indent=2, allow_nan=False)
    atomic_write_text(out / "summary.json", text + "\n")
    atomic_write_text(out / "summary.md", markdown(summary))
    return summary


def plot(rows: list[dict], path: Path, name: str, cfg: Config) -> None:
    matplotlib = require("matplotlib", "plot", "the AUC-vs-noise plot (or pass --no-plot)")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, metric in zip(axes, ("auc_roc", "auc_pr"), strict=True):
        for method in METHODS[1:]:
            sel = [r for r in rows if r["method"] == method]
            if not sel:
                continue
            levels = sorted({r["noise"] for r in sel})
            vals = [[r[metric] for r in sel if r["noise"] == lv] for lv in levels]
            mean, std = np.array([np.mean(v) for v in vals]), np.array([np.std(v) for v in vals])
            ax.plot(levels, mean, marker="o", label=method)
            if method in ("direct", "tabrim"):
                ax.fill_between(levels, mean - std, mean + std, alpha=0.15)
        ax.set_xlabel("fraction of test values replaced")
        ax.set_ylabel(metric.replace("_", "-").upper())
        ax.legend(fontsize=7)
    fig.suptitle(f"{name}, {cfg.backend} backend, {cfg.form} TabRIM")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
