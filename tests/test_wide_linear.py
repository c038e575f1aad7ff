"""wide_linear: F.linear's numbers, its weight gradient as the (in, out) product, no graph break."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch.utils._python_dispatch import TorchDispatchMode

from rimppl.models.layers import CastedLinear, SwiGLU
from rimppl.models.wide_linear import wide_linear


class _MatmulShapes(TorchDispatchMode):
    """Records the (rows, inner, cols) of every mm/addmm that runs."""

    def __init__(self):
        super().__init__()
        self.shapes = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func.overloadpacket in (torch.ops.aten.mm, torch.ops.aten.addmm):
            a, b = args[-2], args[-1]
            self.shapes.append((a.shape[0], a.shape[1], b.shape[1]))
        return func(*args, **(kwargs or {}))


def _inputs(shape, transposed):
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(shape, generator=gen, dtype=torch.float64)
    if transposed:  # MLP-T feeds the (B, D, L) view of a (B, L, D) tensor
        x = x.mT.contiguous().mT
    w = torch.randn(7, shape[-1], generator=gen, dtype=torch.float64)
    b = torch.randn(7, generator=gen, dtype=torch.float64)
    return x.requires_grad_(), w.requires_grad_(), b.requires_grad_()


@pytest.mark.parametrize("shape,transposed", [((6, 3), False), ((2, 5, 3), False),
                                              ((2, 5, 3), True)])  # fmt: skip
@pytest.mark.parametrize("with_bias", [False, True])
def test_values_and_gradients_are_f_linear_s(shape, transposed, with_bias):
    x, w, b = _inputs(shape, transposed)
    bias = b if with_bias else None
    g = torch.randn(*shape[:-1], 7, dtype=torch.float64)
    ours = wide_linear(x, w, bias)
    grads = torch.autograd.grad(ours, (x, w, b) if with_bias else (x, w), g)
    ref = F.linear(x, w, bias)
    expected = torch.autograd.grad(ref, (x, w, b) if with_bias else (x, w), g)
    torch.testing.assert_close(ours, ref)
    for a, e in zip(grads, expected, strict=True):
        torch.testing.assert_close(a, e)
    assert torch.autograd.gradcheck(wide_linear, (x, w, bias))


def test_the_weight_gradient_is_the_product_with_fewer_rows():
    x = torch.randn(40, 3, requires_grad=True)  # M = 40 rows, in 3 -> out 9
    layer = CastedLinear(3, 9)
    out = layer(x)
    with _MatmulShapes() as mode:
        out.sum().backward()
    assert (3, 40, 9) in mode.shapes  # x^T g: (in, M) @ (M, out)
    assert (9, 40, 3) not in mode.shapes  # not g^T x
    narrow = CastedLinear(9, 3)  # out < in: F.linear's own g^T x is the faster one
    out = narrow(torch.randn(40, 9))
    with _MatmulShapes() as mode:
        out.sum().backward()
    assert (3, 40, 9) in mode.shapes


def test_no_grad_calls_are_plain_f_linear_and_compile_without_a_break():
    torch.manual_seed(0)
    mlp = SwiGLU(6, expansion=2)
    h = torch.randn(2, 5, 6)
    with torch.no_grad(), _MatmulShapes() as mode:
        plain = mlp(h)
    assert len(mode.shapes) == 2
    compiled = torch.compile(mlp, backend="aot_eager", fullgraph=True)
    x = h.clone().requires_grad_()
    compiled(x).square().sum().backward()
    y = h.clone().requires_grad_()
    mlp(y).square().sum().backward()
    torch.testing.assert_close(x.grad, y.grad)
    torch.testing.assert_close(compiled(h), plain)


@pytest.mark.parametrize("with_bias", [False, True])
def test_under_bf16_autocast_it_gives_f_linears_numbers_and_gradient_dtypes(with_bias):
    # training with bf16=auto on a CPU with bf16 units runs the layers under autocast; the
    # backward then ran outside it and multiplied a bf16 gradient by the fp32 weight (crash)
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(4, 5, 3, generator=gen).requires_grad_()
    w = torch.randn(7, 3, generator=gen).requires_grad_()
    b = torch.randn(7, generator=gen).requires_grad_() if with_bias else None
    g = torch.randn(4, 5, 7, generator=gen)
    results = []
    for fn in (F.linear, wide_linear):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            y = fn(x, w, b)
        leaves = [x, w] + ([b] if with_bias else [])
        grads = torch.autograd.grad(y, leaves, g.to(y.dtype))
        results.append((y, grads))
    (y_ref, g_ref), (y, grads) = results
    assert y.dtype == y_ref.dtype == torch.bfloat16
    torch.testing.assert_close(y, y_ref)
    for ours, ref, leaf in zip(grads, g_ref, [x, w, b], strict=False):
        assert ours.dtype == ref.dtype == leaf.dtype == torch.float32
        # only the weight gradient's summation order differs, in bf16 arithmetic
        torch.testing.assert_close(ours, ref, rtol=2e-2, atol=2e-2)
