"""Tables of categorical and numeric features, the paper's noise protocol, stratified splits.

A :class:`Table` is an encoded feature matrix plus the schema needed to read it: feature names,
each feature's kind, and the ordered category labels of each categorical feature. Categoricals
are stored as codes 0..V-1 (the index into their labels), numerics as floats, missing as NaN, so
one float matrix feeds both TabPFN-style models and torch code.

TabRIM's test rows are noisy: a fraction of all test feature values is replaced by random
values from each feature's domain (:func:`corrupt`), where the domain of a numeric feature is
read from the *training* table (:meth:`Table.domain`).

>>> import numpy as np
>>> t = Table(features=("colour", "size"), kinds=("categorical", "numeric"),
...           categories=(("red", "green", "blue"), None),
...           x=np.array([[0, 1.5], [2, 3.0], [1, np.nan], [0, 2.5]]),
...           y=np.array([0, 1, 1, 0]), target="label", classes=("no", "yes"))
>>> train, test = stratified_split(t, test_size=0.5, seed=0)
>>> noisy, mask = corrupt(test, fraction=0.5, rng=0, domain=train.domain())
>>> test.x.shape, int(mask.sum())   # 2 rows x 2 features, half of them chosen
((2, 2), 2)
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from rimppl.tasks.base import TaskError

CATEGORICAL = "categorical"
NUMERIC = "numeric"

# Anything corrupt() accepts as randomness: a seed, a numpy Generator or a torch Generator.
RNG = int | np.random.Generator | torch.Generator | None


@dataclass(eq=False)  # eq=False: comparing ndarrays elementwise has no single truth value
class Table:
    """An encoded table: features ``x`` (N, D), binary or multiclass target ``y`` (N,).

    features: the D feature names. kinds: ``"categorical"`` or ``"numeric"`` per feature.
    categories: per feature, the ordered category labels (None for numerics); code k in ``x``
    means ``categories[j][k]``. x: float64 (N, D), NaN = missing. y: int64 (N,), index into
    ``classes``. target: the target's name.

    >>> import numpy as np
    >>> t = Table(("a", "b"), ("categorical", "numeric"), (("lo", "hi"), None),
    ...           np.array([[0, 2.0], [1, np.nan]]), np.array([0, 1]), "y", ("neg", "pos"))
    >>> len(t), t.cardinalities().tolist(), t.categorical_indices()
    (2, [2, 0], [0])
    """

    features: tuple[str, ...]
    kinds: tuple[str, ...]
    categories: tuple[tuple[str, ...] | None, ...]
    x: np.ndarray
    y: np.ndarray
    target: str
    classes: tuple[str, ...]

    def __post_init__(self) -> None:
        self.features, self.kinds = tuple(self.features), tuple(self.kinds)
        self.categories = tuple(None if c is None else tuple(c) for c in self.categories)
        self.classes = tuple(self.classes)
        self.x = np.asarray(self.x, dtype=np.float64)
        self.y = np.asarray(self.y, dtype=np.int64)
        _check_table(self)

    def __len__(self) -> int:
        return self.x.shape[0]

    @property
    def n_features(self) -> int:
        return len(self.features)

    def categorical_indices(self) -> list[int]:
        """Indices of the categorical columns (TabPFN's ``categorical_features_indices``)."""
        return [j for j, kind in enumerate(self.kinds) if kind == CATEGORICAL]

    def cardinalities(self) -> np.ndarray:
        """(D,) number of categories per feature; 0 for numerics."""
        return np.array([0 if c is None else len(c) for c in self.categories], dtype=np.int64)

    def numeric_ranges(self) -> np.ndarray:
        """(D, 2) observed [min, max] of each numeric feature (NaN rows for categoricals).

        >>> import numpy as np
        >>> t = Table(("a",), ("numeric",), (None,), np.array([[3.0], [np.nan], [-1.0]]),
        ...           np.array([0, 1, 0]), "y", ("n", "p"))
        >>> t.numeric_ranges().tolist()
        [[-1.0, 3.0]]
        """
        ranges = np.full((self.n_features, 2), np.nan)
        for j in self._numeric_columns():
            ranges[j] = _observed_range(self.x[:, j], self.features[j])
        return ranges

    def domain(self, *, grid: bool = True) -> Domain:
        """Each feature's domain as seen in this table: categories, or numeric [min, max].

        With ``grid=True`` a numeric feature whose observed values all have at most k decimals
        (ages in years, ``oldpeak`` to 0.1) keeps that resolution, so random values drawn from
        the domain look like real ones; ``grid=False`` draws from the continuous interval.

        >>> import numpy as np
        >>> t = Table(("a",), ("numeric",), (None,), np.array([[29.0], [77.0]]),
        ...           np.array([0, 1]), "y", ("n", "p"))
        >>> d = t.domain()
        >>> d.low.tolist(), d.high.tolist(), d.decimals.tolist()
        ([29.0], [77.0], [0])
        """
        ranges = self.numeric_ranges()
        decimals = np.full(self.n_features, -1, dtype=np.int64)
        if grid:
            for j in self._numeric_columns():
                decimals[j] = _decimals(self.x[:, j])
        return Domain(self.cardinalities(), ranges[:, 0], ranges[:, 1], decimals)

    def take(self, rows: np.ndarray | Sequence[int]) -> Table:
        """The sub-table of the given row indices (same schema)."""
        rows = np.asarray(rows, dtype=np.int64)
        x, y = self.x[rows], self.y[rows]
        return Table(self.features, self.kinds, self.categories, x, y, self.target, self.classes)

    def drop_features(self, names: Sequence[str]) -> Table:
        """The table without the named features (same rows, same target).

        >>> import numpy as np
        >>> t = Table(("a", "b"), ("numeric",) * 2, (None, None), np.ones((2, 2)),
        ...           np.array([0, 1]), "y", ("n", "p"))
        >>> t.drop_features(["a"]).features
        ('b',)
        """
        unknown = sorted(set(names) - set(self.features))
        if unknown:
            raise TaskError(f"no feature(s) {unknown} to drop; the features are {self.features}")
        keep = [j for j, f in enumerate(self.features) if f not in set(names)]
        pick = lambda seq: tuple(seq[j] for j in keep)  # noqa: E731
        return Table(
            pick(self.features),
            pick(self.kinds),
            pick(self.categories),
            self.x[:, keep],
            self.y,
            self.target,
            self.classes,
        )

    def unobserved_features(self) -> list[str]:
        """Features with no observed (non-NaN) value in this table."""
        empty = np.isnan(self.x).all(axis=0) if len(self) else np.ones(self.n_features, bool)
        return [f for f, e in zip(self.features, empty, strict=True) if e]

    def unfittable_features(self) -> list[str]:
        """Features too sparse to model in this table: no observed value, or a numeric one with
        a single observed value (a regression's residual spread needs two).

        >>> import numpy as np
        >>> t = Table(("a", "b", "c"), ("numeric", "categorical", "numeric"),
        ...           (None, ("x", "y"), None), np.array([[1.0, 0, np.nan], [np.nan, np.nan, 2],
        ...           [3, np.nan, 4]]), np.array([0, 1, 0]), "y", ("n", "p"))
        >>> t.unfittable_features(), t.take([0, 1]).unfittable_features()  # b: one code will do
        ([], ['a', 'c'])
        """
        counts = (~np.isnan(self.x)).sum(axis=0)
        least = [2 if kind == NUMERIC else 1 for kind in self.kinds]
        return [f for f, n, k in zip(self.features, counts, least, strict=True) if n < k]

    def missing_counts(self) -> dict[str, int]:
        """Number of missing (NaN) values per feature."""
        return dict(zip(self.features, np.isnan(self.x).sum(axis=0).tolist(), strict=True))

    def class_counts(self) -> dict[str, int]:
        """Number of rows per class label."""
        counts = np.bincount(self.y, minlength=len(self.classes))
        return dict(zip(self.classes, counts.tolist(), strict=True))

    def _numeric_columns(self) -> list[int]:
        return [j for j, kind in enumerate(self.kinds) if kind == NUMERIC]


@dataclass(frozen=True, eq=False)
class Domain:
    """Where random feature values are drawn from, one entry per feature (arrays of shape (D,)).

    cardinality: number of categories (0 marks a numeric feature). low, high: the numeric
    interval (ignored for categoricals). decimals: numeric resolution, values are multiples of
    10**-decimals; -1 means continuous.

    >>> import numpy as np
    >>> d = Domain(np.array([3, 0]), np.array([np.nan, 0.0]), np.array([np.nan, 1.0]),
    ...            np.array([-1, 1]))
    >>> d.sample(np.array([0, 1, 1]), np.array([0.99, 0.0, 0.99])).tolist()
    [2.0, 0.0, 1.0]
    """

    cardinality: np.ndarray
    low: np.ndarray
    high: np.ndarray
    decimals: np.ndarray

    def sample(self, columns: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Values of features ``columns`` (K,) from uniforms ``u`` in [0, 1) (K,), batched.

        One uniform per cell, mapped through each feature's inverse CDF: uniform over the
        categories, over the decimal grid in [low, high], or over the interval itself.
        """
        card = self.cardinality[columns]
        low, high, dec = self.low[columns], self.high[columns], self.decimals[columns]
        continuous = low + u * (high - low)
        scale = 10.0 ** np.maximum(dec, 0)
        # Integer grid points lo..hi at this resolution, each equally likely; dividing the
        # integer by a power of ten gives the same float as parsing the decimal text.
        lo, hi = np.rint(low * scale), np.rint(high * scale)
        # The clips guard against u * n rounding up to n in floating point.
        on_grid = (lo + np.minimum(np.floor(u * (hi - lo + 1)), hi - lo)) / scale
        numeric = np.where(dec >= 0, on_grid, continuous)
        return np.where(card > 0, np.minimum(np.floor(u * card), card - 1), numeric)


class DataWarning(UserWarning):
    """Something in a loaded table that is legal but probably not meant (a constant column,
    a sentinel value standing for "missing")."""


def declare_missing(table: Table, sentinels: dict[str, Sequence]) -> Table:
    """The table with each column's sentinel values (e.g. a cholesterol of 0) made NaN.

    Values are given as written in the file: numbers for numeric features, category labels
    (or numbers equal to them) for categorical ones.

    >>> import numpy as np
    >>> t = Table(("chol", "cp"), ("numeric", "categorical"), (None, ("1", "4")),
    ...           np.array([[0.0, 0], [230.0, 1]]), np.array([0, 1]), "y", ("n", "p"))
    >>> declare_missing(t, {"chol": [0], "cp": ["4"]}).x.tolist()
    [[nan, 0.0], [230.0, nan]]
    """
    unknown = sorted(set(sentinels) - set(table.features))
    if unknown:
        raise TaskError(
            f"missing-value sentinels for unknown column(s) {unknown}; the features are "
            f"{list(table.features)}"
        )
    x = table.x.copy()
    for name, values in sentinels.items():  # a loop over declared columns, not rows
        j = table.features.index(name)
        cats = table.categories[j]
        for v in values:
            if cats is None:
                try:
                    x[x[:, j] == float(v), j] = np.nan
                except (TypeError, ValueError):
                    raise TaskError(
                        f"column {name!r} is numeric: sentinel {v!r} is not a number"
                    ) from None
            else:
                codes = [k for k, label in enumerate(cats) if _same_label(label, v)]
                if not codes:
                    raise TaskError(
                        f"column {name!r}: sentinel {v!r} is not one of its categories {cats}"
                    )
                x[np.isin(x[:, j], codes), j] = np.nan
    return Table(
        table.features, table.kinds, table.categories, x, table.y, table.target, table.classes
    )


def _same_label(label: str, value) -> bool:
    if str(value) == label:
        return True
    try:
        return float(value) == float(label)
    except (TypeError, ValueError):
        return False


# Measurements that are never 0 in a living patient: a 0 there stands for "not measured".
PHYSIOLOGICAL = ("age", "trestbps", "chol", "thalach")


def column_warnings(table: Table, physiological: Sequence[str] = PHYSIOLOGICAL) -> list[str]:
    """Warnings about columns that are legal but suspicious, one line each.

    A constant (or empty) column carries no information. A numeric column with zeros among
    values that are otherwise all well above 0 (the smallest other value at least a quarter of
    their median), or any zero in a ``physiological`` column, looks like a sentinel for
    "missing": declare it (``--missing chol=0``).

    >>> import numpy as np
    >>> t = Table(("chol", "fbs"), ("numeric", "categorical"), (None, ("0", "1")),
    ...           np.array([[0.0, 1], [230, 1], [250, 1]]), np.array([0, 1, 0]), "y", ("n", "p"))
    >>> for w in column_warnings(t): print(w)
    column 'chol': 1 of 3 values are 0, the others 230..250: if 0 means missing, declare it (--missing chol=0)
    column 'fbs': constant (every observed value is '1'): it carries no information
    """  # noqa: E501
    out = []
    for j, name in enumerate(table.features):  # a loop over columns, not rows
        col = table.x[:, j][~np.isnan(table.x[:, j])]
        if col.size == 0:
            out.append(f"column {name!r}: no observed value at all")
            continue
        if table.kinds[j] == NUMERIC:
            zeros, others = int((col == 0).sum()), col[col != 0]
            sentinel = zeros and others.size and others.min() > 0
            # a 0/1 (0/x) indicator is two values, not a sentinel among measurements
            spread = sentinel and others.min() >= np.median(others) / 4
            sentinel = sentinel and (
                name in physiological or (spread and np.unique(others).size > 1)
            )
            if sentinel:
                out.append(
                    f"column {name!r}: {zeros} of {col.size} values are 0, the others "
                    f"{others.min():g}..{others.max():g}: if 0 means missing, declare it "
                    f"(--missing {name}=0)"
                )
        distinct = np.unique(col).size
        if distinct == 1:
            value = col[0] if table.categories[j] is None else table.categories[j][int(col[0])]
            shown = f"{value:g}" if isinstance(value, float) else repr(value)
            out.append(
                f"column {name!r}: constant (every observed value is {shown}): it carries "
                "no information"
            )
        elif table.kinds[j] != NUMERIC and (
            variants := case_variants(table.categories[j][int(v)] for v in np.unique(col))
        ):
            shown = "; ".join(" and ".join(repr(v) for v in g) for g in variants)
            out.append(
                f"column {name!r}: {shown} differ only in case and are read as different "
                "categories: if they are one, make them one label in the file"
            )
        if distinct > 1 and _identifier(col, distinct, table.kinds[j]):
            what = (f"its own whole number ({col.min():g}..{col.max():g})"
                    if table.kinds[j] == NUMERIC else "a label of its own")  # fmt: skip
            out.append(
                f"column {name!r}: every row has {what}: it looks like a row identifier, "
                f"which cannot carry over to new rows: leave it out (--drop {name})"
            )
    return out


def case_variants(labels) -> list[list[str]]:
    """Groups of two or more labels that differ only in case (and surrounding spaces): in a
    spreadsheet's export 'Yes' and 'yes' are one answer, to a loader two.

    >>> case_variants(["no", "Yes", "yes", "YES ", "maybe"])
    [['YES ', 'Yes', 'yes']]
    """
    groups: dict[str, set[str]] = {}
    for v in labels:
        groups.setdefault(str(v).strip().casefold(), set()).add(str(v))
    return [sorted(g) for _, g in sorted(groups.items()) if len(g) > 1]


def _identifier(col: np.ndarray, distinct: int, kind: str) -> bool:
    """Whether a column's observed values look like row identifiers: at least 20, all
    distinct, and labels or whole numbers that are consecutive but for a few gaps (a
    measurement with distinct values, continuous or spread out, is not)."""
    if col.size < 20 or distinct != col.size:
        return False
    if kind != NUMERIC:
        return True
    span = col.max() - col.min() + 1  # rows deleted from a numbered file leave a few gaps
    return bool((col == np.round(col)).all() and span <= 1.05 * col.size + 1)


def row_warnings(table: Table) -> list[str]:
    """Warnings about rows that are legal but suspicious: rows that repeat another row
    exactly (every feature, missing ones alike, and the class), in a table with a numeric
    feature (rows of categories alone repeat by chance). A split can put copies on both
    sides, so held-out scores read higher than on new rows.

    >>> import numpy as np
    >>> x = np.array([[1.0, np.nan], [1.0, np.nan], [2.0, 3.0], [1.0, np.nan]])
    >>> t = Table(("a", "b"), ("numeric", "numeric"), (None, None), x, np.array([0, 0, 1, 0]),
    ...           "y", ("n", "p"))
    >>> row_warnings(t)
    ['2 of 4 rows repeat an earlier row exactly (features and class; data rows 2, 4, counting from 1): a split can put copies of a row on both sides, so held-out scores read high; remove them unless they are real repeats']
    """  # noqa: E501
    if len(table) < 2 or NUMERIC not in table.kinds:
        return []  # rows of a few categories repeat by chance (Ljubljana: 14 of 286)
    # NaN != NaN, so missing cells are compared by a mask beside the filled values
    keyed = np.concatenate(
        [np.nan_to_num(table.x, nan=0.0), np.isnan(table.x), table.y[:, None]], axis=1
    )
    _, first = np.unique(keyed, axis=0, return_index=True)
    repeats = np.setdiff1d(np.arange(len(table)), first)
    if repeats.size == 0:
        return []
    shown = ", ".join(str(i + 1) for i in repeats[:10]) + (", ..." if repeats.size > 10 else "")
    return [
        f"{repeats.size} of {len(table)} rows repeat an earlier row exactly (features and "
        f"class; data rows {shown}, counting from 1): a split can put copies of a row on "
        "both sides, so held-out scores read high; remove them unless they are real repeats"
    ]


def corrupt(
    data: Table | np.ndarray | torch.Tensor,
    fraction: float = 0.25,
    rng: RNG = None,
    *,
    domain: Domain | None = None,
) -> tuple[np.ndarray | torch.Tensor, np.ndarray | torch.Tensor]:
    """Replace ``fraction`` of the observed feature values by random values from the domain.

    The paper's noise protocol. Cells are chosen uniformly without replacement among the
    *observed* (non-NaN) cells of the whole matrix, round(fraction * n_observed) of them:
    a missing value has nothing to corrupt, and filling it would add information. Each chosen
    cell gets a value drawn uniformly from its feature's ``domain``, so it may keep its value
    by chance (probability 1/V for a V-category feature), as in an eps-noise channel.

    Pass the *training* table's ``domain()`` when corrupting test rows; it defaults to the
    table's own domain for a Table and is required for a bare matrix. Returns the noisy matrix
    and the (N, D) boolean mask of chosen cells, as numpy arrays for a Table or ndarray and as
    tensors (input dtype and device) for a tensor. Draws come from numpy either way, so a seed
    gives the same noise for all three input types.

    >>> import numpy as np
    >>> x = np.zeros((4, 5))
    >>> d = Domain(np.full(5, 2), np.full(5, np.nan), np.full(5, np.nan), np.full(5, -1))
    >>> noisy, mask = corrupt(x, 0.25, rng=0, domain=d)
    >>> int(mask.sum()), bool(np.all(noisy[~mask] == 0)), set(noisy.ravel()) <= {0.0, 1.0}
    (5, True, True)
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction must be in [0, 1], got {fraction}")
    x, domain = _matrix_and_domain(data, domain)
    gen = _numpy_rng(rng)
    observed = np.flatnonzero(~np.isnan(x))
    k = math.floor(fraction * observed.size + 0.5)  # round half up, unlike Python's round
    cells = gen.choice(observed, size=k, replace=False)
    noisy = x.copy()
    noisy.flat[cells] = domain.sample(cells % x.shape[1], gen.random(k))
    mask = np.zeros(x.shape, dtype=bool)
    mask.flat[cells] = True
    if isinstance(data, torch.Tensor):
        return torch.as_tensor(noisy, dtype=data.dtype, device=data.device), torch.as_tensor(
            mask, device=data.device
        )
    return noisy, mask


def stratified_split(
    table: Table, test_size: float | int = 0.25, seed: int = 0
) -> tuple[Table, Table]:
    """Split rows into (train, test) keeping each class's share in both.

    ``test_size`` is a fraction of the rows or a row count. The test set has exactly
    round(test_size * N) rows, shared among classes in proportion to their sizes (largest
    remainders get the leftover rows), each class's rows chosen uniformly with ``seed``.

    >>> import numpy as np
    >>> t = Table(("a",), ("numeric",), (None,), np.arange(10.0)[:, None],
    ...           np.array([0] * 6 + [1] * 4), "y", ("n", "p"))
    >>> train, test = stratified_split(t, test_size=0.5, seed=1)
    >>> train.class_counts(), test.class_counts()
    ({'n': 3, 'p': 2}, {'n': 3, 'p': 2})
    """
    n = len(table)
    _, test_counts = split_counts(table, test_size)
    gen = np.random.default_rng(seed)
    test_rows = []
    for c, take in enumerate(test_counts):  # a loop over classes, not rows
        rows = np.flatnonzero(table.y == c)
        test_rows.append(gen.permutation(rows)[:take])
    test_idx = np.sort(np.concatenate(test_rows))
    train_idx = np.setdiff1d(np.arange(n), test_idx)
    return table.take(train_idx), table.take(test_idx)


def split_counts(table: Table, test_size: float | int = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """(training rows, test rows) per class of :func:`stratified_split`: the same for every
    seed, so a split that cannot hold a class can be refused before any work.

    >>> import numpy as np
    >>> t = Table(("a",), ("numeric",), (None,), np.zeros((5, 1)), np.array([0, 0, 0, 0, 1]),
    ...           "y", ("n", "p"))
    >>> [c.tolist() for c in split_counts(t, 0.25)]   # the one positive stays in training
    [[3, 1], [1, 0]]
    """
    n = len(table)
    if isinstance(test_size, numbers.Integral):
        n_test = int(test_size)
    else:
        n_test = math.floor(test_size * n + 0.5)
    if not 0 < n_test < n:
        raise ValueError(f"test_size={test_size} leaves no rows in train or test (N={n})")
    sizes = np.bincount(table.y, minlength=len(table.classes))
    test = _allocate(n_test, sizes)
    return sizes - test, test


def _allocate(total: int, sizes: np.ndarray) -> np.ndarray:
    """Share ``total`` among groups in proportion to ``sizes`` (largest remainder method)."""
    quota = total * sizes / sizes.sum()
    counts = np.floor(quota).astype(np.int64)
    leftover = total - counts.sum()
    counts[np.argsort(-(quota - counts), kind="stable")[:leftover]] += 1
    return counts


def _matrix_and_domain(
    data: Table | np.ndarray | torch.Tensor, domain: Domain | None
) -> tuple[np.ndarray, Domain]:
    if isinstance(data, Table):
        return data.x, data.domain() if domain is None else domain
    if domain is None:
        raise ValueError(
            "corrupt() needs domain= for a bare matrix: pass train_table.domain() (or corrupt "
            "a Table, whose own domain is the default)"
        )
    x = data.detach().cpu().numpy() if isinstance(data, torch.Tensor) else np.asarray(data)
    x = x.astype(np.float64)
    if x.ndim != 2 or x.shape[1] != domain.cardinality.shape[0]:
        raise ValueError(
            f"corrupt() expects an (N, D) matrix with D = {domain.cardinality.shape[0]} "
            f"features of the domain, got shape {tuple(x.shape)}"
        )
    return x, domain


def _numpy_rng(rng: RNG) -> np.random.Generator:
    if isinstance(rng, torch.Generator):
        # Derive a numpy seed from the torch stream, so torch users can seed as usual.
        return np.random.default_rng(int(torch.randint(2**62, (1,), generator=rng)))
    return np.random.default_rng(rng)


def _observed_range(column: np.ndarray, name: str) -> tuple[float, float]:
    values = column[~np.isnan(column)]
    if values.size == 0:
        raise ValueError(f"numeric feature {name!r} has no observed values, so no range")
    return float(values.min()), float(values.max())


def _decimals(column: np.ndarray, most: int = 6) -> int:
    """Fewest decimals (0..most) that write every observed value exactly; -1 if none do."""
    values = column[~np.isnan(column)]
    for k in range(most + 1):
        scaled = values * 10.0**k
        if np.allclose(scaled, np.rint(scaled), rtol=0.0, atol=1e-6):
            return k
    return -1


def _check_table(t: Table) -> None:
    d = len(t.features)
    if len(t.kinds) != d or len(t.categories) != d:
        raise ValueError(
            f"Table has {d} features but {len(t.kinds)} kinds and {len(t.categories)} "
            "category lists; give one of each per feature"
        )
    if t.x.ndim != 2 or t.x.shape[1] != d or t.y.shape != (t.x.shape[0],):
        raise ValueError(
            f"Table needs x of shape (N, {d}) and y of shape (N,), got {t.x.shape} and {t.y.shape}"
        )
    for j, (name, kind, cats) in enumerate(zip(t.features, t.kinds, t.categories, strict=True)):
        if kind not in (CATEGORICAL, NUMERIC):
            raise ValueError(f"feature {name!r}: kind must be 'categorical' or 'numeric'")
        if (kind == CATEGORICAL) != (cats is not None):
            raise ValueError(f"feature {name!r}: categories are given iff it is categorical")
        codes = t.x[:, j][~np.isnan(t.x[:, j])]
        if cats is not None and not np.all(np.isin(codes, np.arange(len(cats)))):
            raise ValueError(f"feature {name!r}: codes must be integers 0..{len(cats) - 1}")
    if t.y.size and (t.y.min() < 0 or t.y.max() >= len(t.classes)):
        raise ValueError(f"y must hold class indices 0..{len(t.classes) - 1}")
