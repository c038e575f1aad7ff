"""Classical full conditionals: one scikit-learn model per feature, fitted once on D_train.

Each feature X_i gets a model of P(X_i | x_-i [, y]) and the target a model of P(Y | x):

- categorical X_i and the target: a multinomial classifier (``model="logistic"``: an
  L2-regularised logistic regression; ``"boosting"``: histogram gradient boosting);
- numeric X_i: a regressor with a *Gaussian predictive* N(m(x_-i), s_i^2), where the residual
  std s_i is estimated from out-of-fold predictions (in-sample residuals of a flexible model
  are too small, which would make the chain overconfident). A Gaussian is the simplest
  predictive with an exact ``log_prob`` (needed to fold a point-mass emission, see
  ``models/tabular/emission.py``) and cheap batched sampling; quantile bins would capture skew but
  their density is piecewise and the bin count a new knob, not worth it on ~200 rows.

Inputs are one-hot codes of every categorical (all V_j codes, so states holding a category
unseen in D_train still encode), standardised numerics, and y one-hot when conditioning on y;
missing training inputs are imputed with the column's mode / median, training rows whose
X_i is missing are left out of X_i's model. The logistic / ridge models predict in torch from
their coefficients: one ``embedding_bag`` per feature per sweep over all rows x chains (the
design's one-hot columns are never written out, see :meth:`Encoder.bag`).

>>> import numpy as np, torch
>>> from rimppl.tabrim.data.table import Table
>>> rng = np.random.default_rng(0)
>>> a = rng.integers(0, 2, 60); b = a + rng.normal(0, 0.3, 60)
>>> t = Table(("a", "b"), ("categorical", "numeric"), (("0", "1"), None),
...           np.c_[a, b], a, "y", ("n", "p"))
>>> fitted = SklearnBackend().fit(t)
>>> x = torch.tensor([[0.0, 1.1], [1.0, -0.1]])
>>> fitted.feature_conditional(x, 0, torch.tensor([1, 0])).probs.shape
torch.Size([2, 2])
>>> fitted.target_probs(x).sum(-1)
tensor([1., 1.])
"""

from __future__ import annotations

import numpy as np
import torch

from rimppl.models.tabular.extras import require

require("sklearn", "tabular", "the 'sklearn' conditional backend")

from sklearn.ensemble import (  # noqa: E402
    HistGradientBoostingClassifier,
    HistGradientBoostingRegressor,
)
from sklearn.linear_model import LogisticRegression, Ridge  # noqa: E402
from sklearn.model_selection import KFold, cross_val_predict  # noqa: E402
from torch import Tensor  # noqa: E402
from torch.distributions import Distribution, Normal  # noqa: E402

from rimppl.tabrim.data.table import CATEGORICAL, Table  # noqa: E402
from rimppl.tasks.base import TaskError  # noqa: E402

from .base import (  # noqa: E402
    TableConditionals,
    check_feature,
    check_state,
    check_y,
    column_fill,
    expand_columns,
    require_fitted_table,
    smoothed_categorical,
)
from .cv import C_GRID, CV_ROWS, check_grid, choose_C  # noqa: E402
from .ridge import LinearFit, out_of_fold_scale, ridge  # noqa: E402

MODELS = ("logistic", "boosting")
FIT_ROWS = 2000  # SklearnBackend's default cap on the rows of each feature's conditional


def make_backend(**options) -> SklearnBackend:
    return SklearnBackend(**options)


