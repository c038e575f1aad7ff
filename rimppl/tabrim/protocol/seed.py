"""One seed of the protocol: split, fit, then every noise level x method; and its seeding.

Per seed: a stratified split (25% test, seeded by the seed), the backend fitted once on the
training rows, then for each noise level a fraction of all observed test feature values
replaced by random values from each feature's *training* domain
(:func:`rimppl.tabrim.data.table.corrupt`). Every random draw is seeded from the run's seed:
the noise of (seed, level) and the Gibbs chains of (seed, level) come from their own seed
sequences (:func:`stream`), so a level's noise does not depend on which other levels are in
the list, and the same command gives the same numbers.

:func:`run_seed` tells a ``progress(done, total, stage)`` callback how far it is, in steps of
one seed's plan (:func:`plan`): each conditional fitted, then per level the direct prediction,
each Gibbs sweep (the EM estimate of the rate's sweeps too) and each baseline. ``done`` only
grows and ends at ``total``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from rimppl.models.tabular.emission import Emission
from rimppl.models.tabular.extras import require
from rimppl.tabrim import baselines
from rimppl.tabrim.data.table import (
    CATEGORICAL,
    NUMERIC,
    Table,
    corrupt,
    split_counts,
    stratified_split,
)
from rimppl.tabrim.machine import EM_SWEEPS, direct_predict, estimate_rate, tabrim_predict
from rimppl.tabrim.protocol.config import TEST_SIZE, Config
from rimppl.tabrim.select import FOLDS, RATE_SCALES, choose
from rimppl.tasks.base import TaskError

FIELDS = ("seed", "noise", "method", "auc_roc", "auc_pr", "rate", "seconds", "ess", "dropped",
          "choice")  # fmt: skip
TEXT_FIELDS = ("method", "dropped", "choice")  # choice: what --select chose ("" without it)
NAN = float("nan")
SeedProgress = Callable[[int, int, str], None]  # (steps done, steps in the seed, stage)


# -- seeding ------------------------------------------------------------------------------------
def level_key(level: float) -> int:
    """An integer naming a noise level (parts per million), for seed sequences."""
    return int(round(level * 1_000_000))


def stream(seed: int, level: float, purpose: int) -> np.random.SeedSequence:
    """The seed sequence of one (seed, level, purpose): independent of the other levels.

    Purposes: 0 the noise, 1 the Gibbs chains, 2 the augmentation copies, 3 EM.

    >>> a = np.random.default_rng(stream(3, 0.25, 0)).random()
    >>> a == np.random.default_rng(stream(3, 0.25, 0)).random() != \\
    ...     np.random.default_rng(stream(3, 0.3, 0)).random()
    True
    """
    return np.random.SeedSequence([seed, level_key(level), purpose])


def torch_seed(seq: np.random.SeedSequence) -> int:
    return int(seq.generate_state(1, dtype=np.uint64)[0] % (2**63 - 1))


# -- progress -------------------------------------------------------------------------------------
def plan(cfg: Config, n_features: int) -> tuple[int, int]:
    """(steps of the fit, steps of one noise level) of a seed whose table has ``n_features``.

    >>> plan(Config(baselines=("logreg",)), 13)   # 13 features + the target; 1 + 30 + 1
    (14, 32)
    """
    em = EM_SWEEPS if cfg.rate == "em" else 0
    return n_features + 1, 1 + selection_steps(cfg) + em + cfg.sweeps + len(cfg.baselines)


def selection_steps(cfg: Config) -> int:
    """Steps of ``--select`` per level: each inner fold's fit and each of its Gibbs sweeps
    (the longest part of a selected seed, so it is shown moving too).

    >>> selection_steps(Config(select=True)), selection_steps(Config())   # 3 x (1 + 30)
    (93, 0)
    """
    return FOLDS * (1 + len(RATE_SCALES) * cfg.sweeps) if cfg.select else 0


class _Steps:
    """The seed's step counter: ``at(k)`` moves to step k of the plan (never back)."""

    def __init__(self, progress: SeedProgress | None, total: int):
        self.progress, self.total, self.done = progress, total, 0

    def at(self, step: int, stage: str) -> None:
        step = min(max(step, self.done), self.total)
        if self.progress is not None and step != self.done:
            self.progress(step, self.total, stage)
        self.done = step

    def scaled(self, start: int, steps: int, stage: str) -> Callable[[int, int], None]:
        """A (k, n) callback that maps k of n onto ``steps`` steps from ``start``."""
        return lambda k, n: self.at(start + (k * steps) // max(n, 1), stage)


# -- one seed ------------------------------------------------------------------------------------
def scores(y: np.ndarray, p1: np.ndarray | torch.Tensor) -> tuple[float, float]:
    """(AUC-ROC, AUC-PR) of scores P(class 1)."""
    metrics = require("sklearn.metrics", "tabular", "the AUC metrics of rimppl tabular")
    p1 = p1.double().numpy() if isinstance(p1, torch.Tensor) else np.asarray(p1, np.float64)
    return (
        float(metrics.roc_auc_score(y, p1)),
        float(metrics.average_precision_score(y, p1)),
    )


def split(table: Table, seed: int) -> tuple[Table, Table, list[str]]:
    """(train, test, dropped): features too sparse in the training rows to model (no observed
    value, or a numeric one with a single value: :meth:`Table.unfittable_features`) are
    dropped."""
    train, test = stratified_split(table, TEST_SIZE, seed)
    dropped = train.unfittable_features()
    if dropped:
        train, test = train.drop_features(dropped), test.drop_features(dropped)
    return train, test, dropped


def dropped_note(seed: int, dropped: list[str]) -> str:
    return (f"seed {seed}: dropped {dropped}: no observed training value (a numeric feature: "
            "fewer than 2)")  # fmt: skip


def run_seed(
    cfg: Config, table: Table, backend, seed: int, progress: SeedProgress | None = None
) -> tuple[list[dict], list[str]]:
    """The rows (one per level x method) and notes of one seed (see the module docstring).

    BLAS and OpenMP run on one thread here, as torch does in the runner: their spinning
    workers on shared cores made each small L-BFGS step of the conditionals' logistic fits
    ~100x slower under load (12 ms against 0.1 ms per step, 2 cores with 5 other jobs).
    """
    threadpoolctl = require("threadpoolctl", "tabular", "rimppl tabular (scikit-learn's threads)")
    with threadpoolctl.threadpool_limits(1):
        return _run_seed(cfg, table, backend, seed, progress)


def _run_seed(cfg: Config, table: Table, backend, seed: int, progress) -> tuple[list, list]:
    train, test, dropped = split(table, seed)
    _two_classes(table, train, test, seed)
    notes = [dropped_note(seed, dropped)] if dropped else []
    if train.n_features == 0:
        raise TaskError("no feature has an observed training value")
    fit_steps, level_steps = plan(cfg, train.n_features)
    steps = _Steps(progress, fit_steps + level_steps * len(cfg.all_levels))
    fitted = backend.fit(train, progress=steps.scaled(0, fit_steps, "fit"))
    steps.at(fit_steps, "fit")
    chose = "; ".join(f"{k}={v:g}" for k, v in getattr(fitted, "chosen", {}).items())
    if chose:  # settings the backend chose from the training rows (e.g. target_C="cv")
        notes.append(f"seed {seed}: the backend chose {chose} from the training rows")
    run = _Seed(cfg, backend, seed, train, test, fitted, steps, ";".join(dropped), notes, chose)
    run.add(0.0, "clean", scores(test.y, direct_predict(fitted, test.x, fill=train)[:, 1]))
    domain = train.domain()
    for k, level in enumerate(cfg.all_levels):  # the protocol's replicates
        run.level(level, fit_steps + k * level_steps, domain)
        steps.at(fit_steps + (k + 1) * level_steps, f"noise {level:g}")  # a fallback skips Gibbs
    return run.rows, run.notes


@dataclass
class _Seed:
    """One seed after the fit: its split, fitted backend and step counter, and the rows and
    notes written so far."""

    cfg: Config
    backend: Any
    seed: int
    train: Table
    test: Table
    fitted: Any
    steps: _Steps
    dropped: str  # the dropped features, ";"-joined
    notes: list[str]
    chose: str = ""  # what the backend chose from the training rows, added to TabRIM's choice
    rows: list[dict] = field(default_factory=list)

    def add(self, level, method, auc, seconds=0.0, rate=NAN, ess=NAN, choice="") -> None:
        self.rows.append(
            dict(
                seed=self.seed,
                noise=level,
                method=method,
                auc_roc=auc[0],
                auc_pr=auc[1],
                rate=rate,
                seconds=seconds,
                ess=ess,
                dropped=self.dropped,
                choice="; ".join(c for c in (choice, self.chose) if c)
                if method == "tabrim"
                else choice,
            )
        )

    def level(self, level: float, start: int, domain) -> None:
        """The rows of one noise level (direct, TabRIM or the selection's fallback, the
        baselines), its progress from step ``start`` of the plan."""
        cfg, seed, train, test, steps = self.cfg, self.seed, self.train, self.test, self.steps
        stage = f"noise {level:g}"
        rng = np.random.default_rng(stream(seed, level, 0))
        noisy, mask = corrupt(test, level, rng=rng, domain=domain)
        p_direct = direct_predict(self.fitted, noisy, fill=train)[:, 1]
        self.add(level, "direct", scores(test.y, p_direct))
        steps.at(start + 1, stage)
        t0 = time.perf_counter()
        em, sel = EM_SWEEPS if cfg.rate == "em" else 0, selection_steps(cfg)
        told = steps.scaled(start + 1, sel, f"{stage}: selection")
        choice = _select(cfg, self.backend, train, level, seed, told)
        if choice is not None:
            self.notes.append(f"seed {seed}, noise {level:g}: {choice.describe()}")
        if choice is not None and choice.method == "direct":  # the fallback: no denoising
            secs = time.perf_counter() - t0
            self.add(level, "tabrim", scores(test.y, p_direct), secs, choice=choice.label())
        else:
            rate = _rate(
                cfg, self.fitted, train, noisy, level, seed,
                steps.scaled(start + 1 + sel, em, stage),
            )  # fmt: skip
            rate = rate if choice is None else choice.rate
            label = "" if choice is None else choice.label()
            gibbs = steps.scaled(start + 1 + sel + em, cfg.sweeps, f"{stage}: gibbs")
            self._tabrim(level, noisy, rate, label, t0, gibbs)
        at = start + 1 + sel + em
        _baselines(cfg, train, test.y, noisy, mask, seed, level, self.add, steps, at)

    def _tabrim(self, level, noisy, rate: float, label: str, t0: float, progress) -> None:
        """TabRIM's row of one level: Gibbs under the emission of ``rate`` (timed from t0)."""
        cfg = self.cfg
        emission = Emission.from_table(self.train, rate, variant=cfg.variant)
        p, res = tabrim_predict(
            self.fitted,
            emission,
            noisy,
            fill=self.train,
            form=cfg.form,
            chains=cfg.chains,
            burn_in=cfg.burn_in,
            samples=cfg.samples,
            seed=torch_seed(stream(self.seed, level, 1)),
            resample=cfg.resample,
            min_ess=cfg.min_ess,
            progress=progress,
        )
        ess = float(res.ess.median()) if cfg.form == "weighted" else NAN
        auc = scores(self.test.y, p[:, 1])
        self.add(level, "tabrim", auc, time.perf_counter() - t0, rate, ess, label)


def check_table(table: Table) -> None:
    """Refuse, before any seed, a table the protocol cannot score: a target that is not two
    classes, or one whose stratified split (the same class counts for every seed) leaves a
    class out of the training or the test rows.

    >>> import numpy as np
    >>> t = Table(("a",), ("numeric",), (None,), np.zeros((6, 1)), np.array([0] * 5 + [1]),
    ...           "y", ("n", "p"))
    >>> check_table(t)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rimppl.tasks.base.TaskError: the table's 6 rows hold {'n': 5, 'p': 1}: its 75% / 25% split ...
    """
    counts = table.class_counts()
    if len(table.classes) != 2:
        raise TaskError(
            f"the target {table.target!r} has {len(table.classes)} classes {counts}: the protocol "
            "scores a two-class target (AUC of the second class); make it two (a CSV: --target "
            "'COLUMN=VALUE' names the positive class; a UCI-layout file: merge the classes in "
            "the data and .names files)"
        )
    try:
        train, test = split_counts(table, TEST_SIZE)
    except ValueError:
        train, test = np.zeros(2, int), np.zeros(2, int)
    for part, got in (("training", train), ("test", test)):
        empty = [c for c, n in zip(table.classes, got, strict=True) if n == 0]
        if empty:
            raise TaskError(
                f"the table's {len(table)} rows hold {counts}: its {1 - TEST_SIZE:.0%} / "
                f"{TEST_SIZE:.0%} split (the same class counts for every seed) leaves no row of "
                f"class {empty[0]!r} in the {part} rows; the protocol needs both classes in "
                "both: give a table with more rows of each class"
            )


def rows_note(table: Table) -> str:
    """What a run reads and scores, in rows: a reader can check nothing was left out.

    >>> import numpy as np
    >>> t = Table(("a",), ("numeric",), (None,), np.zeros((10, 1)), np.array([0] * 6 + [1] * 4),
    ...           "y", ("n", "p"))
    >>> rows_note(t)
    "the table: 10 rows {'n': 6, 'p': 4}, 1 features (1 numeric); each seed fits 7 training rows and scores 3 test rows {'n': 2, 'p': 1}"
    """  # noqa: E501
    train, test = split_counts(table, TEST_SIZE)
    kinds = {k: table.kinds.count(k) for k in (NUMERIC, CATEGORICAL) if k in table.kinds}
    shown = ", ".join(f"{n} {k}" for k, n in kinds.items())
    per_class = dict(zip(table.classes, test.tolist(), strict=True))
    return (f"the table: {len(table)} rows {table.class_counts()}, {table.n_features} features "
            f"({shown}); each seed fits {int(train.sum())} training rows and scores "
            f"{int(test.sum())} test rows {per_class}")  # fmt: skip


def _two_classes(table: Table, train: Table, test: Table, seed: int) -> None:
    """Refuse a split whose training or test rows hold one class: nothing to fit or score."""
    for part, rows in (("training", train), ("test", test)):
        present = [c for c, n in rows.class_counts().items() if n]
        if len(present) < 2:
            raise TaskError(
                f"seed {seed}: the {part} rows hold only class {present[0]!r} (the table has "
                f"{table.class_counts()}): give a table with more rows of each class (the "
                f"protocol needs both classes in its {1 - TEST_SIZE:.0%} / {TEST_SIZE:.0%} split)"
            )


def _baselines(cfg, train, test_y, noisy, mask, seed, level, add, steps, at) -> None:
    for j, name in enumerate(cfg.baselines):
        add(level, name, scores(test_y, _baseline(cfg, name, train, noisy, mask, seed, level)))
        steps.at(at + cfg.sweeps + j + 1, f"noise {level:g}: {name}")


def _select(cfg: Config, backend, train: Table, level: float, seed: int, progress=None):
    """With ``cfg.select``: direct or TabRIM (and its rate), from the training rows alone."""
    if not cfg.select:
        return None
    seq = stream(seed, level, 4)  # purpose 4: the selection's inner folds and noise
    return choose(backend, train, level, seed=int(seq.generate_state(1)[0]),
                  variant=cfg.variant, form=cfg.form, chains=cfg.chains, burn_in=cfg.burn_in,
                  samples=cfg.samples, progress=progress)  # fmt: skip


def _baseline(cfg, name, train, noisy, mask, seed, level) -> np.ndarray:
    if name == "logreg":
        return baselines.logreg(train, noisy)
    if name == "logreg-aug":
        rng = np.random.default_rng(stream(seed, level, 2))
        return baselines.logreg_augmented(train, noisy, level, rng, cfg.augment_copies)
    return baselines.impute_mask(train, noisy, mask, seed)


def _rate(cfg: Config, fitted, train: Table, noisy, level: float, seed: int, progress) -> float:
    if cfg.rate == "em":
        seq = stream(seed, level, 3)
        return estimate_rate(fitted, train, noisy, seed=torch_seed(seq), progress=progress)
    if cfg.rate == "protocol":
        return max(level, 0.01)
    return float(cfg.rate)
