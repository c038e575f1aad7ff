"""The TabRIM table: every method of the noisy-table protocol, per dataset, backend and form.

    python benchmarks/tabrim_table.py                                  # the full table
    python benchmarks/tabrim_table.py --datasets cleveland --backends sklearn --forms folded
    python benchmarks/tabrim_table.py --seeds 20 --out results/tabrim-table

Each (dataset, backend, form) is one ``rimppl tabular`` run in ``<out>/<dataset>_<backend>_
<form>`` (resumable: rerunning reuses the seeds already done), at the main noise level only
unless ``--levels`` says more; the weighted form runs with ``--weighted-chains`` chains,
resampled adaptively, its weights measured rather than refused (``min_ess=0``). Printed:
one markdown table per dataset with AUC-ROC and AUC-PR (mean ± std over seeds), the share of
the noise gap each method recovers, the paired difference TabRIM − direct (± its standard
error) and the seconds per TabRIM run, beside the paper's TabPFN row. The tabpfn backend
needs TabPFN weights, which are not available offline.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rimppl.tabrim.data.sources import Source
from rimppl.tabrim.protocol import LABELS, PAPER, Config, run


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--datasets", default="cleveland,ljubljana")
    p.add_argument("--backends", default="sklearn,pfn")
    p.add_argument("--forms", default="folded,weighted")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--levels", default="", help="extra noise levels (CSV); default: 0.25 only")
    p.add_argument("--chains", type=int, default=None, help="folded form (default: Config's)")
    p.add_argument("--weighted-chains", type=int, default=16)
    p.add_argument("--resample", default="adaptive", help="the weighted form's resampling")
    p.add_argument("--backend-options", default="{}", help="JSON, for every backend")
    p.add_argument("--data", default=None)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "tabrim-table"))
    p.add_argument("--from-results", action="store_true", help="only print the runs in --out")
    args = p.parse_args(argv)
    levels = tuple(float(v) for v in args.levels.split(",") if v.strip())
    summaries = []
    if args.from_results:  # print the table of runs already in --out, computing nothing
        for path in Path(args.out).glob("*/summary.json"):
            summaries.append(json.loads(path.read_text()))
        order = {"sklearn": 0, "pfn": 1, "tabpfn": 2, "folded": 0, "weighted": 1}
        summaries.sort(key=lambda s: (s["dataset"], order.get(s["config"]["backend"], 9),
                                      order.get(s["config"]["form"], 9)))  # fmt: skip
        print(table(summaries))
        return
    for dataset in args.datasets.split(","):
        for backend in args.backends.split(","):
            for form in args.forms.split(","):
                opts = {}
                if form == "weighted":  # measured, not refused: min_ess=0
                    opts = dict(chains=args.weighted_chains, resample=args.resample, min_ess=0.0)
                elif args.chains is not None:
                    opts = dict(chains=args.chains)
                cfg = Config(
                    source=Source(dataset=dataset, data=args.data),
                    backend=backend,
                    backend_options=json.loads(args.backend_options),
                    seeds=args.seeds,
                    levels=levels,
                    form=form,
                    out=str(Path(args.out) / f"{dataset}_{backend}_{form}"),
                    plot=bool(levels),
                    **opts,
                )
                summaries.append(run(cfg).summary)
    print(table(summaries))


def table(summaries: list[dict]) -> str:
    """One markdown table per dataset: clean and direct once per backend, baselines once (the
    same splits and noisy rows in every run), TabRIM per backend and form."""
    out = []
    for dataset in dict.fromkeys(s["dataset"] for s in summaries):
        rows = [s for s in summaries if s["dataset"] == dataset]
        paper = PAPER.get(dataset, {})
        out += [
            f"### {dataset}: noise {rows[0]['noise']:.0%}, {rows[0]['seeds_done']} seeds",
            "",
            "| method | backend | AUC-ROC | AUC-PR | gap recovered (ROC) | vs direct (ROC, paired) "
            "| vs best baseline (ROC, paired) | s / run | paper ROC / PR |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        seen_backends: set[str] = set()
        entries = []  # (summary, method): each backend's runs, then the baselines once
        for s in rows:
            backend = s["config"]["backend"]
            if backend not in seen_backends:
                entries += [(s, "clean"), (s, "direct")]
                seen_backends.add(backend)
            entries.append((s, "tabrim"))
        entries += [(rows[0], m) for m in ("logreg", "logreg-aug", "impute-mask")]
        for s, method in entries:
            cfg, methods = s["config"], s["methods"]
            if method not in methods:
                continue
            st = methods[method]
            label = LABELS.get(method, method)
            if method == "tabrim":
                label = f"TabRIM {cfg['form']} ({cfg['chains']} chains)"
            which = cfg["backend"] if method in ("clean", "direct", "tabrim") else "-"
            gap = (st.get("gap_recovered") or {}).get("auc_roc")
            gap = "-" if gap is None or method in ("clean", "direct") else f"{gap:+.0%}"
            paired = best = "-"
            if method == "tabrim" and "paired" in s:
                pr = s["paired"]["auc_roc"]
                paired = f"{pr['mean']:+.3f} ± {pr['se']:.3f}"
                base = [m for m in ("logreg", "logreg-aug", "impute-mask") if m in methods]
                if base and "paired_vs" in s:
                    top = max(base, key=lambda m: methods[m]["auc_roc"]["mean"])
                    d = s["paired_vs"][top]
                    best = f"{d['mean']:+.3f} ± {d['se']:.3f} ({top})"
            secs = s["tabrim_seconds"]["mean"] if method == "tabrim" else None
            ref = paper.get(method) if method != "clean" else None
            out.append(
                f"| {label} | {which} | {_pm(st['auc_roc'])} | {_pm(st['auc_pr'])} | {gap} | "
                f"{paired} | {best} | {'-' if secs is None else f'{secs:.2f}'} | "
                f"{f'{ref[0]:.2f} / {ref[1]:.2f}' if ref else '-'} |"
            )
        lost = sum(len(s["seeds_lost"]) for s in rows)
        out += [
            "",
            f"Seeds lost: {lost}. Gap recovered: (method − direct) / (clean − direct) with the "
            f"clean and direct rows of the method's backend (the baselines: "
            f"{rows[0]['config']['backend']}'s). Baselines use the same splits and noisy rows.",
            "",
        ]
    return "\n".join(out)


def _pm(stats: dict) -> str:
    return f"{stats['mean']:.3f} ± {stats['std']:.3f}"


if __name__ == "__main__":
    main()