class SklearnBackend:
    """Per-feature scikit-learn conditionals (see the module docstring).

    Args:
        model: "logistic" (logistic regression + ridge, the default: calibrated and stable on
            a few hundred rows) or "boosting" (histogram gradient boosting).
        C: inverse L2 strength of the feature conditionals' logistic models, or ``"cv"``:
            each chosen as ``target_C="cv"`` is (measured on Cleveland, 20 seeds, x4 draws:
            -0.0022 ± 0.0013, benchmarks/tabrim_knobs.py, so not the default); alpha: ridge
            strength.
        target_C: the target model's C: ``"cv"`` (the default) chosen from ``C_grid`` by
            inner cross-validated log-likelihood on the training rows
            (:func:`~rimppl.models.tabular.conditionals.cv.choose_C`; the fitted conditionals
            record it as ``chosen["target_C"]``); a number; or None: ``C``, as before
            (``target_C=1.0`` is the first default). Measured (benchmarks/tabrim_gap.py,
            variant tabrim-x4-tcv, 20 seeds per table): TabRIM +0.002 on Cleveland, +0.004 on
            pima and birthwt, level elsewhere; direct prediction +0.005 to +0.008.
        C_grid: the candidates of ``target_C="cv"``.
        condition_on_y: fit P(X_i | x_-i, y) (the paper's form) or P(X_i | x_-i).
        smoothing: probability floor alpha / V mixed into every categorical conditional.
        seed: for the out-of-fold split, boosting and the fit rows' subset.
        fit_rows: each *feature's* conditional is fitted on at most this many training rows,
            a random subset drawn with ``seed`` (None: all rows); the target's model always
            sees every row (a "cv" C is searched on at most ``cv.CV_ROWS``). The per-feature
            fits are the part of a seed that grows with rows (a logistic fit per categorical
            feature, 4 fits per seed with the selection); 2000 rows leave a linear
            conditional's few hundred coefficients well determined and make the fit's cost
            flat beyond them (measured: benchmarks/tabrim_scaling.py).
    """

    name = "sklearn"

    def __init__(
        self,
        model: str = "logistic",
        *,
        C: float = 1.0,
        target_C: float | str | None = "cv",
        C_grid=C_GRID,
        alpha: float = 1.0,
        condition_on_y: bool = True,
        smoothing: float = 1e-3,
        seed: int = 0,
        fit_rows: int | None = FIT_ROWS,
    ):
        if model not in MODELS:
            raise ValueError(f"SklearnBackend(model={model!r}): choose one of {MODELS}")
        if not _is_C(C, cv=True) or alpha <= 0 or not 0 <= smoothing < 1:
            raise ValueError(
                f"SklearnBackend: C must be > 0 or 'cv', alpha > 0 and smoothing in "
                f"[0, 1), got C={C!r}, alpha={alpha!r}, smoothing={smoothing!r}"
            )
        self.model, self.C, self.alpha = model, C, alpha
        if target_C is not None and not _is_C(target_C, cv=True):
            raise ValueError(f"SklearnBackend: target_C must be None, a number > 0 or 'cv', got "
                             f"{target_C!r}")  # fmt: skip
        self.target_C, self.C_grid = target_C, check_grid(C_grid, "SklearnBackend: C_grid")
        if fit_rows is not None and (isinstance(fit_rows, bool) or not isinstance(fit_rows, int)
                                     or fit_rows < 10):  # fmt: skip
            raise ValueError(f"SklearnBackend: fit_rows must be an integer >= 10 or None, got "
                             f"{fit_rows!r}")  # fmt: skip
        self.condition_on_y, self.smoothing, self.seed = condition_on_y, smoothing, seed
        self.fit_rows = fit_rows

    def settings(self) -> dict:
        """Every option of this backend, defaults included (a run's record)."""
        return dict(model=self.model, C=self.C, target_C=self.target_C, C_grid=list(self.C_grid),
                    alpha=self.alpha, condition_on_y=self.condition_on_y,
                    smoothing=self.smoothing, seed=self.seed, fit_rows=self.fit_rows)  # fmt: skip

    def fit(self, table: Table, progress=None) -> SklearnConditionals:
        require_fitted_table(table, "SklearnBackend")
        return SklearnConditionals(self, table, progress)


def _is_C(c, cv: bool) -> bool:
    """Whether ``c`` is a positive number (or, with ``cv``, the word "cv")."""
    if isinstance(c, str):
        return cv and c == "cv"
    return not isinstance(c, bool) and isinstance(c, (int, float)) and np.isfinite(c) and c > 0


def fit_subset(n: int, cap: int | None, seed: int) -> np.ndarray:
    """Sorted indices of the rows the feature conditionals see: all n, or ``cap`` of them
    drawn without replacement with ``seed``.

    >>> fit_subset(5, None, 0).tolist(), len(fit_subset(5000, 2000, 0))
    ([0, 1, 2, 3, 4], 2000)
    """
    if cap is None or n <= cap:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, cap, replace=False))


