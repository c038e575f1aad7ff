"""The strength of TabRIM's conditionals and target model, knob by knob, paired over seeds.

    python benchmarks/tabrim_knobs.py --seeds 20                    # Cleveland, resumable
    python benchmarks/tabrim_knobs.py --source suite:birthwt --seeds 5
    python benchmarks/tabrim_knobs.py --from-results                # print what is done

Issue 18 asked whether the per-feature conditionals P(x_i | x_-i, y), fitted on ~230 rows, are
too weak or too sure to tell which cells the noise replaced. The protocol of ``rimppl tabular``
(25% noise, sklearn backend, folded form, the same split, noise and chain seeds), every
variant with x4 draws (8 chains, 10 burn-in, 20 kept sweeps) on the same noisy test rows,
against ``x4`` (the conditionals and target at C = 1, as ``benchmarks/tabrim_gap.py``'s
``tabrim-x4`` to the last digit):

- ``fC<c>``: the feature conditionals' logistic C = c (the target kept at C = 1);
- ``fcv``: each categorical feature's C chosen by inner CV (``C="cv"``, target at C = 1);
- ``Tc<t>`` / ``Tn<t>``: a temperature t on the categorical conditionals' logits (t < 1
  sharper) / a factor t on the numeric conditionals' Gaussian std;
- ``tC<c>``: the target model's C = c (the conditionals at C = 1); ``allC<c>``: both;
- ``direct<c>`` / ``clean<c>``: the target at C = c on the noisy / clean rows (no chains);
- ``rate<s>``: the emission's replacement rate s x the noise level;
- ``ens``: the logit average of ``x4``'s P(Y | e) and the noise-augmented LR's (the
  protocol's ``logreg-aug``, 10 copies): an ensemble of two predictors, reported as that.

Nothing reads a test label except the scores; the C choices read the training rows only.
Each finished seed is one JSON file in ``<out>/<name>/``; a rerun computes only the variants a
seed lacks.
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
import _tabrim_seeds  # noqa: E402

from rimppl.models.tabular.conditionals import get_backend  # noqa: E402
from rimppl.models.tabular.emission import Emission
from rimppl.tabrim import baselines
from rimppl.tabrim.data.sources import load
from rimppl.tabrim.data.table import CATEGORICAL, corrupt
from rimppl.tabrim.machine import direct_predict, tabrim_predict
from rimppl.tabrim.protocol.seed import scores, split, stream, torch_seed

LEVEL = 0.25
X4 = dict(chains=8, burn_in=10, samples=20)
FIXED = {"target_C": 1.0}  # the first default's target model: the reference here


def tempered(fitted, t_cat: float = 1.0, t_num: float = 1.0):
    """The fitted conditionals with the categorical logits / 1 / t_cat, numeric std x t_num."""
    out = copy.copy(fitted)
    out.heads = []
    for kind, head in zip(fitted.kinds, fitted.heads, strict=True):  # features, not rows
        head = copy.copy(head)
        if kind == CATEGORICAL and head.linear:  # (a single-class head has no logits)
            head.w, head.b = head.w / t_cat, head.b / t_cat
        elif kind != CATEGORICAL:
            head.scale = head.scale * t_num
        out.heads.append(head)
    return out


def with_target(fitted, other):
    """``fitted``'s conditionals with ``other``'s target model."""
    out = copy.copy(fitted)
    out.target_head = other.target_head
    return out


def logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-9, 1 - 1e-9)
    return np.log(p) - np.log1p(-p)


def variants(table, seed: int) -> dict:
    """name -> a function of nothing giving that variant's AUC-ROC on this seed."""
    train, test, _ = split(table, seed)
    rng = np.random.default_rng(stream(seed, LEVEL, 0))
    noisy, _ = corrupt(test, LEVEL, rng=rng, domain=train.domain())
    emission = Emission.from_table(train, LEVEL)
    chain_seed = torch_seed(stream(seed, LEVEL, 1))
    fits: dict = {}

    def fit(**options):
        key = tuple(sorted(options.items()))
        if key not in fits:
            fits[key] = get_backend("sklearn", **(FIXED | options)).fit(train)
        return fits[key]

    def p_tabrim(fitted, em=emission) -> np.ndarray:
        p, _ = tabrim_predict(fitted, em, noisy, fill=train, seed=chain_seed, **X4)
        return p[:, 1].double().numpy()

    def auc(p) -> float:
        return scores(test.y, p)[0]

    def direct(c: float, rows) -> float:
        return auc(direct_predict(fit(C=c, target_C=c), rows, fill=train)[:, 1])

    def ens() -> float:
        aug_rng = np.random.default_rng(stream(seed, LEVEL, 2))
        aug = baselines.logreg_augmented(train, noisy, LEVEL, aug_rng)
        return auc((logit(p_tabrim(fit())) + logit(aug)) / 2)

    base = fit
    out = {"x4": lambda: auc(p_tabrim(base()))}
    for c in (0.1, 0.3, 3.0, 10.0):
        out[f"fC{c:g}"] = lambda c=c: auc(p_tabrim(with_target(fit(C=c), base())))
    out["fcv"] = lambda: auc(p_tabrim(fit(C="cv")))
    for t in (0.5, 0.7, 1.5):
        out[f"Tc{t:g}"] = lambda t=t: auc(p_tabrim(tempered(base(), t_cat=t)))
    for t in (0.7, 1.5):
        out[f"Tn{t:g}"] = lambda t=t: auc(p_tabrim(tempered(base(), t_num=t)))
    for c in (0.1, 0.3, 3.0):
        out[f"tC{c:g}"] = lambda c=c: auc(p_tabrim(with_target(base(), fit(C=c, target_C=c))))
    for c in (0.1, 0.3):
        out[f"allC{c:g}"] = lambda c=c: auc(p_tabrim(fit(C=c, target_C=c)))
        out[f"direct{c:g}"] = lambda c=c: direct(c, noisy)
        out[f"clean{c:g}"] = lambda c=c: direct(c, test.x)
    for s in (0.7, 1.5):
        em = Emission.from_table(train, LEVEL * s)
        out[f"rate{s:g}"] = lambda em=em: auc(p_tabrim(base(), em))
    out["ens"] = ens
    return out


