"""TabRIM's cost against rows and features: one seed of the protocol on synthetic tables.

    python benchmarks/tabrim_scaling.py                       # the rows and features sweeps
    python benchmarks/tabrim_scaling.py --cells 10000x50      # one cell (rows x features)
    python benchmarks/tabrim_scaling.py --from-results        # print what is done, run nothing

Each cell is one seed of ``rimppl tabular``'s protocol (rimppl.tabrim.protocol.seed.run_seed)
at 25% noise, the default backend (sklearn) and configuration, with ``--select`` (TabRIM's
default under test: direct or TabRIM chosen by inner CV) unless ``--no-select``, on a synthetic
table of that many rows and features (half categorical with 3 codes, half numeric, all driven
by 3 latent factors, so the conditionals have something to find; the target a logistic of the
factors). Timed per cell: the conditionals' fit, TabRIM's row (selection + Gibbs), the three
baselines, and the seed in all. The growth exponent is the slope of log(seconds) against
log(rows) (features fixed) and against log(features) (rows fixed), least squares over the
sweep's cells. CPU seconds (this process, one thread) are the figure to compare: on shared
cores the wall clock measures the other jobs too (the load average is recorded per cell).

Results go to ``<out>/<rows>x<features>[_noselect].json``, one file per cell, so a rerun skips
the finished cells (the session can end at any time).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from rimppl.models.tabular.conditionals import get_backend
from rimppl.tabrim.data.sources import Source
from rimppl.tabrim.data.table import Table
from rimppl.tabrim.protocol import Config
from rimppl.tabrim.protocol.seed import run_seed

ROWS = (100, 1000, 10_000, 100_000)  # at FEATURES_AT features
FEATURES = (5, 20, 50, 100)  # at ROWS_AT rows
FEATURES_AT, ROWS_AT = 20, 1000
TARGET = (10_000, 50)  # the target: under a minute per seed on 2 cores


def synthetic(rows: int, features: int, seed: int = 0) -> Table:
    """A mixed table: half categorical (3 codes) half numeric, from 3 latent factors."""
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(rows, 3))
    n_cat = features // 2
    cols, kinds, cats = [], [], []
    for j in range(features):  # a loop over features, not rows
        w = rng.normal(size=3)
        if j < n_cat:  # argmax of three noisy scores: a categorical that follows the factors
            scores = z @ rng.normal(size=(3, 3)) + rng.gumbel(size=(rows, 3))
            cols.append(scores.argmax(1).astype(float))
            kinds.append("categorical")
            cats.append(("a", "b", "c"))
        else:
            cols.append(np.round(z @ w + rng.normal(scale=0.7, size=rows), 2))
            kinds.append("numeric")
            cats.append(None)
    y = (rng.random(rows) < 1 / (1 + np.exp(-(z @ np.array([1.5, -1.0, 0.5]))))).astype(int)
    names = tuple(f"f{j}" for j in range(features))
    return Table(names, tuple(kinds), tuple(cats), np.stack(cols, 1), y, "y", ("neg", "pos"))


def measure(rows: int, features: int, select: bool) -> dict:
    """Seconds of one seed on the synthetic (rows, features) table, split by stage."""
    table = synthetic(rows, features)
    cfg = Config(source=Source(dataset="cleveland"), seeds=1, levels=(), noise=0.25,
                 plot=False, select=select)  # fmt: skip
    stamps: dict[str, float] = {}
    start, cpu = time.perf_counter(), time.process_time()

    def progress(done: int, total: int, stage: str) -> None:
        if stage not in stamps:  # a new stage: say so (a 100,000-row seed takes minutes)
            print(f"  {rows}x{features}: step {done}/{total} {stage}", file=sys.stderr)
        stamps[stage] = time.perf_counter() - start  # the last time each stage moved

    out, _ = run_seed(cfg, table, get_backend("sklearn"), seed=0, progress=progress)
    total, cpu = time.perf_counter() - start, time.process_time() - cpu
    by = {r["method"]: r for r in out if r["noise"] > 0}
    return dict(rows=rows, features=features, select=select, fit=stamps["fit"],
                tabrim=by["tabrim"]["seconds"], total=total, cpu=cpu,
                choice=by["tabrim"]["choice"], auc_direct=by["direct"]["auc_roc"],
                auc_tabrim=by["tabrim"]["auc_roc"], threads=torch.get_num_threads(),
                load=os.getloadavg()[0], cores=os.cpu_count())  # fmt: skip


def slope(points: list[tuple[float, float]]) -> float:
    """Least-squares slope of log(seconds) on log(size)."""
    if len(points) < 2:
        return float("nan")
    x, y = np.log([p[0] for p in points]), np.log([p[1] for p in points])
    return float(np.polyfit(x, y, 1)[0])


def report(cells: list[dict]) -> str:
    lines = ["| rows | features | fit s | TabRIM s (selection + Gibbs) | seed s | seed CPU s "
             "| choice |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in sorted(cells, key=lambda c: (c["rows"], c["features"])):
        lines.append(f"| {c['rows']} | {c['features']} | {c['fit']:.1f} | {c['tabrim']:.1f} | "
                     f"{c['total']:.1f} | {c['cpu']:.1f} | {c['choice'] or '-'} |")  # fmt: skip
    for what in ("total", "cpu", "tabrim"):
        by_rows = [(c["rows"], c[what]) for c in cells if c["features"] == FEATURES_AT]
        by_feat = [(c["features"], c[what]) for c in cells if c["rows"] == ROWS_AT]
        if len(by_rows) < 2 and len(by_feat) < 2:  # one cell per axis: no growth to fit
            continue
        lines.append(f"\n{what}: seconds ~ rows^{slope(by_rows):.2f} (at {FEATURES_AT} features), "
                     f"~ features^{slope(by_feat):.2f} (at {ROWS_AT} rows)")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cells", default=None, help="rows x features, e.g. 1000x20,10000x50")
    p.add_argument("--no-select", action="store_true", help="TabRIM always on (no selection)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "tabrim-scaling"))
    p.add_argument("--from-results", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    select = not args.no_select
    if args.cells:
        cells = [tuple(int(v) for v in c.split("x")) for c in args.cells.split(",")]
    else:
        cells = [(r, FEATURES_AT) for r in ROWS] + [(ROWS_AT, f) for f in FEATURES] + [TARGET]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    suffix = "" if select else "_noselect"
    done = []
    for rows, features in dict.fromkeys(cells):
        path = out / f"{rows}x{features}{suffix}.json"
        if not path.exists() and not args.from_results:
            path.write_text(json.dumps(measure(rows, features, select), indent=1) + "\n")
        if path.exists():
            done.append(json.loads(path.read_text()))
    print(report(done))
    target = [c for c in done if (c["rows"], c["features"]) == TARGET]
    if target:  # CPU seconds: what an idle machine's wall clock would show on one thread
        c = target[0]
        load = f"load {c['load']:.1f} on {c['cores']} cores" if "load" in c else "load unknown"
        print(f"\n{TARGET[0]} x {TARGET[1]}: {c['cpu']:.1f} CPU s per seed "
              f"({'under' if c['cpu'] < 60 else 'over'} a minute), {c['total']:.1f} s wall "
              f"({load})")  # fmt: skip


if __name__ == "__main__":
    main()