class Encoder:
    """Chain states (N, F) [+ y] -> design matrix (N, K): one-hot codes, standardised numerics.

    One scatter for all one-hot blocks and one slice for all numerics: a Gibbs sweep encodes
    once per feature, so a loop over features here made a sweep quadratic in features in
    Python calls (measured: the encoder was 15 of 21 s of the conditionals at 1000 x 50).
    """

    def __init__(self, table: Table, n_classes: int):
        self.kinds = list(table.kinds)
        self.card = table.cardinalities().tolist()
        self.n_classes = n_classes
        num = [j for j, k in enumerate(self.kinds) if k != CATEGORICAL]
        x = table.x[:, num]
        self.mean = np.zeros(len(self.kinds))
        self.std = np.ones(len(self.kinds))
        self.mean[num] = np.nanmean(x, 0) if num else 0.0
        self.std[num] = np.maximum(np.nanstd(x, 0), 1e-6) if num else 1.0
        # columns of each feature's block in the design matrix; y's block last
        widths = [v if k == CATEGORICAL else 1 for k, v in zip(self.kinds, self.card, strict=True)]
        edges = np.cumsum([0] + widths + [n_classes])
        self.blocks = [np.arange(edges[j], edges[j + 1]) for j in range(len(widths) + 1)]
        self.width = int(edges[-1])
        cat = [j for j, k in enumerate(self.kinds) if k == CATEGORICAL]
        self._cat = torch.as_tensor(cat, dtype=torch.long)
        self._cat_start = torch.as_tensor(edges[cat], dtype=torch.long)
        self._cat_top = torch.as_tensor([self.card[j] - 1 for j in cat], dtype=torch.long)
        self._num = torch.as_tensor(num, dtype=torch.long)
        self._num_col = torch.as_tensor(edges[num], dtype=torch.long)
        self._num_mean = torch.as_tensor(self.mean[num], dtype=torch.float64)
        self._num_std = torch.as_tensor(self.std[num], dtype=torch.float64)
        self._y_start = int(edges[-2])
        # the bag form of the design (Encoder.bag): per feature, its first design column, the
        # largest code offset (0 for a numeric) and the standardisation (0, 1 for a one-hot)
        self._is_cat = torch.as_tensor([k == CATEGORICAL for k in self.kinds])
        self._start = torch.as_tensor(edges[:-2], dtype=torch.float32)
        self._top = torch.as_tensor([max(c - 1, 0) for c in self.card], dtype=torch.float32)
        self._zero = torch.zeros(len(self.kinds))
        # weight a x + c: (x - mean) / std for a numeric, 1 for a one-hot column
        is_cat = self._is_cat.numpy()
        self._slope = torch.as_tensor(np.where(is_cat, 0.0, 1 / self.std), dtype=torch.float32)
        self._offset = torch.as_tensor(
            np.where(is_cat, 1.0, -self.mean / self.std), dtype=torch.float32
        )

    def columns(self, drop: int | None, with_y: bool) -> Tensor:
        """Indices of the design columns seen by a model of feature ``drop`` (None: target)."""
        keep = [b for j, b in enumerate(self.blocks[:-1]) if j != drop]
        if with_y:
            keep.append(self.blocks[-1])
        return torch.as_tensor(np.concatenate(keep), dtype=torch.long)

    def __call__(self, x: Tensor, y: Tensor | None) -> Tensor:
        """(N, F) states, (N,) y or None -> (N, K) float design (y block zero without y)."""
        dev = x.device
        z = x.new_zeros(x.shape[0], self.width)
        if len(self._num):
            mean, std = self._num_mean.to(x), self._num_std.to(x)
            z[:, self._num_col.to(dev)] = (x[:, self._num.to(dev)] - mean) / std
        if len(self._cat):
            code = x[:, self._cat.to(dev)].long().clamp(min=0)
            code = torch.minimum(code, self._cat_top.to(dev)) + self._cat_start.to(dev)
            z.scatter_(1, code, 1.0)
        if y is not None:
            z.scatter_(1, (y.long() + self._y_start)[:, None], 1.0)
        return z

    def bag(self, x: Tensor, y: Tensor | None) -> tuple[Tensor, Tensor, Tensor | None]:
        """The design of (x, y) as (N, F) column indices and weights, and y's columns (N,)
        (None without y): row n of the design is the sum of ``weight * e_index`` (a one-hot
        column or a numeric's standardised value per feature) plus y's one-hot column. A
        linear model of the design is then one ``embedding_bag`` (rows x features, not rows x
        design width: a Gibbs sweep asks for it once per feature; writing out the design was
        22 ms of 34 per conditional at 10,000 rows x 50 features)."""
        # float arithmetic (exact for codes) and one cast: int64 ops were 5x slower; a
        # numeric's upper bound 0 sends it to its own column, weighted by a x + c
        code = x.clamp(self._zero.to(x), self._top.to(x)).trunc()
        idx = (code + self._start.to(x)).int()
        w = torch.addcmul(self._offset.to(x), x, self._slope.to(x))
        return idx, w, None if y is None else y.long() + self._y_start


