"""TabRIM on the development suite: every method on every suite table, paired differences.

    python benchmarks/tabrim_suite.py --seeds 5                 # every table, resumable
    python benchmarks/tabrim_suite.py --seeds 20 --tables pima,birthwt
    python benchmarks/tabrim_suite.py --from-results            # print what is done, run nothing
    python benchmarks/tabrim_suite.py --fixed                   # TabRIM without --select too
    python benchmarks/tabrim_suite.py --seeds 20 --no-select    # only TabRIM without --select

Each suite table (rimppl.tabrim.data.suite, never the paper's two) is one ``rimppl tabular``
run at 25% noise (sklearn backend, folded form) in ``<out>/<table>_<variant>``, resumable seed
by seed (more seeds extend a run; an interrupted run keeps its finished seeds). The variant
``select`` is ``--select`` (``Config.select``: direct or TabRIM chosen per seed by inner
cross-validation on the training rows); ``fixed`` is TabRIM as configured, always on (the
command line's default; at 20 seeds it beat ``select`` on every count, see README).

Printed: per table, each method's mean AUC-ROC ± standard error over seeds, then TabRIM − direct
and TabRIM − the best deployable baseline (logreg or logreg-aug, whichever has the higher mean
on that table), paired over seeds, ± SE; how often the selection chose TabRIM; and per
comparison the number of tables where TabRIM is significantly ahead (paired mean > 2 SE),
level, or behind (< −2 SE), with the mean over the suite.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from rimppl.tabrim.data.sources import Source
from rimppl.tabrim.data.suite import SUITE, load_suite
from rimppl.tabrim.protocol import Config, run
from rimppl.tabrim.protocol.report import read_rows

METHODS = ("direct", "logreg", "logreg-aug", "impute-mask", "tabrim")
DEPLOYABLE = ("logreg", "logreg-aug")  # impute-mask is told the noise mask: a reference only
NOISE = 0.25


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tables", default=",".join(SUITE), help="suite tables (CSV)")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--fixed", action="store_true", help="also run TabRIM without selection")
    p.add_argument("--no-select", action="store_true", help="run only TabRIM without selection "
                   "(the fixed variant; the select runs cost the inner folds' chains)")  # fmt: skip
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "tabrim-suite"))
    p.add_argument("--from-results", action="store_true", help="only print the runs in --out")
    args = p.parse_args(argv)
    tables = [t for t in args.tables.split(",") if t]
    unknown = sorted(set(tables) - set(SUITE))
    if unknown:
        p.error(f"unknown suite table(s) {unknown}; the suite: {', '.join(SUITE)}")
    variants = ([] if args.no_select else ["select"]) + (
        ["fixed"] if args.fixed or args.no_select else []
    )
    if not args.from_results:
        for variant in variants:
            for name in tables:
                print(f"== {name} ({variant}), {args.seeds} seeds", file=sys.stderr, flush=True)
                cfg = Config(source=Source(dataset=f"suite:{name}"), seeds=args.seeds,
                             levels=(), noise=NOISE, plot=False, select=variant == "select",
                             out=str(Path(args.out) / f"{name}_{variant}"))  # fmt: skip
                run(cfg, progress=_progress)
    for variant in ("select", "fixed"):
        found = {n: _rows(Path(args.out) / f"{n}_{variant}") for n in tables}
        found = {n: r for n, r in found.items() if r}
        if found:
            print(table(found, variant))


def _progress(event) -> None:
    if event.total == 0:  # a seed ended
        print(f"  {event.name}: seed {event.seed} {event.stage} ({event.finished}/"
              f"{event.seeds})", file=sys.stderr, flush=True)  # fmt: skip


def _rows(folder: Path) -> list[dict]:
    rows = []
    for path in sorted(folder.glob("seed-*.csv")):
        rows += read_rows(path.read_text())
    return [r for r in rows if r["method"] == "clean" or np.isclose(r["noise"], NOISE)]


def by_seed(rows: list[dict], method: str) -> dict[int, float]:
    return {r["seed"]: r["auc_roc"] for r in rows if r["method"] == method}


def paired(a: dict, b: dict) -> tuple[float, float, int]:
    """mean and standard error of a − b over the seeds both have."""
    d = np.array([a[s] - b[s] for s in sorted(set(a) & set(b))])
    se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
    return float(d.mean()), se, int(d.size)


def verdict(mean: float, se: float) -> str:
    if not np.isfinite(se):
        return "level"
    return "win" if mean > 2 * se else "loss" if mean < -2 * se else "level"


def table(found: dict[str, list[dict]], variant: str) -> str:
    head = ["table", "rows", "seeds"] + list(METHODS) + [
        "TabRIM − direct", "TabRIM − best deployable", "chose TabRIM"]  # fmt: skip
    lines = [f"### Suite, noise {NOISE:.0%}, sklearn backend, folded TabRIM ({variant}); "
             "AUC-ROC mean ± SE over seeds", "",
             "| " + " | ".join(head) + " |", "|---" * len(head) + "|"]  # fmt: skip
    tally = {"direct": [], "logreg-aug": [], "best": []}
    for name, rows in found.items():
        per = {m: by_seed(rows, m) for m in METHODS}
        cells = []
        for m in METHODS:
            v = np.array(list(per[m].values()))
            se = v.std(ddof=1) / np.sqrt(v.size) if v.size > 1 else float("nan")
            cells.append(f"{v.mean():.3f} ± {se:.3f}" if v.size else "-")
        best = max(DEPLOYABLE, key=lambda m: np.mean(list(per[m].values())))
        vs_d, vs_b = paired(per["tabrim"], per["direct"]), paired(per["tabrim"], per[best])
        tally["direct"].append(vs_d)
        tally["best"].append(vs_b)
        tally["logreg-aug"].append(paired(per["tabrim"], per["logreg-aug"]))
        choices = [r["choice"] for r in rows if r["method"] == "tabrim"]
        chose = sum(c.startswith("tabrim") for c in choices)
        n_rows = len(load_suite(name))
        lines.append(
            f"| {name} | {n_rows} | {vs_d[2]} | " + " | ".join(cells)
            + f" | {vs_d[0]:+.3f} ± {vs_d[1]:.3f} ({verdict(*vs_d[:2])})"
            + f" | {vs_b[0]:+.3f} ± {vs_b[1]:.3f} vs {best} ({verdict(*vs_b[:2])})"
            + f" | {chose}/{len(choices) if variant == 'select' else '-'} |"
        )  # fmt: skip
    lines.append("")
    for key, label in (("direct", "direct"), ("logreg-aug", "noise-augmented LR"),
                       ("best", "best deployable baseline per table")):  # fmt: skip
        counts = [verdict(m, s) for m, s, _ in tally[key]]
        mean = np.mean([m for m, _, _ in tally[key]])
        lines.append(
            f"TabRIM vs {label}: {counts.count('win')} ahead, {counts.count('level')} level, "
            f"{counts.count('loss')} behind (|paired mean| > 2 SE) of {len(counts)} tables; "
            f"mean difference over the suite {mean:+.4f}."
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
