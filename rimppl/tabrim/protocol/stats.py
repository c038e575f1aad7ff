"""The protocol's statistics: mean ± std per method, paired differences, the gap recovered.

Over the seeds at the main noise level: each method's AUC-ROC / AUC-PR mean and sample std,
TabRIM − direct (and TabRIM − every other method) paired over the seeds both ran, with its
standard error, and the share of the noise gap (clean − direct) each method recovers.

>>> _stats([0.8, 0.9])["mean"], _stats([0.8])["std"]
(0.8500000000000001, 0.0)
"""

from __future__ import annotations

import numpy as np

from rimppl.tabrim.protocol.config import METHODS, Config


def summarise(
    cfg: Config, name: str, rows: list[dict], lost: dict, notes: list, record: dict
) -> dict:
    """Mean ± std per method at the main level, paired TabRIM − direct, the gap recovered."""
    level = cfg.noise
    per = per_method(rows, level)
    out = {
        "dataset": name,
        "noise": level,
        "seeds_done": len({r["seed"] for r in rows}),
        "seeds_lost": {str(k): v for k, v in lost.items()},
        "methods": per,
        "notes": notes,
        "config": record,
    }
    if "tabrim" in per and "direct" in per:
        out["paired"] = {m: _paired_vs_direct(rows, per, level, m) for m in ("auc_roc", "auc_pr")}
    if "tabrim" in per:  # TabRIM against every other method, paired over the same seeds
        out["paired_vs"] = {
            method: paired(rows, "tabrim", method, level, "auc_roc")
            for method in per
            if method not in ("tabrim", "clean")
        }
    tabrim = [r for r in rows if r["method"] == "tabrim" and np.isclose(r["noise"], level)]
    seconds, ess = [r["seconds"] for r in tabrim], [r["ess"] for r in tabrim]
    out["tabrim_seconds"] = _stats(seconds) if seconds else None
    out["tabrim_median_ess"] = _stats(ess) if ess and not np.isnan(ess).all() else None
    out["levels"] = {
        method: {
            f"{lv:g}": float(
                np.mean(
                    [
                        r["auc_roc"]
                        for r in rows
                        if r["method"] == method and np.isclose(r["noise"], lv)
                    ]
                )
            )
            for lv in cfg.all_levels
        }
        for method in METHODS
        if method != "clean" and any(r["method"] == method for r in rows)
    }
    return out


def per_method(rows: list[dict], level: float) -> dict:
    """{method: seeds, auc_roc and auc_pr stats} at ``level`` (``clean`` at 0)."""
    per = {}
    for method in METHODS:
        lv = 0.0 if method == "clean" else level
        sel = sorted(
            (r for r in rows if r["method"] == method and np.isclose(r["noise"], lv)),
            key=lambda r: r["seed"],
        )
        if sel:
            per[method] = {
                "seeds": [r["seed"] for r in sel],
                **{m: _stats([r[m] for r in sel]) for m in ("auc_roc", "auc_pr")},
            }
    return per


def paired(rows: list[dict], a: str, b: str, level: float, metric: str) -> dict:
    """a − b over the seeds both ran: mean, standard error (NaN with one seed), n."""
    x, y = _by_seed(rows, a, level, metric), _by_seed(rows, b, level, metric)
    diff = np.array([x[s] - y[s] for s in sorted(set(x) & set(y))])
    se = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan")
    return {"mean": float(diff.mean()), "se": se, "n": len(diff)}


def _paired_vs_direct(rows: list[dict], per: dict, level: float, metric: str) -> dict:
    """TabRIM − direct; sets each method's share of the gap (clean − direct) recovered."""
    t, d = _by_seed(rows, "tabrim", level, metric), _by_seed(rows, "direct", level, metric)
    c = _by_seed(rows, "clean", 0.0, metric)
    common = sorted(set(t) & set(d))
    gap = np.mean([c[s] for s in common]) - np.mean([d[s] for s in common])
    for stats in per.values():
        stats.setdefault("gap_recovered", {})[metric] = (
            float((stats[metric]["mean"] - per["direct"][metric]["mean"]) / gap)
            if gap > 0
            else None
        )
    return paired(rows, "tabrim", "direct", level, metric)


def _by_seed(rows, method, level, metric) -> dict[int, float]:
    return {
        r["seed"]: r[metric]
        for r in rows
        if r["method"] == method and np.isclose(r["noise"], level)
    }


def _stats(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    return {
        "mean": float(v.mean()),
        "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
        "n": int(v.size),
    }
