"""The reweighting benchmark's report from run records: tables, paired tests, curves.

Records (``_variant_runs.run_one``) are grouped into tables by (preset, steps, --set); within a
table every run must share the preset's config but for the variant's own fields and the seed
(records that differ otherwise are refused, naming the files: nothing is mixed). The same run
found twice (a folder merged with a copy of itself) counts once if the records are equal and
is refused if they differ. The order records come in changes nothing: a merge of slices
gives the table of one run.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from _paired_stats import mean_se, paired, seeds_needed
from _variant_runs import BASELINE, VARIANTS, table_dir

from rimppl.training.config import TrainConfig

VARIANT_FIELDS = {"program", "reweighter", "alpha", "k", "seed"}
PAIRED_METRICS = ("exact", "valid_optimal")  # the ones the paired test is run on, if present


class RecordError(ValueError):
    """Records that cannot go into one table (the message names the files)."""


def _table_key(record: dict) -> tuple:
    k = record["key"]
    return (k["preset"], k["steps"], tuple(k["set"]))


def _shared(record: dict) -> dict:
    # read through TrainConfig, so a field added after a record was written compares at its
    # default (a record made before training under noise existed is a noise-0 run)
    config = TrainConfig.from_dict(record["config"], where=record.get("_file", "record")).to_dict()
    shared = {k: v for k, v in config.items() if k not in VARIANT_FIELDS}
    shared["bf16"] = precision(record)  # what ran, not the setting: auto and off can be fp32
    return shared


def precision(record: dict) -> str:
    """``bf16`` or ``fp32``: what the run computed in. A record without the field was made
    before runs recorded it, with bf16=auto, and ran in fp32: until that commit every bf16
    training step crashed (wide_linear's backward mixed bf16 and fp32), so none could be bf16."""
    used = record.get("bf16")
    if used is None:
        return "fp32"
    return "bf16" if str(used).startswith("on") else "fp32"


def _runs(records: list[dict]) -> dict[tuple[str, int], dict]:
    """(variant, seed) -> its record, checked: one config, no conflicting duplicates."""
    runs: dict[tuple[str, int], dict] = {}
    first = records[0]
    for r in records:
        if _shared(r) != _shared(first):
            diff = sorted(k for k in _shared(r) if _shared(r)[k] != _shared(first).get(k))
            raise RecordError(f"{r['_file']} and {first['_file']}: configs differ in {diff}; "
                              "they belong to different tables")  # fmt: skip
        key = (r["key"]["variant"], r["key"]["seed"])
        old = runs.get(key)
        if old is not None and _strip(old) != _strip(r):
            raise RecordError(f"{old['_file']} and {r['_file']}: two different records of "
                              f"{key[0]} seed {key[1]}; keep one")  # fmt: skip
        runs.setdefault(key, r)
    return runs


def _strip(record: dict) -> dict:
    return {k: v for k, v in record.items() if k != "_file"}


def _order(variants) -> list[str]:
    known = list(VARIANTS)
    return sorted(variants, key=lambda v: (known.index(v) if v in known else len(known), v))


def _fmt(xs: list[float], scale: float = 100.0) -> str:
    """Mean ± s.e. of ``xs``; the mean alone for one value (one seed has no spread)."""
    mean, se = mean_se(xs)
    return f"{scale * mean:.1f} ± {scale * se:.1f}" if len(xs) > 1 else f"{scale * mean:.1f}"


def _paired_cell(runs, variant, metric, base: str = BASELINE) -> tuple[str, str, str]:
    seeds = sorted(s for v, s in runs if v == variant and (base, s) in runs)
    if variant == base or len(seeds) < 1:
        return "", "", ""
    a = [runs[variant, s]["final"][metric] for s in seeds]
    b = [runs[base, s]["final"][metric] for s in seeds]
    d = paired(a, b)
    p = "" if d.p is None else f"{d.p:.3f}"
    need = seeds_needed(d.mean, d.sd) if d.n >= 2 else None
    need_s = "-" if need is None else (f"{need} (have {d.n})" if need > d.n else f"≤ {d.n}")
    spread = f" ± {100 * d.se:.1f}" if d.n > 1 else ""
    return f"{100 * d.mean:+.1f}{spread} (n={d.n})", p, need_s


def _delta_columns(tested) -> list[str]:
    """The paired test's three columns per tested metric."""
    return [c for m in tested for c in (f"Δ {m}", "p", "seeds")]


def _time_cell(runs, variant) -> str:
    seeds = sorted(s for v, s in runs if v == variant and (BASELINE, s) in runs)
    own = [runs[variant, s]["train_s"] for s in seeds]
    base = [runs[BASELINE, s]["train_s"] for s in seeds]
    return f"{sum(own) / sum(base):.2f}" if seeds else ""


def table(records: list[dict]) -> str:
    """The markdown table of one (preset, steps, set)'s records."""
    runs = _runs(records)
    cfg, metrics = records[0]["config"], records[0]["metrics"]
    tested = [m for m in metrics if m in PAIRED_METRICS] or metrics[:1]
    k = records[0]["key"]
    sets = " --set " + " ".join(k["set"]) if k["set"] else ""
    head = (f"**{k['preset']}**, {k['steps']} steps{sets}: {cfg['task']} "
            f"{cfg['task_options']}, batch {cfg['batch_size']}, N_sup "
            f"{cfg['max_sup_steps']}, D={cfg['dim']}, T={cfg['cycles']}, n={cfg['latent_steps']}; "
            f"held-out metrics in %, weights {records[0]['weights']}, mean ± s.e. over seeds; "
            f"Δ = paired difference to {BASELINE} on the seeds both have, p = two-sided paired "
            "t-test, seeds = seeds for 80% power at 5% for a true difference of the measured Δ "
            "and spread (-: one seed, or Δ = 0); time = seconds in optimizer steps per run "
            "(no set-up, no evaluations) / TRM's, same seeds; the lookback rows below pair "
            "RIMformer's longer lookback against the shorter on their shared seeds "
            "(Q3)")  # fmt: skip
    cols = ["variant", "seeds", *metrics, *_delta_columns(tested), "step s/run", "time × TRM"]
    lines = [head, "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for variant in _order({v for v, _ in runs}):
        rows = [runs[v, s] for v, s in sorted(runs) if v == variant]
        cells = [variant, str(len(rows))]
        cells += [_fmt([r["final"][m] for r in rows]) for m in metrics]
        for m in tested:
            cells += _paired_cell(runs, variant, m)
        cells += [f"{mean_se([r['train_s'] for r in rows])[0]:.0f}", _time_cell(runs, variant)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines + _lookback_lines(runs, tested))


# Q3 asks whether a longer lookback helps, so RIMformer's lookbacks are also paired with each
# other (the longer against the shorter), not only each against TRM.
LOOKBACKS = ("rimformer-k1", "rimformer-k4", "rimformer-kall")


def _lookback_lines(runs, tested) -> list[str]:
    """Rows 'longer - shorter' for every pair of lookbacks run on a shared seed (Q3)."""
    have = [v for v in LOOKBACKS if any(r == v for r, _ in runs)]
    pairs = [(long, short) for i, short in enumerate(have) for long in have[i + 1 :]
             if any(v == long and (short, s) in runs for v, s in runs)]  # fmt: skip
    if not pairs:
        return []
    cols = ["lookback (Q3)", *_delta_columns(tested)]
    lines = ["", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for a, b in pairs:
        cells = [f"{a} − {b}"]
        for m in tested:
            cells += _paired_cell(runs, a, m, base=b)
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def curves(records: list[dict]) -> list[dict]:
    """Learning-curve rows: (preset, steps, variant, step) -> mean and s.e. of each metric."""
    runs = _runs(records)
    rows = []
    for variant in _order({v for v, _ in runs}):
        mine = [runs[v, s] for v, s in sorted(runs) if v == variant]
        steps = sorted({p["step"] for r in mine for p in r["curve"]})
        for step in steps:
            points = [p for r in mine for p in r["curve"] if p["step"] == step]
            row = dict(preset=mine[0]["key"]["preset"], train_steps=mine[0]["key"]["steps"],
                       variant=variant, step=step, seeds=len(points))  # fmt: skip
            for m in mine[0]["metrics"]:
                mean, se = mean_se([p[m] for p in points])
                row[m], row[f"{m}_se"] = mean, (se if len(points) > 1 else "")  # no spread
            rows.append(row)
    return rows


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    columns = list(dict.fromkeys(k for r in rows for k in r))
    writer = csv.DictWriter(buf, columns)
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def plot(rows: list[dict], path: Path, metric: str) -> bool:
    """One PNG: ``metric`` (mean ± s.e. over seeds) vs training step, a line per variant.
    False when matplotlib is not installed (the CSV holds the same numbers)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        x = [r["step"] for r in mine]
        y = [100 * r[metric] for r in mine]
        e = [100 * (r[f"{metric}_se"] or 0.0) for r in mine]
        ax.plot(x, y, marker="o", ms=3, label=f"{variant} (n={max(r['seeds'] for r in mine)})")
        low, high = (
            [a - b for a, b in zip(y, e, strict=True)],
            [a + b for a, b in zip(y, e, strict=True)],
        )
        ax.fill_between(x, low, high, alpha=0.15)
    title = f"{rows[0]['preset']}, {rows[0]['train_steps']} steps: mean ± s.e. over seeds"
    ax.set(xlabel="training step", ylabel=f"held-out {metric} (%), EMA weights", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def report(records: list[dict], out: Path | None = None) -> str:
    """Every table of ``records`` (markdown); with ``out``, also writes there table.md and per
    table a curves CSV and a PNG of the headline metric's learning curve."""
    if not records:
        raise RecordError("no run records to report")
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault(_table_key(r), []).append(r)
    text = "\n\n".join(table(groups[k]) for k in sorted(groups))
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "table.md").write_text(text + "\n")
        for key in sorted(groups):
            name = table_dir(Path(), key[0], key[1], list(key[2])).name
            rows = curves(groups[key])
            (out / f"curves-{name}.csv").write_text(_csv(rows))
            plot(rows, out / f"curves-{name}.png", groups[key][0]["metrics"][0])
    return text
