"""Reweighters R for RIMA and RIMformer: how a candidate update is weighed against the past.

Each is a batched module called as ``R(candidate, previous, *context)`` that returns the new
value, shaped like ``candidate``. TRM's Reweighter is the identity; RIMA's is an exponential
moving average ``alpha * candidate + (1 - alpha) * previous`` with alpha fixed, learned or gated
on the candidate; RIMformer's is a transformer block over the candidate and the last k values.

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
import torch.nn.functional as F
from torch import nn

from .layers import CastedLinear, RotaryEmbedding, SwiGLU, rms_norm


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


class LookbackTransformerReweighter(nn.Module):
    """RIMformer's k-lookback Reweighter ``T(h) = MLP(Norm(A')) + A'``.

    At every position of the sequence on its own, the tokens are time steps: the candidate
    (time 0), ``previous`` (time 1) and the older values in ``context``, newest first. A' is the
    candidate token's multi-head attention output over those tokens; Norm is RMSNorm and MLP a
    SwiGLU. RoPE over the time index tells the tokens' ages apart (attention alone would be
    blind to their order). The window holds the newest ``k`` past values: fewer (at the start
    of a recursion) give a shorter window, more are ignored.

    Only the candidate's query is computed: A' is all T needs, and it equals the candidate row
    of full self-attention over the window.

    >>> r = LookbackTransformerReweighter(k=3, dim=16, heads=2)
    >>> c, p, older = torch.randn(3, 2, 5, 16).unbind(0)              # (B, L, D) each
    >>> r(c, p).shape, r(c, p, older).shape
    (torch.Size([2, 5, 16]), torch.Size([2, 5, 16]))
    """

    def __init__(
        self, k: int, dim: int, heads: int, expansion: float = 4.0, rope_theta: float = 1e4
    ):
        super().__init__()
        if k < 1:
            raise ValueError(f"a k-lookback Reweighter needs k >= 1, got {k}")
        if dim % heads:
            raise ValueError(f"dim {dim} is not divisible by heads {heads}")
        self.k, self.dim, self.heads, self.head_dim = k, dim, heads, dim // heads
        self.q_proj = CastedLinear(dim, dim)
        self.kv_proj = CastedLinear(dim, 2 * dim)
        self.o_proj = CastedLinear(dim, dim)
        self.rope = RotaryEmbedding(self.head_dim, k + 1, rope_theta)
        self.mlp = SwiGLU(dim, expansion)

    def forward(self, candidate: torch.Tensor, previous: torch.Tensor, *context) -> torch.Tensor:
        history = (previous, *context)[: self.k]  # newest first
        h = torch.stack((candidate, *history), dim=-2)  # (..., T, D), T = 1 + len(history)
        a = self.attend(h.reshape(-1, h.shape[-2], self.dim)).view(candidate.shape)  # A'
        return self.mlp(rms_norm(a)) + a

    def attend(self, h: torch.Tensor) -> torch.Tensor:  # (N, T, D) -> (N, D)
        N, T, D = h.shape
        # The candidate sits at time 0, where RoPE is the identity: its query needs no rotation.
        q = self.q_proj(h[:, :1]).view(N, 1, self.heads, self.head_dim)
        k, v = self.kv_proj(h).view(N, T, 2, self.heads, self.head_dim).unbind(2)
        k = self.rope(k)  # (N, T, H, hd)
        q, k, v = (t.transpose(1, 2) for t in (q, k, v))  # (N, H, T or 1, hd)
        out = F.scaled_dot_product_attention(q, k, v)  # (N, H, 1, hd)
        return self.o_proj(out.reshape(N, D))

    def extra_repr(self) -> str:
        return f"k={self.k}, dim={self.dim}, heads={self.heads}"
