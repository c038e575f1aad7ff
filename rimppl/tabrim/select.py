"""TabRIM's settings chosen per table from the training split alone, direct prediction included.

On a table it was never tuned on, TabRIM can be worse than predicting straight from the noisy
row (its conditionals too weak to denoise, or the prior's strength wrong for the table).
:func:`choose` decides from the *training rows only*: stratified K-fold inner cross-validation,
each inner validation fold corrupted by the protocol's own channel at the known noise level
(the domain read from the inner training rows, as the protocol reads it from the training
split), every candidate scored by AUC-ROC on the same noisy rows. The candidates are
``direct`` (the backend on the noisy rows, no denoising) and TabRIM with the emission rate at
each of ``rate_scales`` times the noise level. TabRIM is chosen only if its best candidate beats
``direct`` by more than ``margin`` standard errors of the paired fold differences; else direct
(the fallback that never loses to doing nothing, up to the selection's own noise). A table with
fewer minority rows than folds cannot be cross-validated: direct, said so. A training split of
more than ``max_rows`` rows is cross-validated on a stratified random ``max_rows`` of them (the
selection costs three fits and three TabRIM runs: on 7,500 training rows it was two thirds
of a seed; 3,000 rows still give each inner fold 1,000 validation rows).

Nothing here sees a test row: :func:`choose` takes the training :class:`Table` and a noise level.

>>> import numpy as np
>>> from rimppl.models.tabular.conditionals import get_backend
>>> from rimppl.tabrim.data.table import Table
>>> rng = np.random.default_rng(0)
>>> y = rng.integers(0, 2, 90); a = (y ^ (rng.random(90) < 0.1)).astype(float)
>>> t = Table(("a", "b", "c"), ("categorical",) * 3, (("0", "1"),) * 3, np.c_[a, a, a], y,
...           "y", ("n", "p"))
>>> c = choose(get_backend("sklearn"), t, 0.25, seed=0, folds=3)
>>> c.label(), sorted(c.scores)   # three exact copies: direct's vote is as robust
('direct', ['direct', 'tabrim@0.25'])
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rimppl.models.tabular.emission import Emission
from rimppl.models.tabular.extras import require
from rimppl.tabrim.data.table import Table, corrupt
from rimppl.tabrim.machine import BURN_IN, CHAINS, SAMPLES, direct_predict, tabrim_predict

RATE_SCALES = (1.0,)  # emission rate = scale x noise level; more scales cost one TabRIM each
FOLDS = 3
MARGIN = 1.0  # standard errors by which TabRIM must beat direct in the inner folds
MAX_ROWS = 3000  # training rows the inner cross-validation uses at most (stratified sample)


@dataclass
class Choice:
    """What :func:`choose` picked: ``method`` (direct | tabrim), the TabRIM ``rate`` (NaN for
    direct), each candidate's mean inner AUC-ROC (``scores``), the best TabRIM's paired gain
    over direct (``gain`` ± ``se`` over ``n`` folds) and why (``reason``)."""

    method: str
    rate: float
    scores: dict[str, float] = field(default_factory=dict)
    gain: float = float("nan")
    se: float = float("nan")
    n: int = 0
    reason: str = ""

    def label(self) -> str:
        """``direct`` or ``tabrim@<rate>``: the choice as one word (recorded per row)."""
        return "direct" if self.method == "direct" else f"tabrim@{self.rate:g}"

    def describe(self) -> str:
        return f"chose {self.label()}: {self.reason}"


def candidate_rates(level: float, scales=RATE_SCALES) -> list[float]:
    """The emission rates tried: each scale x the noise level, clipped into (0, 1)."""
    return sorted({float(min(max(s * max(level, 0.01), 1e-3), 0.99)) for s in scales})


def choose(
    backend,
    train: Table,
    level: float,
    *,
    seed: int,
    folds: int = FOLDS,
    rate_scales=RATE_SCALES,
    margin: float = MARGIN,
    variant: str = "replace",
    form: str = "folded",
    chains: int = CHAINS,
    burn_in: int = BURN_IN,
    samples: int = SAMPLES,
    max_rows: int | None = MAX_ROWS,
    progress=None,
) -> Choice:
    """Direct or TabRIM (and its rate) for noise ``level``, from ``train`` alone (module doc).

    ``progress(done, total)`` is told each inner fit and each Gibbs sweep, ``total`` =
    folds x (1 + rates x sweeps).
    """
    model_selection = require("sklearn.model_selection", "tabular", "TabRIM's selection")
    metrics = require("sklearn.metrics", "tabular", "TabRIM's selection")
    note = ""
    if max_rows is not None and len(train) > max_rows:
        keep, _ = model_selection.train_test_split(
            np.arange(len(train)), train_size=max_rows, stratify=train.y, random_state=seed
        )
        train, note = train.take(np.sort(keep)), f", on {max_rows} of {len(train)} rows"
    minority = int(np.bincount(train.y, minlength=2).min())
    if minority < folds:
        return Choice("direct", float("nan"), reason=f"{minority} minority training rows, "
                      f"fewer than the {folds} inner folds: too few to select")  # fmt: skip
    rates = candidate_rates(level, rate_scales)
    names = ["direct"] + [f"tabrim@{r:g}" for r in rates]
    auc = {n: [] for n in names}
    split = model_selection.StratifiedKFold(folds, shuffle=True, random_state=seed)
    sweeps, done = burn_in + samples, [0]
    total = folds * (1 + len(rates) * sweeps)

    def step(*_) -> None:  # one fit or one sweep
        done[0] += 1
        if progress is not None:
            progress(done[0], total)

    for k, (tr, va) in enumerate(split.split(train.x, train.y)):  # folds, not rows
        inner, val = train.take(tr), train.take(va)
        empty = inner.unfittable_features()
        if empty:  # as the protocol does for its training split
            inner, val = inner.drop_features(empty), val.drop_features(empty)
        fitted = backend.fit(inner)
        step()
        rng = np.random.default_rng(np.random.SeedSequence([seed, k, 7]))
        noisy, _ = corrupt(val, level, rng=rng, domain=inner.domain())
        p = direct_predict(fitted, noisy, fill=inner)[:, 1].double().numpy()
        auc["direct"].append(metrics.roc_auc_score(val.y, p))
        for r in rates:
            emission = Emission.from_table(inner, r, variant=variant)
            p, _ = tabrim_predict(fitted, emission, noisy, fill=inner, form=form, chains=chains,
                                  burn_in=burn_in, samples=samples, seed=seed * 1000 + k,
                                  min_ess=0.0, progress=step)  # fmt: skip
            auc[f"tabrim@{r:g}"].append(metrics.roc_auc_score(val.y, p[:, 1].double().numpy()))
    scores = {n: float(np.mean(v)) for n, v in auc.items()}
    best = max(names[1:], key=lambda n: scores[n])
    diff = np.array(auc[best]) - np.array(auc["direct"])
    gain, se = float(diff.mean()), float(diff.std(ddof=1) / np.sqrt(len(diff)))
    rate = rates[names.index(best) - 1]
    if gain > margin * se and gain > 0:
        reason = f"inner CV gain over direct {gain:+.3f} ± {se:.3f} ({folds} folds{note})"
        return Choice("tabrim", rate, scores, gain, se, len(diff), reason)
    reason = (f"inner CV gain of {best} over direct {gain:+.3f} ± {se:.3f} is within "
              f"{margin:g} SE ({folds} folds{note}): direct")  # fmt: skip
    return Choice("direct", float("nan"), scores, gain, se, len(diff), reason)
