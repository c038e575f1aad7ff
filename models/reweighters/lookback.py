"""RIMformer's Reweighter: a transformer block over the candidate and the last k values."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..layers import CastedLinear, RotaryEmbedding, SwiGLU, rms_norm


class LookbackTransformerReweighter(nn.Module):
    """RIMformer's k-lookback Reweighter ``T(h) = MLP(Norm(A')) + A'``, a pre-norm block.

    At every position of the sequence on its own, the tokens are time steps: the candidate
    (time 0), ``previous`` (time 1) and the older values in ``context``, newest first:
    ``h = (z~, z^(n), ..., z^(n-k+1))``. The paper's A' is "the attention output
    representation of the candidate token after self-attention over the history and
    candidate"; read as in every transformer block, that representation is the candidate's
    residual stream after the attention sublayer:

        A' = z~ + Attn(Norm(h))[candidate]            T(h) = A' + MLP(Norm(A'))

    so the paper's equation is the MLP half of a pre-norm block whose attention half adds to
    the candidate (nanoGPT: ``x = x + attn(ln(x)); x = x + mlp(ln(x))``). Norm is RMSNorm, MLP
    a SwiGLU; RoPE over the time index tells the tokens' ages apart (attention alone would be
    blind to their order). The window holds the newest ``k`` past values: fewer (at the start
    of a recursion) give a shorter window, more are ignored.

    The last layer of each residual branch (the attention's output projection, the SwiGLU's
    down projection) starts at zero, so ``T`` starts as the identity on the candidate (TRM's
    Reweighter) and learns how far to depart from it; the literal reading (A' = the attention
    output alone) let nothing of the candidate through but attention over the history and
    scrambled every update at initialisation (issue 16).

    Only the candidate's query is computed: A' is all T needs, and it equals the candidate row
    of full self-attention over the window.

    >>> r = LookbackTransformerReweighter(k=3, dim=16, heads=2)
    >>> c, p, older = torch.randn(3, 2, 5, 16).unbind(0)              # (B, L, D) each
    >>> r(c, p).shape, r(c, p, older).shape
    (torch.Size([2, 5, 16]), torch.Size([2, 5, 16]))
    >>> torch.equal(r(c, p, older), c)                                # the identity at init
    True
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
        with torch.no_grad():  # zero residual branches: the block starts as the identity
            self.o_proj.weight.zero_()
            self.mlp.down_proj.weight.zero_()

    def forward(self, candidate: torch.Tensor, previous: torch.Tensor, *context) -> torch.Tensor:
        history = (previous, *context)[: self.k]  # newest first
        h = torch.stack((candidate, *history), dim=-2)  # (..., T, D), T = 1 + len(history)
        attended = self.attend(rms_norm(h).reshape(-1, h.shape[-2], self.dim))
        a = candidate + attended.view(candidate.shape)  # A'
        return a + self.mlp(rms_norm(a))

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
