"""A linear map whose weight gradient is computed in the faster of its two orientations.

The weight gradient of ``y = x W^T`` (x: (M, in), W: (out, in), g = dL/dy: (M, out)) is
``g^T x``, an (out, in) product over the M rows. torch computes it as ``g^T x`` for a
contiguous W. The same numbers come out of ``(x^T g)^T``, an (in, out) product then a
transpose, and on a CPU the two differ in speed by up to 2x: BLAS is faster when the product
has the smaller number of rows. Measured here (one thread, MKL, ms per weight gradient,
``g^T x`` vs ``(x^T g)^T``):

    layer           preset        M rows, in -> out   g^T x   (x^T g)^T
    MLP-T gate_up   sudoku6-cpu   6144, 52 -> 512      5.95     2.96
    SwiGLU gate_up  sudoku6-cpu   3328, 96 -> 512      3.44     2.86
    MLP-T gate_up   9x9 batch 8   4096, 97 -> 1024     14.5     11.9
    SwiGLU gate_up  9x9 batch 8   776, 512 -> 3072     19.2     18.1
    MLP-T down      sudoku6-cpu   6144, 256 -> 52      2.09     3.43
    SwiGLU down     sudoku6-cpu   3328, 256 -> 96      1.36     1.98

So a layer that widens (out > in: the gate/up projections, attention's qkv) takes its weight
gradient as ``(x^T g)^T`` through :func:`wide_linear`, and every other layer keeps
``F.linear``, whose gradient torch computes as ``g^T x`` already. The forward pass and the
input gradient are ``F.linear``'s; only the summation order of the weight gradient differs
(float rounding). Under torch.compile the function is traced into the graph (no break).
The gain is mostly the compiled step's: eager MLP-T already took its weight gradient per
batch row as ``x^T g`` (torch's matmul runs a transposed-view input as a batched product),
while inductor lowered it to a copy and one ``g^T x``. Side by side on sudoku6-cpu (one
thread, CPU time per training step): compiled 0.377 -> 0.350 s, eager 0.551 -> 0.548 s.

>>> import torch
>>> x, w = torch.randn(5, 2, requires_grad=True), torch.randn(3, 2, requires_grad=True)
>>> wide_linear(x, w).sum().backward()
>>> torch.allclose(w.grad, torch.ones(5, 3).T @ x), torch.allclose(x.grad, torch.ones(5, 3) @ w)
(True, True)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


class _WideLinear(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias):
        x2d = x.reshape(-1, x.shape[-1])  # a copy when x is a transposed view (MLP-T)
        out = F.linear(x2d, weight, bias)  # under autocast: in its dtype (e.g. bf16)
        # backward runs outside autocast, so it casts the operands to the dtype the forward
        # computed in itself (as F.linear's own backward does through autocast's casts) and
        # hands each gradient back in its input's dtype
        ctx.compute_dtype = out.dtype
        ctx.dtypes = (x.dtype, weight.dtype, None if bias is None else bias.dtype)
        ctx.save_for_backward(x2d, weight)
        return out.view(*x.shape[:-1], weight.shape[0])

    @staticmethod
    def backward(ctx, grad):
        x2d, weight = ctx.saved_tensors
        dt = ctx.compute_dtype
        x_dtype, w_dtype, b_dtype = ctx.dtypes
        g2d = grad.reshape(-1, grad.shape[-1]).to(dt)
        grad_x = grad_w = grad_b = None
        if ctx.needs_input_grad[0]:
            grad_x = (g2d @ weight.to(dt)).to(x_dtype).view(*grad.shape[:-1], weight.shape[1])
        if ctx.needs_input_grad[1]:
            # the (in, out) product: fewer rows than (out, in)
            grad_w = (x2d.to(dt).T @ g2d).T.to(w_dtype)
        if b_dtype is not None and ctx.needs_input_grad[2]:
            grad_b = g2d.sum(0).to(b_dtype)
        return grad_x, grad_w, grad_b


def wide_linear(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None
) -> torch.Tensor:
    """``F.linear(x, weight, bias)`` whose weight gradient is ``(x^T g)^T`` (module doc).

    Meant for ``weight.shape[0] > weight.shape[1]``; the result is the same for any shape.
    """
    return _WideLinear.apply(x, weight, bias)


__all__ = ["wide_linear"]
