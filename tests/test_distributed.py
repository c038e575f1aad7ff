"""Data parallelism: 2 CPU ranks under torchrun match one process on the whole batch.

Run as a script (``torchrun --nproc_per_node 2 tests/test_distributed.py OUT``) this file is
the worker: it trains with a sharded batch and writes each rank's results to OUT.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from rimppl.checkpoint import load_checkpoint, save_checkpoint
from rimppl.training import distributed
from rimppl.training.distributed import (
    DistContext,
    all_reduce_gradients,
    all_reduce_mean,
    barrier,
    cleanup,
    init_distributed,
    local_slice,
)
from rimppl.training.optim import AdamATan2

GLOBAL_BATCH, STEPS = 8, 5
_TORCHRUN_VARS = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


def make_problem():
    """The same MLP and global batch on every rank."""
    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(6, 16), torch.nn.Tanh(), torch.nn.Linear(16, 3))
    x, y = torch.randn(GLOBAL_BATCH, 6, generator=gen), torch.randn(GLOBAL_BATCH, 3, generator=gen)
    return net, x, y


OPTIMIZERS = {
    "AdamATan2": lambda ps: AdamATan2(ps, lr=1e-2, weight_decay=0.1),
    # AdamATan2 is invariant to the gradient's scale, so it cannot tell a mean from a sum;
    # plain SGD pins the convention down.
    "SGD": lambda ps: torch.optim.SGD(ps, lr=0.1),
}


def train(ctx: DistContext, optimizer: str) -> torch.nn.Module:
    net, x, y = make_problem()
    opt = OPTIMIZERS[optimizer](net.parameters())
    rows = local_slice(GLOBAL_BATCH, ctx)
    for _ in range(STEPS):
        opt.zero_grad()
        # the convention: the MEAN over this rank's rows; all_reduce_gradients averages
        torch.nn.functional.mse_loss(net(x[rows]), y[rows]).backward()
        all_reduce_gradients(net.parameters(), ctx)
        opt.step()
    return net


def worker(out: str) -> None:
    ctx = init_distributed("cpu")
    models = {name: train(ctx, name).state_dict() for name in OPTIMIZERS}
    # a parameter used by rank 1 only, and a bf16 one (its own flat buffer)
    unused = torch.nn.Parameter(torch.zeros(3))
    half = torch.nn.Parameter(torch.zeros(2, dtype=torch.bfloat16))
    if ctx.rank == 1:
        unused.sum().backward()
    half.grad = torch.full((2,), float(ctx.rank + 1), dtype=torch.bfloat16)
    never = torch.nn.Parameter(torch.zeros(1))
    # sparse gradients (puzzle embeddings for SignSGD): rank 0 uses rows 0, 2; rank 1 rows 2, 3
    emb, emb_rank1 = torch.nn.Embedding(5, 2, sparse=True), torch.nn.Embedding(5, 2, sparse=True)
    emb(torch.tensor([[0, 2], [2, 3]][ctx.rank])).sum().backward()
    if ctx.rank == 1:
        emb_rank1(torch.tensor([1])).sum().backward()
    all_reduce_gradients([unused, emb.weight, never, half, emb_rank1.weight], ctx)
    result = {
        "ctx": [ctx.rank, ctx.world_size, ctx.local_rank, str(ctx.device), ctx.backend],
        "models": models,
        "unused_grad": unused.grad,
        "never_grad": never.grad,
        "half_grad": half.grad,
        "sparse_grads": [
            (g.indices(), g.values()) for g in (emb.weight.grad, emb_rank1.weight.grad)
        ],
        "mean": all_reduce_mean(torch.tensor([float(ctx.rank), 10.0]), ctx),
    }
    save_checkpoint(os.path.join(out, f"rank{ctx.rank}.safetensors"), result)
    barrier(ctx)
    cleanup(ctx)


@pytest.fixture
def no_torchrun_env(monkeypatch):
    for name in _TORCHRUN_VARS:
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def test_two_cpu_ranks_match_one_process_on_the_global_batch(tmp_path, no_torchrun_env):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]
    done = subprocess.run(
        [*cmd, __file__, str(tmp_path)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr[-3000:]
    ranks = [load_checkpoint(tmp_path / f"rank{r}.safetensors")[0] for r in (0, 1)]
    assert ranks[0]["ctx"] == [0, 2, 0, "cpu", "gloo"]
    assert ranks[1]["ctx"] == [1, 2, 1, "cpu", "gloo"]

    for optimizer in OPTIMIZERS:
        single = train(init_distributed("cpu"), optimizer).state_dict()
        models = [r["models"][optimizer] for r in ranks]
        for name, expected in single.items():
            torch.testing.assert_close(models[0][name], expected, rtol=0, atol=1e-6)
            assert torch.equal(models[0][name], models[1][name])  # the ranks stay in sync
    for r in ranks:
        assert torch.equal(r["unused_grad"], torch.full((3,), 0.5))  # zeros on rank 0, then mean
        assert r["never_grad"] is None
        assert torch.equal(r["half_grad"], torch.full((2,), 1.5, dtype=torch.bfloat16))
        assert torch.equal(r["mean"], torch.tensor([0.5, 10.0]))
        (rows, values), (rows1, values1) = r["sparse_grads"]
        assert rows.tolist() == [[0, 2, 3]] and rows1.tolist() == [[1]]  # rows any rank used
        assert torch.equal(values, torch.tensor([[0.5, 0.5], [1.0, 1.0], [0.5, 0.5]]))
        assert torch.equal(values1, torch.tensor([[0.5, 0.5]]))


def test_single_process_is_world_of_one_without_process_group(no_torchrun_env):
    ctx = init_distributed()
    assert (ctx.rank, ctx.world_size, ctx.local_rank, ctx.backend) == (0, 1, 0, None)
    assert ctx.is_main and ctx.device.type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert not torch.distributed.is_initialized()
    p = torch.nn.Parameter(torch.ones(3))
    p.grad = torch.tensor([1.0, 2.0, 3.0])
    grad = p.grad
    all_reduce_gradients([p], ctx)
    assert p.grad is grad and torch.equal(grad, torch.tensor([1.0, 2.0, 3.0]))
    t = torch.tensor([4.0])
    m = all_reduce_mean(t, ctx)
    assert torch.equal(m, t) and m is not t
    assert local_slice(12, ctx) == slice(0, 12)
    barrier(ctx)
    cleanup(ctx)
    cleanup(ctx)  # idempotent


def test_torchrun_env_with_one_rank_needs_no_master(no_torchrun_env):
    no_torchrun_env.setenv("WORLD_SIZE", "1")
    no_torchrun_env.setenv("RANK", "0")
    ctx = init_distributed("cpu")
    assert ctx.world_size == 1 and ctx.backend is None


def test_local_slice_shards_contiguously():
    cpu = torch.device("cpu")
    shards = [local_slice(12, DistContext(r, 3, r, cpu, "gloo")) for r in range(3)]
    assert shards == [slice(0, 4), slice(4, 8), slice(8, 12)]
    with pytest.raises(ValueError, match="global batch size 10 is not divisible by world size 3"):
        local_slice(10, DistContext(0, 3, 0, cpu, "gloo"))


@pytest.mark.parametrize(
    "env, match",
    [
        ({"WORLD_SIZE": "2"}, "RANK, LOCAL_RANK, MASTER_ADDR, MASTER_PORT not set"),
        ({"WORLD_SIZE": "2", "RANK": "0", "LOCAL_RANK": "0"}, "MASTER_ADDR, MASTER_PORT"),
        ({"WORLD_SIZE": "two"}, "WORLD_SIZE='two' is not an integer"),
        ({"WORLD_SIZE": "0"}, "WORLD_SIZE=0"),
        ({"WORLD_SIZE": "1", "RANK": "1"}, r"RANK=1 is outside 0..WORLD_SIZE-1 = 0..0"),
    ],
)
def test_inconsistent_environment_is_named(no_torchrun_env, env, match):
    for name, value in env.items():
        no_torchrun_env.setenv(name, value)
    with pytest.raises(ValueError, match=match):
        init_distributed("cpu")


def test_cuda_without_gpus_and_nccl_on_cpu_are_refused(no_torchrun_env):
    no_torchrun_env.setattr(distributed.torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match="torch.cuda.is_available\\(\\) is False"):
        init_distributed("cuda")
    assert init_distributed().device == torch.device("cpu")  # None picks what there is
    with pytest.raises(ValueError, match="'nccl' needs CUDA tensors"):
        init_distributed("cpu", backend="nccl")
    with pytest.raises(ValueError, match="unknown backend 'mpi2'"):
        init_distributed("cpu", backend="mpi2")
    with pytest.raises(ValueError, match="unknown device 'gpu'"):
        init_distributed("gpu")


if __name__ == "__main__":
    worker(sys.argv[1])
