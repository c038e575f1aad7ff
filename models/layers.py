"""Layers of the tiny recursive reasoners (TRM, HRM): init, linear, RMSNorm, SwiGLU, RoPE,
attention.

Every linear layer keeps its weight in fp32 and casts it to the input's dtype at use, so a
network runs in bf16 by being fed bf16 activations while the optimizer only ever sees fp32
weights. No layer has a bias unless asked for one (only the halting head is).

>>> import torch
>>> h = torch.randn(2, 5, 64)                                        # (B, L, D)
>>> h = rms_norm(h + Attention(64, heads=4, rope=RotaryEmbedding(16, max_len=5))(h))
>>> h = rms_norm(h + SwiGLU(64, expansion=4)(h))                     # one post-norm block
>>> h.shape
torch.Size([2, 5, 64])
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .wide_linear import wide_linear

# The std of a standard normal truncated to [-2, 2]. Dividing by it makes the *truncated*
# samples have the requested std (the JAX/Flax convention the reference models follow);
# torch's trunc_normal_ alone gives only 0.88 of it.
_TRUNCATED_STD = math.sqrt(1 - 4 * math.exp(-2) / math.sqrt(2 * math.pi) / math.erf(math.sqrt(2)))


def trunc_normal_(tensor: torch.Tensor, std: float = 1.0) -> torch.Tensor:
    """Fill ``tensor`` in place from a normal truncated at 2 sigma whose std is ``std``.

    >>> _ = torch.manual_seed(0)
    >>> w = trunc_normal_(torch.empty(100_000), std=0.5)
    >>> round(w.std().item(), 2), bool(w.abs().max() <= 2 * 0.5 / _TRUNCATED_STD)
    (0.5, True)
    """
    # Inverse-CDF sampling: erf maps [-2, 2] sigma to [-edge, edge], erfinv maps back; the clamp
    # only guards against rounding at the edges.
    edge = math.erf(2 / math.sqrt(2))
    with torch.no_grad():
        tensor.uniform_(-edge, edge).erfinv_().mul_(math.sqrt(2)).clamp_(-2.0, 2.0)
        return tensor.mul_(std / _TRUNCATED_STD)


def lecun_normal_(weight: torch.Tensor) -> torch.Tensor:
    """Truncated LeCun-normal init: std 1/sqrt(fan_in), fan_in = ``weight.shape[-1]``.

    >>> lecun_normal_(torch.empty(3, 4)).shape
    torch.Size([3, 4])
    """
    return trunc_normal_(weight, std=weight.shape[-1] ** -0.5)


class CastedLinear(nn.Module):
    """A linear layer whose fp32 weight is cast to the input dtype at use; no bias by default.

    >>> lin = CastedLinear(4, 3)
    >>> lin(torch.ones(2, 4, dtype=torch.bfloat16)).dtype, lin.weight.dtype
    (torch.bfloat16, torch.float32)
    """

    def __init__(self, in_features: int, out_features: int, bias: bool = False):
        super().__init__()
        self.weight = nn.Parameter(lecun_normal_(torch.empty(out_features, in_features)))
        self.bias = nn.Parameter(torch.zeros(out_features)) if bias else None
        self.widens = out_features > in_features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        bias = None if self.bias is None else self.bias.to(x.dtype)
        weight = self.weight.to(x.dtype)
        if self.widens and torch.is_grad_enabled():  # a faster weight gradient (wide_linear.py)
            return wide_linear(x, weight, bias)
        return F.linear(x, weight, bias)

    def extra_repr(self) -> str:
        out_features, in_features = self.weight.shape
        return f"{in_features}, {out_features}, bias={self.bias is not None}"


def fp32_block(t: torch.Tensor):
    """A block that autocast does not reach on ``t``'s device: the heads whose outputs are
    halting decisions and log-weights (q_halt, the value, the noise scale) compute in fp32
    there, where bf16's 8-bit mantissa would round a logit of -300 by up to 1.

    >>> with torch.autocast("cpu", dtype=torch.bfloat16), fp32_block(torch.ones(1)):
    ...     (torch.ones(2, 3) @ torch.ones(3)).dtype
    torch.float32
    """
    return torch.autocast(t.device.type, enabled=False)


def rms_norm(x: torch.Tensor, eps: float = 1e-5, dim: int = -1) -> torch.Tensor:
    """RMSNorm without a gain over axis ``dim``, computed in fp32 and cast back.

    >>> rms_norm(torch.tensor([[3.0, 4.0]]), eps=0.0)   # rms = sqrt(12.5)
    tensor([[0.8485, 1.1314]])
    """
    x32 = x.float()
    x32 = x32 * torch.rsqrt(x32.square().mean(dim, keepdim=True) + eps)
    return x32.to(x.dtype)


def swiglu_width(dim: int, expansion: float) -> int:
    """SwiGLU's inner width: round(expansion * dim * 2/3) rounded up to a multiple of 256.

    The 2/3 keeps the parameter count of a plain MLP of width ``expansion * dim``.

    >>> swiglu_width(512, 4), swiglu_width(81 + 16, 4)
    (1536, 512)
    """
    return -(-round(expansion * dim * 2 / 3) // 256) * 256


class SwiGLU(nn.Module):
    """``down(silu(gate(x)) * up(x))`` with gate and up fused into one linear layer.

    >>> SwiGLU(512, expansion=4).down_proj.weight.shape               # (D, inner)
    torch.Size([512, 1536])
    """

    def __init__(self, dim: int, expansion: float = 4.0):
        super().__init__()
        self.inner = swiglu_width(dim, expansion)
        self.gate_up_proj = CastedLinear(dim, 2 * self.inner)
        self.down_proj = CastedLinear(self.inner, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        gate, up = self.gate_up_proj(x).chunk(2, dim=-1)  # (..., inner) each
        return self.down_proj(F.silu(gate) * up)


class RotaryEmbedding(nn.Module):
    """Rotary position embedding (RoPE) for tensors laid out ``(B, L, heads, head_dim)``.

    Channel ``i`` and channel ``i + head_dim/2`` form a pair that position ``t`` rotates by the
    angle ``t * theta**(-2i/head_dim)`` (the "rotate half" layout), so a query-key dot product
    depends only on the positions' difference. Computed in fp32, cast back.

    >>> rope = RotaryEmbedding(head_dim=8, max_len=16)
    >>> q = torch.randn(2, 16, 4, 8)                                  # (B, L, H, hd)
    >>> torch.allclose(rope(q).norm(dim=-1), q.norm(dim=-1), atol=1e-5)  # a rotation
    True
    """

    def __init__(self, head_dim: int, max_len: int, theta: float = 1e4):
        super().__init__()
        if head_dim % 2:
            raise ValueError(f"RoPE rotates channel pairs: head_dim must be even, got {head_dim}")
        inv_freq = theta ** -(torch.arange(0, head_dim, 2, dtype=torch.float32) / head_dim)
        angles = torch.outer(torch.arange(max_len, dtype=torch.float32), inv_freq)  # (L, hd/2)
        angles = torch.cat((angles, angles), dim=-1)  # (L, hd): one angle per pair, twice
        self.register_buffer("cos", angles.cos(), persistent=False)
        self.register_buffer("sin", angles.sin(), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, L, H, hd)
        L = x.shape[-3]
        if L > self.cos.shape[0]:
            raise ValueError(f"RoPE was built for {self.cos.shape[0]} positions, got {L}")
        cos, sin = self.cos[:L, None], self.sin[:L, None]  # (L, 1, hd)
        x32 = x.float()
        x1, x2 = x32.chunk(2, dim=-1)
        rotated_half = torch.cat((-x2, x1), dim=-1)  # the pair partner, with the sine's sign
        return (x32 * cos + rotated_half * sin).to(x.dtype)


class Attention(nn.Module):
    """Multi-head non-causal self-attention with fused qkv, optional RoPE, no biases.

    >>> attn = Attention(64, heads=8)
    >>> attn(torch.randn(2, 10, 64)).shape                            # (B, L, D)
    torch.Size([2, 10, 64])
    """

    def __init__(self, dim: int, heads: int, rope: RotaryEmbedding | None = None):
        super().__init__()
        if dim % heads:
            raise ValueError(f"attention needs dim divisible by heads, got {dim} and {heads}")
        self.heads, self.head_dim = heads, dim // heads
        self.qkv_proj = CastedLinear(dim, 3 * dim)
        self.o_proj = CastedLinear(dim, dim)
        self.rope = rope

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, L, D)
        B, L, D = x.shape
        qkv = self.qkv_proj(x).view(B, L, 3, self.heads, self.head_dim)
        q, k, v = qkv.unbind(2)  # (B, L, H, hd) each
        if self.rope is not None:
            q, k = self.rope(q), self.rope(k)
        q, k, v = (t.transpose(1, 2) for t in (q, k, v))  # (B, H, L, hd)
        out = F.scaled_dot_product_attention(q, k, v)  # softmax(q k^T / sqrt(hd)) v
        return self.o_proj(out.transpose(1, 2).reshape(B, L, D))
