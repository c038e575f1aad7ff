"""Reweighters R: how a candidate update is weighed against the past (one module each).

Each Reweighter is a batched module called as ``R(candidate, previous, *context)`` that returns
the new value, shaped like ``candidate``. ``REWEIGHTERS`` names the per-site sets a Reasoner
binds to its "z" and "y" reweight sites; adding one is one ``register`` call:

=============  ====================================================================
reweighter     what the "z" and "y" reweight sites compute
=============  ====================================================================
identity       keep the candidate (TRM, HRM)
ema            alpha * candidate + (1 - alpha) * previous, alpha fixed (``alpha``)
learnable      the same with one learned scalar alpha per site
gated          alpha = sigmoid(Linear(candidate)) per unit, on both sites (RIMA)
gated_z        gated on the z site only (y keeps the identity)
gated_y        gated on the y site only
lookback       k-lookback transformer block (RIMformer; needs a program with a history)
=============  ====================================================================

>>> sorted(make_reweighters("gated_z", dim=8)), make_reweighters("identity", dim=8)
(['z'], {})
>>> needs_history("lookback"), needs_history("gated")
(True, False)
"""

from __future__ import annotations

from collections.abc import Callable

from torch import nn

from rimppl.registry import Registry

from .ema import EMAReweighter, GatedEMA, IdentityReweighter, LearnableEMA
from .lookback import LookbackTransformerReweighter

# name -> factory(dim, *, alpha, k, heads) -> {site: Reweighter}; an absent site is the identity.
REWEIGHTERS = Registry("reweighter")
_HISTORY: set[str] = set()  # reweighters that read the program's history (context values)


def register(name: str, *, history: bool = False, help: str = "") -> Callable:
    """Decorator: register a factory ``(dim, *, alpha, k, heads) -> {site: module}``."""

    def decorator(fn: Callable[..., dict[str, nn.Module]]) -> Callable[..., dict[str, nn.Module]]:
        REWEIGHTERS.register(name, fn, help=help)
        if history:
            _HISTORY.add(name)
        return fn

    return decorator


@register("identity", help="keep the candidate (TRM, HRM)")
def _identity(dim, *, alpha, k, heads):
    return {}


@register("ema", help="fixed-alpha EMA on z and y")
def _ema(dim, *, alpha, k, heads):
    return {"z": EMAReweighter(alpha), "y": EMAReweighter(alpha)}


@register("learnable", help="learned scalar alpha per site")
def _learnable(dim, *, alpha, k, heads):
    return {"z": LearnableEMA(alpha), "y": LearnableEMA(alpha)}


def _gated(sites: str):
    def make(dim, *, alpha, k, heads):
        return {s: GatedEMA(dim, init_alpha=alpha) for s in sites}

    return make


register("gated", help="gated EMA on z and y (RIMA)")(_gated("zy"))
register("gated_z", help="gated EMA on z only")(_gated("z"))
register("gated_y", help="gated EMA on y only")(_gated("y"))


@register("lookback", history=True, help="k-lookback transformer (RIMformer)")
def _lookback(dim, *, alpha, k, heads):
    return {s: LookbackTransformerReweighter(k, dim, heads) for s in "zy"}


def make_reweighters(
    name: str, dim: int, *, alpha: float = 0.5, k: int = 4, heads: int = 8
) -> dict[str, nn.Module]:
    """The Reweighters ``name`` binds per site (``{"z": R_L, "y": R_H}``)."""
    return REWEIGHTERS.build(name, dim, alpha=alpha, k=k, heads=heads)


def needs_history(name: str) -> bool:
    """Whether reweighter ``name`` weighs against a history the program must keep."""
    REWEIGHTERS.get(name)  # unknown names fail here, with the list
    return name in _HISTORY


__all__ = [
    "EMAReweighter",
    "GatedEMA",
    "IdentityReweighter",
    "LearnableEMA",
    "LookbackTransformerReweighter",
    "REWEIGHTERS",
    "make_reweighters",
    "needs_history",
    "register",
]