class _Head:
    """One fitted conditional: predicts class probabilities (N, V) or (mean, std) from Z.

    A linear head keeps its coefficients at full design width (zeros on the columns it does
    not see), so it reads the whole design's bag (:meth:`Encoder.bag`), no column gather.
    """

    def __init__(
        self, cols: Tensor, est, seen: np.ndarray | None, scale: float = 0.0, width: int = 0
    ):
        self.cols, self.est, self.scale = cols, est, scale
        self.seen = None if seen is None else torch.as_tensor(seen, dtype=torch.long)
        self.all_seen = seen is not None and np.array_equal(seen, np.arange(len(seen)))
        self.linear = isinstance(est, (LogisticRegression, Ridge, LinearFit))
        if self.linear:
            w = torch.as_tensor(np.atleast_2d(est.coef_), dtype=torch.float32)  # (K', D)
            self.w = w.new_zeros(max(width, int(cols.max()) + 1), w.shape[0])
            self.w[cols] = w.T  # (K, K'): zero rows on the unseen columns
            self.b = torch.as_tensor(np.atleast_1d(est.intercept_), dtype=torch.float32)

    def raw(self, z) -> Tensor:
        """(N, K') from the design z, or for a linear head from its bag (Encoder.bag)."""
        if self.linear:
            idx, w, y_col = z
            weights = self.w.to(w)
            out = torch.nn.functional.embedding_bag(idx, weights, per_sample_weights=w, mode="sum")
            if y_col is not None:
                out = out + weights[y_col]
            return out + self.b.to(w)  # (N, K')
        z_np = z[:, self.cols].detach().cpu().double().numpy()
        out = self.est.predict_proba(z_np) if self.seen is not None else self.est.predict(z_np)
        return torch.as_tensor(out, dtype=z.dtype, device=z.device)

    def probs(self, z: Tensor, v: int) -> Tensor:
        """(N, v) probabilities over all codes (unseen codes 0 before smoothing)."""
        if self.est is None:  # a single class in D_train
            return expand_columns(z.new_ones(z.shape[0], 1), self.seen, v)
        out = self.raw(z)
        if self.linear:
            if out.shape[1] == 1:  # sklearn's binary logistic: one logit for the second class
                out = torch.cat([torch.zeros_like(out), out], 1)
            out = torch.softmax(out, -1)
        if self.all_seen and out.shape[1] == v:  # nothing to expand (the usual case)
            return out
        return expand_columns(out, self.seen, v)

    def normal(self, z: Tensor) -> tuple[Tensor, Tensor]:
        loc = self.raw(z).reshape(-1)
        return loc, torch.full_like(loc, self.scale)


