"""How many chains, and is the weighted form usable? AUC, ESS and time per TabRIM run.

    python benchmarks/tabrim_chains.py                           # Cleveland, sklearn backend
    python benchmarks/tabrim_chains.py --dataset ljubljana --backend pfn --seeds 5

Each setting is one ``rimppl tabular`` run at the main noise level (25%), no baselines,
``min_ess=0`` so the weighted form's weights are measured rather than refused, in
``<out>/<setting>`` (resumable). Printed per setting: AUC-ROC and AUC-PR (mean ± std over
seeds), the paired difference to direct prediction (± standard error), the weighted form's
median ESS per row of all kept states, and the seconds per TabRIM run (one thread, shared
cores). Settings: the folded form with 1, 4 and 16 chains; the weighted form with 1, 16 and
64 chains, without resampling and resampling adaptively between sweeps.

Every setting runs the first defaults' sweeps and target model (``FIRST``: 5 burn-in and 10
kept sweeps per chain, the sklearn target at C = 1), pinned here rather than taken from the
library, so a rerun after the defaults changed (issue 18: 10 + 20 sweeps, C by inner CV)
resumes and compares with the recorded runs instead of mixing in other settings.

Recorded on Cleveland (25% noise, sklearn backend), the figures the README quotes: one chain
is noisier than four and sixteen hardly better; the weighted form's median ESS per row is 1.6
of 10 kept states with one chain and 2.6 of 160 with sixteen.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rimppl.tabrim.data.sources import Source
from rimppl.tabrim.machine import LEGACY_GIBBS
from rimppl.tabrim.protocol import Config, run

# The settings of the recorded runs (module doc); the chains are each setting's own.
FIRST = {"burn_in": LEGACY_GIBBS["burn_in"], "samples": LEGACY_GIBBS["samples"]}
FIRST_BACKEND_OPTIONS = {"sklearn": {"target_C": 1.0}}  # the other backends have no C

SETTINGS = [
    ("folded", 1, "never"),
    ("folded", 4, "never"),
    ("folded", 16, "never"),
    ("weighted", 1, "never"),
    ("weighted", 16, "never"),
    ("weighted", 16, "adaptive"),
    ("weighted", 64, "adaptive"),
]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", default="cleveland")
    p.add_argument("--backend", default="sklearn")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--data", default=None)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "tabrim-chains"))
    args = p.parse_args(argv)
    rows = []
    for form, chains, resample in SETTINGS:
        name = f"{args.dataset}_{args.backend}_{form}_c{chains}_{resample}"
        cfg = Config(
            source=Source(dataset=args.dataset, data=args.data), backend=args.backend,
            seeds=args.seeds, levels=(), form=form, chains=chains, resample=resample,
            min_ess=0.0, baselines=(), out=str(Path(args.out) / name), plot=False,
            backend_options=FIRST_BACKEND_OPTIONS.get(args.backend, {}), **FIRST,
        )  # fmt: skip
        s = run(cfg).summary
        rows.append((form, chains, resample, s))
    print(f"\n### {args.dataset}, {args.backend} backend, noise 25%, {args.seeds} seeds\n")
    print(
        "| form | chains | resample | AUC-ROC | AUC-PR | vs direct (ROC) | median ESS | s / run |"
    )
    print("|---|---|---|---|---|---|---|---|")
    direct = rows[0][3]["methods"]["direct"]["auc_roc"]
    for form, chains, resample, s in rows:
        t = s["methods"]["tabrim"]
        pr = s["paired"]["auc_roc"]
        ess = s["tabrim_median_ess"]
        ess_txt = f"{ess['mean']:.1f} / {chains * FIRST['samples']}" if ess else "-"
        print(
            f"| {form} | {chains} | {resample if form == 'weighted' else '-'} | "
            f"{t['auc_roc']['mean']:.3f} ± {t['auc_roc']['std']:.3f} | "
            f"{t['auc_pr']['mean']:.3f} ± {t['auc_pr']['std']:.3f} | "
            f"{pr['mean']:+.3f} ± {pr['se']:.3f} | {ess_txt} | {s['tabrim_seconds']['mean']:.2f} |"
        )
    print(f"\ndirect prediction: {direct['mean']:.3f} ± {direct['std']:.3f}")


if __name__ == "__main__":
    main()
