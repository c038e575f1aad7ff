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

Against today's default ``x4-tcv`` (x4 with the target's C by inner CV, ``target_C="cv"``:
``tabrim_gap.py``'s ``tabrim-x4-tcv`` to the last digit), each ``*-tcv`` variant changes one
thing of it (issue 18's next round; the table's last column pairs them with ``x4-tcv``):

- ``yint-tcv``: class-conditional categorical conditionals: P(x_i | x_-i, y = c) fitted on
  the training rows of class c alone (every feature's interaction with y, at C = 1);
  ``pool-yint-tcv``: the linear pool (1/2 each) of those and the default's;
- ``boostcat-tcv`` / ``pool-boost-tcv``: gradient-boosted categorical conditionals instead of /
  pooled half and half with the logistic ones (numerics and target unchanged);
- ``bag<n>-tcv``: the target P(Y | x) averaged over n fits on bootstrap resamples of the
  training rows (at the C chosen on all of them): the target model's uncertainty;
- ``bootcond<n>-tcv``: the conditionals' uncertainty: n bootstrap fits of the conditionals,
  8 / n chains each (n = 8: one chain per fit, the same draws as x4), the target as x4-tcv's;
- ``logit-tcv`` / ``median-tcv``: the kept draws' P(Y | x) averaged in log-odds / their
  median, instead of their mean.
- ``told-tcv``: x4-tcv's chains *told the noise mask* (replaced cells made missing): not
  deployable, the ceiling of denoising with these conditionals.

Nothing reads a test label except the scores; the C choices read the training rows only.
Each finished seed is one JSON file in ``<out>/<name>/``; a rerun computes only the variants a
seed lacks.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import sys
from pathlib import Path

import numpy as np
import torch
from torch.distributions import Categorical

sys.path.insert(0, str(Path(__file__).parent))
import _tabrim_seeds  # noqa: E402

from rimppl.models.tabular.conditionals import get_backend  # noqa: E402
from rimppl.models.tabular.emission import Emission
from rimppl.tabrim import baselines
from rimppl.tabrim.data.sources import load
from rimppl.tabrim.data.table import CATEGORICAL, corrupt
from rimppl.tabrim.machine import direct_predict, tabrim_predict, tabrim_states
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


class Composed:
    """A FittedConditionals from parts: ``base``'s schema, ``conditional(x, i, y)`` for the
    features and ``target(x)`` for P(Y | x) (``base``'s own where not given)."""

    def __init__(self, base, conditional=None, target=None):
        self.kinds, self.cardinalities = base.kinds, base.cardinalities
        self.features, self.n_classes = base.features, base.n_classes
        self.conditions_on_y = True
        self.feature_conditional = conditional or base.feature_conditional
        self.target_probs = target or base.target_probs


def per_class(fitted, train, **options):
    """``fitted`` with each categorical P(x_i | x_-i, y = c) fitted on class c's rows alone
    (P(x_i | x_-i) of those rows; their target is a dummy, alternating classes, which a fit
    needs and nothing here reads)."""
    backend = get_backend("sklearn", condition_on_y=False, target_C=1.0, **options)
    fits = []
    for c in range(fitted.n_classes):  # classes, not rows
        part = train.take(np.flatnonzero(train.y == c))
        fits.append(backend.fit(dataclasses.replace(part, y=np.arange(len(part)) % len(
            part.classes))))  # fmt: skip

    def conditional(x, i, y):
        if fitted.kinds[i] != CATEGORICAL:
            return fitted.feature_conditional(x, i, y)
        probs = torch.stack([f.feature_conditional(x, i, None).probs for f in fits])  # (C, N, V)
        return Categorical(probs=probs[y.long(), torch.arange(len(y))])

    return Composed(fitted, conditional)


def pooled(fitted, other, w: float = 0.5):
    """``fitted`` with categorical conditionals (1 - w) p + w q, q those of ``other``."""

    def conditional(x, i, y):
        p = fitted.feature_conditional(x, i, y)
        if fitted.kinds[i] != CATEGORICAL:
            return p
        return Categorical(probs=(1 - w) * p.probs + w * other.feature_conditional(x, i, y).probs)

    return Composed(fitted, conditional)


def bootstrap_fits(train, n: int, seed: int, **options) -> list:
    """n backends fitted on bootstrap resamples of ``train`` (each with 2+ rows per class)."""
    rng, fits = np.random.default_rng([seed, 99]), []
    while len(fits) < n:  # n fits, not rows
        idx = np.sort(rng.integers(0, len(train), len(train)))
        if (np.bincount(train.y[idx], minlength=len(train.classes)) > 1).all():
            fits.append(get_backend("sklearn", **options).fit(train.take(idx)))
    return fits


def logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-9, 1 - 1e-9)
    return np.log(p) - np.log1p(-p)


