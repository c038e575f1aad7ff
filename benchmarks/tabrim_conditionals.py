"""Which conditional models denoise best per unit of time: TabRIM (fixed, folded) on the suite.

    python benchmarks/tabrim_conditionals.py --seeds 3                 # every table, resumable
    python benchmarks/tabrim_conditionals.py --tables pima,birthwt --models logistic,pfn
    python benchmarks/tabrim_conditionals.py --from-results            # print, run nothing

Contenders (``--models``): ``logistic`` (the sklearn backend's default: a logistic regression
per categorical feature, a ridge per numeric one), ``boosting`` (the same backend with
histogram gradient boosting for every conditional) and ``pfn`` (the in-project PFN, its
shipped checkpoint, in context). Each (table, model, seed) is one seed of the protocol
(rimppl.tabrim.protocol.seed.run_seed) at 25% noise, TabRIM always on (no selection), no
baselines: what is measured is how much the conditionals let TabRIM recover over direct
prediction from the same backend, and what that costs. Printed per table and model: the mean
AUC-ROC of direct and TabRIM, the paired gain TabRIM − direct ± SE, and the seconds (CPU time
of this process: the fit and the Gibbs run, the machine's load aside); then per model the
gain averaged over the suite and per CPU second.

Results go to ``<out>/<table>_<model>_seed<k>.json``, one file per run (a rerun skips them).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from rimppl.models.tabular.conditionals import get_backend
from rimppl.tabrim.data.sources import Source
from rimppl.tabrim.data.suite import SUITE, load_suite
from rimppl.tabrim.machine import LEGACY_GIBBS
from rimppl.tabrim.protocol import Config
from rimppl.tabrim.protocol.seed import run_seed

# The settings its stored results were measured with (the first defaults: 4 chains, 5 burn-in,
# 10 kept sweeps; the logistic target at C = 1), pinned so that a rerun extends them alike
MODELS = {
    "logistic": ("sklearn", {"target_C": 1.0}),
    "boosting": ("sklearn", {"model": "boosting"}),
    "pfn": ("pfn", {}),
}
NOISE = 0.25


def measure(name: str, model: str, seed: int) -> dict:
    backend_name, options = MODELS[model]
    cfg = Config(source=Source(dataset=f"suite:{name}"), backend=backend_name,
                 backend_options=options, seeds=1, levels=(), noise=NOISE, plot=False,
                 baselines=(), **LEGACY_GIBBS)  # fmt: skip
    cpu, wall = time.process_time(), time.perf_counter()
    rows, _ = run_seed(cfg, load_suite(name), get_backend(backend_name, **options), seed)
    by = {r["method"]: r for r in rows if r["noise"] > 0}
    return dict(table=name, model=model, seed=seed, direct=by["direct"]["auc_roc"],
                tabrim=by["tabrim"]["auc_roc"], cpu=time.process_time() - cpu,
                wall=time.perf_counter() - wall)  # fmt: skip


def report(runs: list[dict], tables: list[str], models: list[str]) -> str:
    lines = [f"### Conditionals, suite, noise {NOISE:.0%}, TabRIM fixed (folded, 4 chains); "
             "AUC-ROC means, gain = TabRIM − direct paired over seeds, CPU s per seed", "",
             "| table | model | seeds | direct | TabRIM | gain ± SE | CPU s |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    per_model = {m: [] for m in models}
    for t in tables:
        for m in models:
            rs = [r for r in runs if r["table"] == t and r["model"] == m]
            if not rs:
                continue
            d = np.array([r["tabrim"] - r["direct"] for r in rs])
            se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
            cpu = float(np.mean([r["cpu"] for r in rs]))
            per_model[m].append((t, d.mean(), cpu))
            lines.append(f"| {t} | {m} | {len(rs)} | {np.mean([r['direct'] for r in rs]):.3f} | "
                         f"{np.mean([r['tabrim'] for r in rs]):.3f} | {d.mean():+.3f} ± {se:.3f} "
                         f"| {cpu:.1f} |")  # fmt: skip
    lines.append("")
    common = set(tables)
    for m in models:
        common &= {t for t, _, _ in per_model[m]}
    for m in models:
        got = [(g, c) for t, g, c in per_model[m] if t in common]
        if got:
            gain, cpu = np.mean([g for g, _ in got]), np.sum([c for _, c in got])
            lines.append(f"{m}: mean gain {gain:+.4f} over the {len(got)} tables all models "
                         f"finished; {cpu:.0f} CPU s per seed over them "
                         f"({1000 * gain / cpu:+.2f} milli-AUC per CPU s)")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tables", default=",".join(SUITE))
    p.add_argument("--models", default=",".join(MODELS))
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "tabrim-conditionals"))
    p.add_argument("--from-results", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    tables = [t for t in args.tables.split(",") if t]
    models = [m for m in args.models.split(",") if m]
    bad = sorted(set(tables) - set(SUITE)) + sorted(set(models) - set(MODELS))
    if bad:
        p.error(f"unknown table(s) or model(s) {bad}; tables {list(SUITE)}, models {list(MODELS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for seed in range(args.seeds):  # seeds outermost: every model gets its first seeds first
        for t in tables:
            for m in models:
                path = out / f"{t}_{m}_seed{seed}.json"
                if not path.exists() and not args.from_results:
                    print(f"== {t} {m} seed {seed}", file=sys.stderr, flush=True)
                    path.write_text(json.dumps(measure(t, m, seed)) + "\n")
                if path.exists():
                    runs.append(json.loads(path.read_text()))
    print(report(runs, tables, models))


if __name__ == "__main__":
    main()
