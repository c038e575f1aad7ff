"""f's no-grad calls in row chunks: the whole call's numbers, whole with gradients, the chunk
size from the widest intermediate, and compiled chunks that compile once per shape."""

from __future__ import annotations

import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from rimppl.models.trm import CHUNK_ELEMENTS, ReasoningNet, TRMConfig
from rimppl.training.compiling import compile_reasoner
from rimppl.training.reasoner import Reasoner

MLP_T = TRMConfig(vocab_size=5, seq_len=6, dim=8, layers=2, puzzle_emb_len=1)
ATTENTION = TRMConfig(vocab_size=5, seq_len=6, dim=8, heads=2, layers=1, puzzle_emb_len=1,
                      mixer="attention", pos_encoding="rope")  # fmt: skip


class _Widest(TorchDispatchMode):
    """The largest number of elements any op of a call produces."""

    def __init__(self):
        super().__init__()
        self.widest = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        for t in out if isinstance(out, tuple | list) else (out,):
            if isinstance(t, torch.Tensor):
                self.widest = max(self.widest, t.numel())
        return out


def _calls(net):
    counted = []
    net.register_forward_hook(lambda m, args, out: counted.append(args[0].shape[0]))
    return counted


@pytest.mark.parametrize("config", [MLP_T, ATTENTION], ids=["mlp_t", "attention"])
def test_a_no_grad_call_in_chunks_gives_the_whole_call_s_numbers(config):
    torch.manual_seed(0)
    net = ReasoningNet(config)
    h, inj = torch.randn(2, 8, config.total_len, config.dim).unbind(0)
    with torch.no_grad():
        whole = net(h, inj)
        net.chunk_rows = 3
        calls = _calls(net)
        chunked = net(h, inj)
    assert calls == [3, 3, 2]
    torch.testing.assert_close(chunked, whole)
    net.chunk_rows, calls[:] = 5, []
    with torch.no_grad():
        torch.testing.assert_close(net(h, inj), whole)
    assert calls == [4, 4]  # equal chunks, not 5 and 3
    calls.clear()
    net(h.requires_grad_(), inj).sum().backward()  # with gradients: one whole call
    assert calls == [8] and h.grad is not None


@pytest.mark.parametrize("config", [MLP_T, ATTENTION], ids=["mlp_t", "attention"])
def test_the_chunk_holds_chunk_elements_in_its_widest_intermediate(config):
    # the oracle: the largest tensor a call actually produces, per row (at 64 rows, so that
    # a kernel's fixed-size scratch buffer, e.g. the CPU attention's, does not count)
    net = ReasoningNet(config)
    h = torch.randn(64, config.total_len, config.dim)
    with torch.no_grad(), _Widest() as mode:
        net(h, h)
    assert net.chunk_rows == CHUNK_ELEMENTS // (mode.widest // 64)


def test_compiled_chunks_compile_once_per_shape_and_agree_with_eager():
    torch.manual_seed(0)
    eager = Reasoner("trm", MLP_T, cycles=1, steps=1)
    torch.manual_seed(0)
    compiled = Reasoner("trm", MLP_T, cycles=1, steps=1)
    count = compile_reasoner(compiled, backend="aot_eager", fullgraph=True)
    for m in (eager, compiled):
        m.trm.net.chunk_rows = 3
    h, inj = torch.randn(2, 8, MLP_T.total_len, MLP_T.dim).unbind(0)
    with torch.no_grad():
        first = compiled.trm.net(h, inj)
        graphs = count.graphs
        again = compiled.trm.net(h, inj)
        expected = eager.trm.net(h, inj)
    assert graphs == 2 == count.graphs  # chunks of 3 rows and the last one of 2, once each
    torch.testing.assert_close(first, expected)
    torch.testing.assert_close(again, expected)


def test_off_the_cpu_a_no_grad_call_runs_whole():
    net = ReasoningNet(MLP_T).to("meta")  # shapes only: stands in for a GPU here
    net.chunk_rows = 3
    calls = _calls(net)
    h = torch.empty(8, MLP_T.total_len, MLP_T.dim, device="meta")
    with torch.no_grad():
        assert net(h, h).shape == h.shape
    assert calls == [8]