class SklearnConditionals(TableConditionals):
    """The fitted conditionals of :class:`SklearnBackend` (a FittedConditionals)."""

    def __init__(self, backend: SklearnBackend, table: Table, progress=None):
        super().__init__(backend, table)
        self.encoder = Encoder(table, self.n_classes)
        fill = column_fill(table)
        x = np.where(np.isnan(table.x), fill, table.x)  # imputed inputs (N, F)
        z = self.encoder(torch.as_tensor(x), torch.as_tensor(table.y)).numpy()
        f = len(self.kinds)
        sub = fit_subset(len(table), backend.fit_rows, backend.seed)
        part, zp = table.take(sub), z[sub]  # the rows of the feature conditionals
        sparse = [f for f in part.unfittable_features() if f not in table.unobserved_features()]
        if sparse:  # (unobserved ones: column_fill above names them)
            rows = "" if len(sub) == len(table) else f" (of the {len(sub)} fit rows)"
            raise TaskError(
                f"SklearnBackend: numeric feature(s) {sparse} have a single observed training "
                f"value{rows}: a Gaussian conditional needs two to estimate its spread; drop "
                "them (Table.drop_features)"
            )
        ridges = self._fit_ridges(backend, part, zp) if backend.model == "logistic" else {}
        self.chosen: dict[str, float] = {}  # the C of each logistic model fitted with "cv"
        self.heads = []
        for i in range(f):  # one model per feature: the fit's long part, so told one by one
            self.heads.append(ridges[i] if i in ridges else self._fit_feature(backend, part, zp, i))
            if progress is not None:
                progress(i + 1, f + 1)
        cols = self.encoder.columns(None, with_y=False)
        zt = z[:, cols.numpy()]
        c = backend.C if backend.target_C is None else backend.target_C
        target_C = self._C(backend, c, zt, table.y)
        if c == "cv" and backend.model == "logistic":
            self.chosen["target_C"] = target_C
        est, seen = self._classifier(backend, zt, table.y, target_C)
        self.target_head = _Head(cols, est, seen, width=self.encoder.width)
        if progress is not None:
            progress(f + 1, f + 1)

    def _fit_feature(self, backend: SklearnBackend, table: Table, z: np.ndarray, i: int) -> _Head:
        cols = self.encoder.columns(i, with_y=backend.condition_on_y)
        rows = ~np.isnan(table.x[:, i])
        zi, target = z[rows][:, cols.numpy()], table.x[rows, i]
        if self.kinds[i] == CATEGORICAL:
            target = target.astype(np.int64)
            c = self._C(backend, backend.C, zi, target)
            if backend.C == "cv" and backend.model == "logistic":
                self.chosen[f"C[{self.features[i]}]"] = c
            est, seen = self._classifier(backend, zi, target, c)
            return _Head(cols, est, seen, width=self.encoder.width)
        if backend.model == "logistic":
            est = Ridge(alpha=backend.alpha)
        else:
            est = HistGradientBoostingRegressor(max_iter=100, random_state=backend.seed)
        folds = KFold(min(5, len(target)), shuffle=True, random_state=backend.seed)
        oof = cross_val_predict(est, zi, target, cv=folds)
        scale = float(np.sqrt(np.mean((target - oof) ** 2)))
        est.fit(zi, target)
        return _Head(cols, est, None, scale=max(scale, 1e-6), width=self.encoder.width)

    def _fit_ridges(self, backend: SklearnBackend, table: Table, z: np.ndarray) -> dict:
        """The ridge heads of every numeric feature, features with the same observed training
        rows sharing one Gram matrix per fold (rimppl.models.tabular.conditionals.ridge)."""
        groups: dict[bytes, list[int]] = {}
        for i, kind in enumerate(self.kinds):  # features, not rows
            if kind != CATEGORICAL:
                groups.setdefault((~np.isnan(table.x[:, i])).tobytes(), []).append(i)
        heads = {}
        for members in groups.values():
            rows = ~np.isnan(table.x[:, members[0]])
            zg = z[rows]
            cols = [self.encoder.columns(i, with_y=backend.condition_on_y) for i in members]
            targets = [table.x[rows, i] for i in members]
            folds = KFold(min(5, len(zg)), shuffle=True, random_state=backend.seed)
            picks = [c.numpy() for c in cols]
            scales = out_of_fold_scale(zg, targets, picks, backend.alpha, folds)
            fits = ridge([zg] * len(members), targets, picks, backend.alpha)
            for i, c, (coef, icpt), scale in zip(members, cols, fits, scales, strict=True):
                est = LinearFit(coef, icpt)
                heads[i] = _Head(c, est, None, scale=max(scale, 1e-6), width=self.encoder.width)
        return heads

    @staticmethod
    def _C(backend: SklearnBackend, c, z: np.ndarray, target: np.ndarray) -> float:
        """``c`` as a number: "cv" chosen by inner cross-validation (cv.choose_C)."""
        if c != "cv":
            return float(c)
        if backend.model != "logistic":
            return 1.0  # boosting has no C
        return choose_C(z, target, backend.C_grid, seed=backend.seed, max_rows=CV_ROWS)[0]

    @staticmethod
    def _classifier(backend: SklearnBackend, z: np.ndarray, target: np.ndarray, C=None):
        seen = np.unique(target)
        if seen.size == 1:
            return None, seen
        if backend.model == "logistic":
            est = LogisticRegression(C=backend.C if C is None else C, max_iter=2000)
        else:
            est = HistGradientBoostingClassifier(max_iter=100, random_state=backend.seed)
        return est.fit(z, target), seen

    def feature_conditional(self, x: Tensor, i: int, y: Tensor | None) -> Distribution:
        """P(X_i | x_-i [, y]): Categorical (N, V_i) or Normal (N,) (see module docstring)."""
        check_state(x, len(self.kinds), "SklearnConditionals.feature_conditional")
        check_feature(i, len(self.kinds), "SklearnConditionals.feature_conditional")
        check_y(self, y, x.shape[0], "SklearnConditionals.feature_conditional")
        head = self.heads[i]
        z = self._inputs(head, x, y if self.conditions_on_y else None)
        if self.kinds[i] == CATEGORICAL:
            return smoothed_categorical(head.probs(z, self.cardinalities[i]), self.smoothing)
        return Normal(*head.normal(z), validate_args=False)  # finite by construction

    def target_probs(self, x: Tensor) -> Tensor:
        """(N, C) P(Y | x)."""
        check_state(x, len(self.kinds), "SklearnConditionals.target_probs")
        z = self._inputs(self.target_head, x, None)
        return self.target_head.probs(z, self.n_classes)

    def _inputs(self, head: _Head, x: Tensor, y: Tensor | None):
        """What the head reads: the bag of (x, y) for a linear head, else the design."""
        return self.encoder.bag(x, y) if head.linear else self.encoder(x, y)
