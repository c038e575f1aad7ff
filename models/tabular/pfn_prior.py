"""Synthetic classification tables from random structural causal models (an MLP-SCM prior).

Each table is one random causal model, sampled batched over tables in torch: a few root causes
(Gaussian or uniform, per table) pass through a random sparse MLP (2-4 layers, a random
activation per table, Gaussian noise added at every node), so every node is a noisy function of
its parents in the layer above: a layered DAG. Features are a random subset of all nodes' values
and the target is another random node, cut into ``C`` classes at random quantiles (class labels
then permuted, so the model cannot rely on their order); half the binary tables are
imbalanced, the minority share log-uniform down to 3% (small heart tables are 6% / 94%). Some
features are made categorical (cut into 2-8 bins, bin codes permuted); some numeric ones are
warped the way real measurements are (skewed, rounded to a grid, or with a spike of one value,
like a sentinel 0). Missing values (NaN) come in three kinds, as in real tables: completely at
random over a table, concentrated in a few columns (a column 30-90% empty), and depending on
the value itself (large values go unrecorded). The feature count is shared by a batch, the
class count varies per table.

>>> import torch
>>> batch = sample_tables(4, n_rows=50, n_features=6, generator=torch.Generator().manual_seed(0))
>>> batch.x.shape, batch.y.shape, batch.n_classes.shape
(torch.Size([4, 50, 6]), torch.Size([4, 50]), torch.Size([4]))
>>> bool((batch.y < batch.n_classes[:, None]).all())
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

ACTIVATIONS = (torch.tanh, torch.relu, torch.sin, torch.abs, lambda z: z, lambda z: z.clamp(-1, 1))


@dataclass
class TableBatch:
    """x: (B, R, F) float, NaN = missing. y: (B, R) long. n_classes: (B,) long."""

    x: Tensor
    y: Tensor
    n_classes: Tensor


def sample_tables(
    batch: int,
    n_rows: int,
    n_features: int,
    *,
    max_classes: int = 10,
    generator: torch.Generator | None = None,
) -> TableBatch:
    """``batch`` tables of ``n_rows`` rows and ``n_features`` features from the SCM prior."""
    g = generator
    nodes = _scm_nodes(batch, n_rows, n_features, g)  # (B, R, K)
    k = nodes.shape[2]
    # A random subset of nodes: the first n_features of a random permutation are features,
    # the next one is the target.
    order = torch.rand(batch, k, generator=g).argsort(1)[:, : n_features + 1]
    picked = nodes.gather(2, order[:, None, :].expand(-1, n_rows, -1))  # (B, R, F + 1)
    x, target = picked[..., :n_features], picked[..., n_features]
    n_classes = _class_counts(batch, max_classes, g)
    levels = _imbalanced_levels(_random_levels(n_classes, g), n_classes, g)
    y = _permute_codes(_cut_at(target, levels), n_classes, g)
    x = _warp(x, g)
    x = _categorise(x, g)
    x = _add_missing(x, g)
    return TableBatch(x, y, n_classes)


def _scm_nodes(batch: int, n_rows: int, n_features: int, g: torch.Generator | None) -> Tensor:
    """All node values (B, R, K) of random layered noisy MLPs, one per table.

    A few root causes (1-6) feed layers of ``width`` nodes: few roots make the nodes share
    causes, so features carry signal about the target (many independent roots give tables
    where almost nothing is predictable, a weak training signal).
    """
    width = max(n_features + 1, int(torch.randint(8, 24, (1,), generator=g)))
    n_layers = int(torch.randint(2, 5, (1,), generator=g))
    n_roots = int(torch.randint(1, 7, (1,), generator=g))
    gaussian = torch.rand(batch, 1, 1, generator=g) < 0.5
    normal = torch.randn(batch, n_rows, n_roots, generator=g)
    uniform = torch.rand(batch, n_rows, n_roots, generator=g) * 3.4 - 1.7
    h = torch.where(gaussian, normal, uniform)  # (B, R, n_roots) root causes
    act = torch.randint(len(ACTIVATIONS), (batch,), generator=g)
    noise = torch.rand(batch, 1, 1, generator=g) * 0.3 + 0.01  # noise scale per table
    keep = torch.rand(batch, 1, 1, generator=g) * 0.7 + 0.3  # edge density per table
    layers = []
    for _ in range(n_layers):
        d_in = h.shape[2]
        w = torch.randn(batch, d_in, width, generator=g) / d_in**0.5
        w = w * (torch.rand(batch, d_in, width, generator=g) < keep) / keep**0.5
        b = torch.randn(batch, 1, width, generator=g) * 0.5
        z = h @ w + b  # (B, R, W)
        # One activation per table: all are cheap at this size, so compute each and select.
        out = torch.stack([f(z) for f in ACTIVATIONS], 0)  # (A, B, R, W)
        h = out[act, torch.arange(batch)]
        h = h + noise * torch.randn(h.shape, generator=g)
        layers.append(h)
    return torch.cat(layers, 2)


def _class_counts(batch: int, max_classes: int, g: torch.Generator | None) -> Tensor:
    """Half binary tables (the common real case), half uniform over 3..max_classes."""
    multi = torch.randint(3, max_classes + 1, (batch,), generator=g)
    return torch.where(torch.rand(batch, generator=g) < 0.5, torch.full_like(multi, 2), multi)


def _random_levels(n_bins: Tensor, g: torch.Generator | None) -> Tensor:
    """(B, M - 1) sorted cut levels in [0.05, 0.95], n_bins - 1 used per row, the rest 1.0.

    Unused levels are masked *before* sorting: otherwise a binary table would be cut at the
    smallest of M - 1 uniforms, i.e. almost always very unbalanced.
    """
    m = int(n_bins.max())
    used = torch.arange(m - 1) < (n_bins[:, None] - 1)  # (B, M - 1)
    levels = torch.rand(n_bins.shape[0], m - 1, generator=g) * 0.9 + 0.05
    return levels.masked_fill(~used, 1.0).sort(1).values


def _imbalanced_levels(levels: Tensor, n_bins: Tensor, g: torch.Generator | None) -> Tensor:
    """Half the binary rows get a minority share log-uniform in [0.03, 0.5], at either end."""
    b = n_bins.shape[0]
    share = torch.exp(torch.empty(b).uniform_(math.log(0.03), math.log(0.5), generator=g))
    share = torch.where(torch.rand(b, generator=g) < 0.5, share, 1 - share)
    pick = (n_bins == 2) & (torch.rand(b, generator=g) < 0.5)
    out = levels.clone()
    out[:, 0] = torch.where(pick, share, levels[:, 0])
    return out


def _cut_at(v: Tensor, levels: Tensor) -> Tensor:
    """Codes (B, R) of v (B, R) cut at the quantile levels (B, M - 1) (1.0 = unused)."""
    rows = v.shape[1]
    idx = (levels.clamp(max=1.0) * (rows - 1)).long()
    cuts = v.sort(1).values.gather(1, idx)  # (B, M - 1)
    cuts = torch.where(levels < 1.0, cuts, torch.full_like(cuts, float("inf")))
    return (v[:, :, None] > cuts[:, None, :]).sum(-1)


def _quantile_cut(v: Tensor, n_bins: Tensor, g: torch.Generator | None) -> Tensor:
    """Codes (B, R) of v (B, R) cut at n_bins - 1 random quantiles per table."""
    return _cut_at(v, _random_levels(n_bins, g))


def _permute_codes(codes: Tensor, n_codes: Tensor, g: torch.Generator | None) -> Tensor:
    """codes (B, R) relabelled by a random permutation of 0..n_codes-1 per table."""
    batch = codes.shape[0]
    m = int(n_codes.max())
    keys = torch.rand(batch, m, generator=g)
    keys = keys.masked_fill(torch.arange(m) >= n_codes[:, None], 2.0)  # unused codes last
    perm = keys.argsort(1)
    return perm.gather(1, codes)


def _categorise(x: Tensor, g: torch.Generator | None) -> Tensor:
    """Replace a random share of features (0-60% per table) by permuted bin codes."""
    batch, rows, f = x.shape
    share = torch.rand(batch, 1, generator=g) * 0.6
    cat = torch.rand(batch, f, generator=g) < share  # (B, F)
    bins = torch.randint(2, 9, (batch * f,), generator=g)
    flat = x.permute(0, 2, 1).reshape(batch * f, rows)  # (B*F, R): one column per row
    codes = _permute_codes(_quantile_cut(flat, bins, g), bins, g).float()
    codes = codes.reshape(batch, f, rows).permute(0, 2, 1)
    return torch.where(cat[:, None, :], codes, x)


def _warp(x: Tensor, g: torch.Generator | None) -> Tensor:
    """Make some numeric columns look measured: skewed, on a coarse grid, or spiked.

    Per column with probability 0.15 each: exp (a log-normal-like skew, as cholesterol);
    rounding to a grid of 10-40 steps over the column's spread (ages in years, doses); a
    spike, where 10-50% of the rows take the column's minimum (a sentinel 0, ``oldpeak`` 0).
    """
    b, r, f = x.shape
    u = torch.rand(3, b, 1, f, generator=g)
    z = (x - x.mean(1, keepdim=True)) / x.std(1, keepdim=True).clamp(min=1e-6)
    x = torch.where(u[0] < 0.15, torch.exp(z.clamp(-4, 4)), x)
    spread = (x.amax(1, keepdim=True) - x.amin(1, keepdim=True)).clamp(min=1e-6)
    step = spread / torch.randint(10, 41, (b, 1, f), generator=g)
    x = torch.where(u[1] < 0.15, torch.round(x / step) * step, x)
    share = torch.rand(b, 1, f, generator=g) * 0.4 + 0.1
    spike = (u[2] < 0.15) & (torch.rand(b, r, f, generator=g) < share)
    return torch.where(spike, x.amin(1, keepdim=True).expand_as(x), x)


def _add_missing(x: Tensor, g: torch.Generator | None) -> Tensor:
    """Missing cells (NaN) of three kinds, each in some of the tables.

    Completely at random (a third of the tables, up to 20% of the cells); concentrated in
    columns (a sixth: each column with probability 0.2 loses 30-90% of its cells); depending
    on the value (a sixth: per column with probability 0.3, cells above a random quantile go
    missing with probability up to 0.8). Labels are never missing.
    """
    b, r, f = x.shape
    mcar = (torch.rand(b, 1, 1, generator=g) < 0.3) * torch.rand(b, 1, 1, generator=g) * 0.2
    missing = torch.rand(x.shape, generator=g) < mcar
    heavy = (torch.rand(b, 1, 1, generator=g) < 1 / 6) & (torch.rand(b, 1, f, generator=g) < 0.2)
    rate = torch.rand(b, 1, f, generator=g) * 0.6 + 0.3
    missing |= heavy & (torch.rand(x.shape, generator=g) < rate)
    mnar = (torch.rand(b, 1, 1, generator=g) < 1 / 6) & (torch.rand(b, 1, f, generator=g) < 0.3)
    level = torch.rand(b, 1, f, generator=g) * 0.5 + 0.4  # cells above this quantile
    ranks = x.argsort(1).argsort(1).float() / max(r - 1, 1)  # (B, R, F) in [0, 1]
    p = torch.rand(b, 1, f, generator=g) * 0.8
    missing |= mnar & (ranks > level) & (torch.rand(x.shape, generator=g) < p)
    return x.masked_fill(missing, float("nan"))
