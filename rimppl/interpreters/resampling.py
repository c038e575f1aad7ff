"""Resampling, shared by SMC and Gibbs: *when* a problem's rows are resampled
(:class:`ResampleRule`) and *how* (batched schemes: normalised weights (B, K) -> ancestor
indices (B, K)).

When. ``resample="adaptive"`` resamples a problem when its ESS over its K rows, 1 / sum_k W_k^2,
falls below ``ess_threshold * K``; ``"always"`` after every weighted step; ``"never"`` keeps
importance weights. A failed problem (its weights died or turned invalid) is never resampled.

>>> import torch
>>> rule = ResampleRule("adaptive", ess_threshold=0.5, rows=4, batch=2)
>>> sum_sq = torch.tensor([1.0, 0.25])        # ESS 1 and 4 (uniform)
>>> rule.need(sum_sq).tolist(), rule.need(sum_sq, alive=torch.tensor([False, True])).tolist()
([True, False], [False, False])
>>> ResampleRule("never", 0.5, 4, 2).need(sum_sq) is None
True

How. Schemes are chosen by name from ``RESAMPLERS`` (a :class:`rimppl.registry.Registry`). Every
scheme gives each particle an expected number of offspring K * W_k. Multinomial draws K
independent ancestors; stratified draws one uniform per stratum [k/K, (k+1)/K); systematic one
uniform shared by all strata; residual keeps floor(K W_k) copies and draws the rest
multinomially from the remainders. The inverse-CDF schemes clamp the index to the last particle
of positive weight: with float32 weights whose cumulative sum ends just below 1 a uniform near 1
would otherwise land on K, or (clamped to K-1) on a last particle of weight 0, an impossible one.

>>> w = torch.tensor([[0.5, 0.25, 0.25, 0.0]])
>>> systematic(w, u=torch.tensor([[0.1]]))
tensor([[0, 0, 1, 2]])
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from rimppl.registry import Registry

RESAMPLE_MODES = ("adaptive", "always", "never")


class ResampleRule:
    """When the rows of each of a run's ``batch`` problems (``rows`` each) are resampled.

    Args:
        mode: one of ``RESAMPLE_MODES`` (see the module docstring).
        ess_threshold: the adaptive threshold as a fraction of ``rows``.
    """

    def __init__(
        self,
        mode: str,
        ess_threshold: float,
        rows: int,
        batch: int,
        device: torch.device | str = "cpu",
    ):
        self.mode = mode
        # The adaptive rule ESS < threshold * rows, written on sum_k W_k^2 = 1 / ESS so that
        # no step takes a reciprocal; a threshold of 0 never resamples.
        thr = ess_threshold * rows
        self.inv_threshold = 1.0 / thr if thr > 0 else math.inf
        self.everyone = torch.ones(batch, dtype=torch.bool, device=device)

    def need(self, sum_sq: torch.Tensor, alive: torch.Tensor | None = None) -> torch.Tensor | None:
        """(B,) bool: the problems to resample now, given sum_sq (B,) = sum_k W_k^2 of their
        normalised weights and ``alive`` (B,) the problems not failed (None: all of them);
        None with ``mode="never"``."""
        if self.mode == "never":
            return None
        if self.mode == "always":
            return self.everyone if alive is None else alive
        need = sum_sq > self.inv_threshold
        return need if alive is None else need & alive


def _inverse_cdf(weights: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Ancestors for sorted uniforms u (B, K) in [0, 1) under the weights' CDF.

    A uniform beyond the CDF's float sum (just below 1) takes the last particle of positive
    weight, never one of weight 0 after it:

    >>> w = torch.tensor([[0.5, 0.5 - 2**-20, 0.0]])
    >>> _inverse_cdf(w, torch.tensor([[0.25, 0.75, 0.9999999]])).tolist()
    [[0, 1, 1]]
    """
    cdf = weights.cumsum(-1)
    idx = torch.searchsorted(cdf, u.contiguous(), right=True)
    slots = torch.arange(weights.shape[-1], device=weights.device)
    last = torch.where(weights > 0, slots, 0).amax(-1, keepdim=True)  # (B, 1)
    return torch.minimum(idx, last)


def _strata(weights: torch.Tensor) -> torch.Tensor:
    k = weights.shape[-1]
    return torch.arange(k, device=weights.device, dtype=weights.dtype)


def multinomial(weights: torch.Tensor) -> torch.Tensor:
    """K independent draws per row from Categorical(weights)."""
    return torch.multinomial(weights, weights.shape[-1], replacement=True)


def stratified(weights: torch.Tensor, u: torch.Tensor | None = None) -> torch.Tensor:
    """One uniform in each of the K strata (u: (B, K) in [0, 1) for testing)."""
    k = weights.shape[-1]
    if u is None:
        u = torch.rand(weights.shape, device=weights.device, dtype=weights.dtype)
    return _inverse_cdf(weights, (_strata(weights) + u) / k)


def systematic(weights: torch.Tensor, u: torch.Tensor | None = None) -> torch.Tensor:
    """One uniform per row, shared by all K strata (u: (B, 1) in [0, 1) for testing)."""
    k = weights.shape[-1]
    if u is None:
        u = torch.rand(weights.shape[:-1] + (1,), device=weights.device, dtype=weights.dtype)
    return _inverse_cdf(weights, (_strata(weights) + u) / k)


def residual(weights: torch.Tensor) -> torch.Tensor:
    """floor(K W_k) deterministic copies, the remaining R = K - sum floor draws multinomial."""
    b, k = weights.shape
    kw = weights * k
    copies = kw.floor()
    det = copies.sum(-1, keepdim=True)  # (B, 1) deterministic offspring per row
    rest = (kw - copies).clamp_(min=0)
    # A row with no remainder (R = 0) never uses its draws; give it uniform weights so that
    # torch.multinomial does not see an all-zero row.
    rest = torch.where(rest.sum(-1, keepdim=True) > 0, rest, torch.ones_like(rest))
    draws = torch.multinomial(rest, k, replacement=True)  # (B, K)
    slot = torch.arange(k, device=weights.device).expand(b, k)
    # Slot j < det takes the j-th deterministic copy: the first k with cumsum(copies) > j.
    det_idx = torch.searchsorted(copies.cumsum(-1), slot.to(copies.dtype), right=True)
    det_idx = det_idx.clamp_(max=k - 1)
    take_det = slot < det.long()
    # Slot j >= det takes residual draw j - det (draws are i.i.d., so any R of them will do).
    res_idx = draws.gather(-1, (slot - det.long()).clamp_(min=0))
    return torch.where(take_det, det_idx, res_idx)


RESAMPLERS = Registry("resampling scheme")
RESAMPLERS.register("multinomial", multinomial, help="K independent draws")
RESAMPLERS.register("stratified", stratified, help="one uniform per stratum")
RESAMPLERS.register("systematic", systematic, help="one uniform shared by all strata")
RESAMPLERS.register("residual", residual, help="floor(K W) copies, the rest multinomial")


def get_resampler(name: str) -> Callable[[torch.Tensor], torch.Tensor]:
    """The scheme registered as ``name`` (an unknown name raises the registry's error)."""
    return RESAMPLERS.get(name)
