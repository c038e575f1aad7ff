"""Batched resampling schemes: normalised weights (B, K) -> ancestor indices (B, K).

Schemes are chosen by name from ``RESAMPLERS`` (a :class:`rimppl.registry.Registry`). Every
scheme gives each particle an expected number of offspring K * W_k. Multinomial draws K
independent ancestors; stratified draws one uniform per stratum [k/K, (k+1)/K); systematic one
uniform shared by all strata; residual keeps floor(K W_k) copies and draws the rest
multinomially from the remainders. The inverse-CDF schemes clamp the index to K-1: with float32
weights whose cumulative sum ends just below 1 a uniform near 1 would otherwise land on K.

>>> import torch
>>> from rimppl.interpreters.resampling import systematic
>>> w = torch.tensor([[0.5, 0.25, 0.25, 0.0]])
>>> systematic(w, u=torch.tensor([[0.1]]))
tensor([[0, 0, 1, 2]])
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from rimppl.registry import Registry


def _inverse_cdf(weights: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Ancestors for sorted uniforms u (B, K) in [0, 1) under the weights' CDF."""
    cdf = weights.cumsum(-1)
    idx = torch.searchsorted(cdf, u.contiguous(), right=True)
    return idx.clamp_(max=weights.shape[-1] - 1)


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
