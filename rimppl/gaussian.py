"""``rim.Gaussian(loc, scale)``: a Normal proposal without torch.distributions' machinery.

A handler that returns ``Normal(loc, scale)`` pays for building a Distribution object at
every site (broadcasting, argument checks, the rsample path: about 15-30 us on a CPU); the
interpreter only needs ``loc`` and ``scale``. ``Gaussian`` is those two numbers in a slot
class. Every interpreter understands it: Unroll and Gibbs' generate sites take its mean
``loc``; SMC samples it (one fused ``torch.normal`` for a number scale, ``loc + scale * eps``
otherwise and when ``grad=True``, so gradients reach both); Gibbs' solve sites sample it.
A number ``scale`` below 0 (or NaN) is refused when the Gaussian is made; a tensor ``scale`` is
not checked (that would sync the device at every site); ``to_distribution()`` gives the
validated ``Normal``.

>>> import torch, rimppl as rim
>>> g = rim.Gaussian(torch.zeros(3), 2.0)
>>> g.mean, g.sample().shape, g.log_prob(torch.zeros(3)).round(decimals=4)
(tensor([0., 0., 0.]), torch.Size([3]), tensor([-1.6121, -1.6121, -1.6121]))
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch.distributions import Normal

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


class Gaussian:
    """N(loc, scale^2) elementwise; ``loc`` and ``scale`` are tensors or floats that broadcast."""

    __slots__ = ("loc", "scale")

    def __init__(self, loc: torch.Tensor | float, scale: torch.Tensor | float):
        if not isinstance(scale, torch.Tensor) and not scale >= 0:  # NaN fails this too
            # A number is checked for free; a tensor scale would cost a device sync per site.
            raise ValueError(f"rim.Gaussian: scale must be a number >= 0, got {scale!r}")
        self.loc = loc
        self.scale = scale

    @property
    def shape(self) -> torch.Size:
        return torch.broadcast_shapes(_shape(self.loc), _shape(self.scale))

    @property
    def mean(self) -> torch.Tensor:
        loc = torch.as_tensor(self.loc)
        return loc if loc.shape == self.shape else loc.expand(self.shape)

    @property
    def stddev(self) -> torch.Tensor:
        scale = torch.as_tensor(self.scale)
        return scale if scale.shape == self.shape else scale.expand(self.shape)

    @property
    def variance(self) -> torch.Tensor:
        return self.stddev.square()

    def sample(self) -> torch.Tensor:
        """One draw, no gradient: one fused ``torch.normal`` when the scale is a number."""
        with torch.no_grad():
            loc, scale = self.loc, self.scale
            if isinstance(loc, torch.Tensor) and not isinstance(scale, torch.Tensor):
                return torch.normal(loc, float(scale))
            return self.rsample()

    def rsample(self) -> torch.Tensor:
        """One reparameterised draw ``loc + scale * eps``: gradients reach loc and scale."""
        like = self.loc if isinstance(self.loc, torch.Tensor) else torch.as_tensor(self.scale)
        eps = torch.randn(self.shape, dtype=like.dtype, device=like.device)
        return self.loc + self.scale * eps

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        scale = torch.as_tensor(self.scale)
        z = (value - self.loc) / scale
        return -0.5 * z * z - scale.log() - _HALF_LOG_2PI

    def to_distribution(self) -> Normal:
        return Normal(self.loc, self.scale)

    def __repr__(self) -> str:
        return f"Gaussian(loc: {_describe(self.loc)}, scale: {_describe(self.scale)})"


def _shape(v: Any) -> torch.Size:
    return v.shape if isinstance(v, torch.Tensor) else torch.Size()


def _describe(v: Any) -> str:
    return f"tensor{tuple(v.shape)}" if isinstance(v, torch.Tensor) else repr(v)