def variants(table, seed: int) -> dict:
    """name -> a function of nothing giving that variant's AUC-ROC on this seed."""
    train, test, _ = split(table, seed)
    rng = np.random.default_rng(stream(seed, LEVEL, 0))
    noisy, mask = corrupt(test, LEVEL, rng=rng, domain=train.domain())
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
    tcv = lambda: fit(target_C="cv")  # noqa: E731  today's default backend
    boots: dict = {}

    def boot(n: int) -> list:  # bootstrap fits at the C tcv chose on all rows, shared
        if n not in boots:
            boots[n] = bootstrap_fits(train, n, seed, target_C=tcv().chosen["target_C"])
        return boots[n]

    def bagged(n: int) -> float:
        fits = boot(n)
        return auc(p_tabrim(Composed(tcv(), target=lambda x: torch.stack(
            [f.target_probs(x) for f in fits]).mean(0))))  # fmt: skip

    def bootcond(n: int) -> float:  # (Composed: each model reads its own fit's encoding)
        p = [tabrim_predict(Composed(f, target=tcv().target_probs), emission, noisy, fill=train,
                            seed=chain_seed + b, **(X4 | {"chains": 8 // n}))[0][:, 1]
             for b, f in enumerate(boot(n))]  # fmt: skip
        return auc(torch.stack(p).mean(0))

    def draws(read) -> float:  # the kept draws' P(class 1) (S, B, C) read another way
        s = tabrim_states(tcv(), emission, noisy, fill=train, seed=chain_seed, **X4)
        q = tcv().target_probs(s.reshape(-1, s.shape[-1]))[:, 1].reshape(s.shape[:3])
        return auc(read(q.double().clamp(1e-9, 1 - 1e-9).permute(1, 0, 2).flatten(1)))

    out["x4-tcv"] = lambda: auc(p_tabrim(tcv()))
    out["yint-tcv"] = lambda: auc(p_tabrim(per_class(tcv(), train)))
    out["pool-yint-tcv"] = lambda: auc(p_tabrim(pooled(tcv(), per_class(tcv(), train))))
    boost = lambda: fit(model="boosting")  # noqa: E731
    out["boostcat-tcv"] = lambda: auc(p_tabrim(Composed(tcv(), boosted(tcv(), boost()))))
    out["pool-boost-tcv"] = lambda: auc(p_tabrim(pooled(tcv(), boost())))
    for n in (8, 32):
        out[f"bag{n}-tcv"] = lambda n=n: bagged(n)
    out["bootcond8-tcv"] = lambda: bootcond(8)
    out["logit-tcv"] = lambda: draws(lambda q: (q.log() - (-q).log1p()).mean(1))
    out["median-tcv"] = lambda: draws(lambda q: q.median(1).values)
    out["told-tcv"] = lambda: auc(
        tabrim_predict(
            tcv(), emission, np.where(mask, np.nan, noisy), fill=train, seed=chain_seed, **X4
        )[0][:, 1]
    )
    return out


def boosted(fitted, other):
    """``fitted.feature_conditional`` with ``other``'s categorical conditionals."""
    return lambda x, i, y: (other if fitted.kinds[i] == CATEGORICAL else fitted
                            ).feature_conditional(x, i, y)  # fmt: skip


def table_md(name: str, runs: dict[int, dict]) -> str:
    names = [k for k in runs[min(runs)] if k != "seconds"]
    seeds = sorted(runs)
    lines = [f"### {name}: noise {LEVEL:.0%}, sklearn backend, folded TabRIM, x4 draws; "
             "AUC-ROC", "", "| variant | seeds | AUC-ROC mean | − x4, paired ± SE | − x4-tcv, "
             "paired ± SE |", "|---|---|---|---|---|"]  # fmt: skip

    def paired(v: str, ref: str, have: list[int]) -> str:
        if not all(ref in runs[s] for s in have):
            return "-"
        d = np.array([runs[s][v] - runs[s][ref] for s in have])
        se = d.std(ddof=1) / np.sqrt(d.size) if d.size > 1 else float("nan")
        return f"{d.mean():+.4f} ± {se:.4f}"

    for v in names:
        have = [s for s in seeds if v in runs[s]]
        a = np.array([runs[s][v] for s in have])
        lines.append(f"| {v} | {len(have)} | {a.mean():.4f} | {paired(v, 'x4', have)} | "
                     f"{paired(v, 'x4-tcv', have)} |")  # fmt: skip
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
