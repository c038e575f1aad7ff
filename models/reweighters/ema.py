"""TRM's identity Reweighter and RIMA's EMA Reweighters.

RIMA's Reweighter is an exponential moving average ``alpha * candidate + (1 - alpha) *
previous`` with alpha fixed, learned (one scalar) or gated on the candidate (per unit).

>>> import torch, rimppl as rim
>>> @rim.program
... def rima(x, y, z, *, cycles=2, steps=3):
...     for _ in range(cycles):
...         for _ in range(steps):
...             z = rim.reweight("z", rim.solve("z", z, y + x), z)
...         y = rim.reweight("y", rim.generate("y", y, z), y)
...     return y
>>> f = lambda h, injection: torch.tanh(h + injection)
>>> m = rim.Machine(rima, solve=f, generate=f,
...                 reweight={"z": GatedEMA(8), "y": EMAReweighter(alpha=0.5)})
>>> x, y, z = torch.randn(3, 2, 5, 8).unbind(0)                   # (B, L, D) each
>>> m(x, y, z).shape
torch.Size([2, 5, 8])
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..layers import CastedLinear


def _ema(alpha, candidate: torch.Tensor, previous: torch.Tensor) -> torch.Tensor:
    return alpha * candidate + (1 - alpha) * previous


class IdentityReweighter(nn.Module):
    """TRM's (SimRIM's) Reweighter: keep the candidate, ignore the past.

    >>> IdentityReweighter()(torch.ones(2, 3), torch.zeros(2, 3))
    tensor([[1., 1., 1.],
            [1., 1., 1.]])
    """

    def forward(self, candidate: torch.Tensor, previous: torch.Tensor, *context) -> torch.Tensor:
        return candidate


class EMAReweighter(nn.Module):
    """Static EMA: ``alpha * candidate + (1 - alpha) * previous`` with a fixed alpha.

    >>> EMAReweighter(alpha=0.4)(torch.ones(1, 2), torch.zeros(1, 2))
    tensor([[0.4000, 0.4000]])
    """

    def __init__(self, alpha: float):
        super().__init__()
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"EMA alpha must lie in [0, 1], got {alpha}")
        self.alpha = float(alpha)

    def forward(self, candidate: torch.Tensor, previous: torch.Tensor, *context) -> torch.Tensor:
        return _ema(self.alpha, candidate, previous)

    def extra_repr(self) -> str:
        return f"alpha={self.alpha}"


class LearnableEMA(nn.Module):
    """EMA with one learned scalar ``alpha = sigmoid(logit)``; starts at ``init_alpha`` (0.5,
    i.e. logit 0, where the sigmoid's gradient is largest).

    >>> r = LearnableEMA(init_alpha=0.5)
    >>> r(torch.ones(1, 2), torch.zeros(1, 2))
    tensor([[0.5000, 0.5000]], grad_fn=<AddBackward0>)
    """

    def __init__(self, init_alpha: float = 0.5):
        super().__init__()
        if not 0.0 < init_alpha < 1.0:
            raise ValueError(f"init_alpha must lie in (0, 1) (a sigmoid's range), got {init_alpha}")
        self.logit = nn.Parameter(torch.tensor(math.log(init_alpha / (1 - init_alpha))))

    @property
    def alpha(self) -> torch.Tensor:
        return torch.sigmoid(self.logit)

    def forward(self, candidate: torch.Tensor, previous: torch.Tensor, *context) -> torch.Tensor:
        return _ema(self.alpha.to(candidate.dtype), candidate, previous)


class GatedEMA(nn.Module):
    """RIMA's dynamic Reweighter: a per-unit gate ``alpha = sigmoid(Linear(candidate))``.

    The gate is a D -> D linear layer with bias; its weight starts truncated LeCun-normal like
    every TRM layer, its bias at ``logit(init_alpha)`` (0 for the default 0.5), so the gates
    start spread around ``init_alpha``.

    >>> r = GatedEMA(dim=8)
    >>> c, p = torch.randn(2, 5, 8), torch.randn(2, 5, 8)             # (B, L, D)
    >>> r(c, p).shape
    torch.Size([2, 5, 8])
    """

    def __init__(self, dim: int, init_alpha: float = 0.5):
        super().__init__()
        if not 0.0 < init_alpha < 1.0:
            raise ValueError(f"init_alpha must lie in (0, 1) (a sigmoid's range), got {init_alpha}")
        self.gate = CastedLinear(dim, dim, bias=True)
        with torch.no_grad():
            self.gate.bias.fill_(math.log(init_alpha / (1 - init_alpha)))

    def alpha(self, candidate: torch.Tensor) -> torch.Tensor:  # (..., D), in (0, 1)
        return torch.sigmoid(self.gate(candidate))

    def forward(self, candidate: torch.Tensor, previous: torch.Tensor, *context) -> torch.Tensor:
        return _ema(self.alpha(candidate), candidate, previous)