def table_md(name: str, runs: dict[int, dict]) -> str:
    names = [k for k in runs[min(runs)] if k != "seconds"]
    seeds = sorted(runs)
    lines = [f"### {name}: noise {LEVEL:.0%}, sklearn backend, folded TabRIM, x4 draws; "
             "AUC-ROC", "", "| variant | seeds | AUC-ROC mean | − x4, paired ± SE |",
             "|---|---|---|---|"]  # fmt: skip
    for v in names:
        have = [s for s in seeds if v in runs[s]]
        a = np.array([runs[s][v] for s in have])
        d = a - np.array([runs[s]["x4"] for s in have])
        se = d.std(ddof=1) / np.sqrt(d.size) if d.size > 1 else float("nan")
        lines.append(f"| {v} | {len(have)} | {a.mean():.4f} | {d.mean():+.4f} ± {se:.4f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _tabrim_seeds.add_arguments(p, out="benchmarks/results/tabrim-knobs")
    args = p.parse_args(argv)
    torch.set_num_threads(1)  # the cores are shared

    def todo(table, seed: int, done: dict) -> dict:
        return {k: f for k, f in variants(table, seed).items() if k not in done}

    _tabrim_seeds.run(
        p, args, todo=todo, compute=lambda table, seed, work: {k: f() for k, f in work.items()},
        table_md=table_md, line=lambda seed, res: f"{len(res) - 1} variants", load=load,
    )  # fmt: skip


if __name__ == "__main__":
    main()
