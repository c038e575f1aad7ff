"""Data-parallel training on any device: torchrun environment in, one ``DistContext`` out.

The reference trainers hard-code ``cuda`` and NCCL; here the device decides the backend (gloo
on CPU, NCCL on CUDA) and a single process needs no process group at all, so the same script
runs on a laptop, under ``torchrun --nproc_per_node 2`` on CPUs, or on a GPU node.

Loss and gradient convention (data parallel, equal shards):

* the global batch of B rows is cut into ``world_size`` contiguous shards of B / world_size
  rows with :func:`local_slice`;
* each rank's loss is the MEAN over its local rows (for TRM: the mean over local rows of the
  per-sequence mean token loss), i.e. ``loss_sum_local / (B / world_size)``;
* :func:`all_reduce_gradients` then AVERAGES the gradients over ranks (sum, then divide by
  ``world_size``).

Since the shards have equal size, the mean of the local means is the global mean, so every
rank ends with the gradient a single process would get from the mean loss over all B rows
(the reference's "sum over the rows / global batch, then all-reduce SUM" gives the same
numbers). Do not divide by ``world_size`` yourself.

>>> import torch
>>> ctx = init_distributed("cpu")          # no torchrun environment: one process
>>> ctx.world_size, ctx.is_main, ctx.backend
(1, True, None)
>>> net = torch.nn.Linear(3, 1)
>>> x = torch.randn(8, 3)[local_slice(8, ctx)]
>>> net(x).pow(2).mean().backward()        # mean over this rank's rows
>>> all_reduce_gradients(net.parameters(), ctx)
>>> cleanup(ctx)
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass

import torch
import torch.distributed as dist

__all__ = [
    "DistContext",
    "init_distributed",
    "all_reduce_gradients",
    "all_reduce_mean",
    "local_slice",
    "barrier",
    "cleanup",
]

_BACKENDS = ("gloo", "nccl")


@dataclass
class DistContext:
    """Where this process sits: its rank among ``world_size``, its device and backend.

    ``backend`` is None when there is no process group (a single process).

    >>> ctx = DistContext(rank=1, world_size=2, local_rank=1, device=torch.device("cpu"),
    ...                   backend="gloo")
    >>> ctx.is_main
    False
    """

    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    backend: str | None

    @property
    def is_main(self) -> bool:
        """True on rank 0, the rank that logs and writes checkpoints."""
        return self.rank == 0


# --- reading the environment -----------------------------------------------------------------


def _env_int(name: str, default: int | None = None) -> int | None:
    value = os.environ.get(name)
    if value is None or value == "":
        return default
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"environment variable {name}={value!r} is not an integer") from None


def _read_env() -> tuple[int, int, int]:
    """(rank, world_size, local_rank) from the torchrun variables, checked for consistency."""
    world_size = _env_int("WORLD_SIZE", 1)
    if world_size < 1:
        raise ValueError(f"WORLD_SIZE={world_size}: it must be >= 1")
    rank = _env_int("RANK")
    local_rank = _env_int("LOCAL_RANK")
    if world_size > 1:
        missing = [
            n for n in ("RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT") if not os.environ.get(n)
        ]
        if missing:
            raise ValueError(
                f"WORLD_SIZE={world_size} but {', '.join(missing)} not set: launch with "
                "`torchrun --nproc_per_node N script.py` (it sets them), or unset WORLD_SIZE "
                "for a single process"
            )
    rank = 0 if rank is None else rank
    local_rank = rank if local_rank is None else local_rank
    if not 0 <= rank < world_size:
        raise ValueError(f"RANK={rank} is outside 0..WORLD_SIZE-1 = 0..{world_size - 1}")
    if local_rank < 0:
        raise ValueError(f"LOCAL_RANK={local_rank}: it must be >= 0")
    return rank, world_size, local_rank


# --- device and backend ----------------------------------------------------------------------


def _resolve_device(device: str | torch.device | None, local_rank: int) -> torch.device:
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise ValueError(f"unknown device {device!r}: use 'cpu', 'cuda' or 'cuda:N' ({e})") from e
    if dev.type != "cuda":
        return dev
    if not torch.cuda.is_available():
        raise ValueError(
            f"device {device!r} requested but torch.cuda.is_available() is False: "
            "pass device='cpu' (or None to pick automatically)"
        )
    # One GPU per process: rank-local index unless the caller named one.
    index = local_rank if dev.index is None else dev.index
    count = torch.cuda.device_count()
    if index >= count:
        raise ValueError(
            f"cuda:{index} requested (LOCAL_RANK={local_rank}) but only {count} GPU(s) visible: "
            "start at most one process per GPU"
        )
    return torch.device("cuda", index)


def _resolve_backend(backend: str | None, device: torch.device) -> str:
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"no collective backend for device {device} here: use cpu or cuda")
    if backend is None:
        return "nccl" if device.type == "cuda" else "gloo"
    if backend not in _BACKENDS:
        raise ValueError(f"unknown backend {backend!r}: use one of {_BACKENDS} or None")
    if backend == "nccl" and device.type != "cuda":
        raise ValueError(
            f"backend 'nccl' needs CUDA tensors but the device is {device}: use backend='gloo' "
            "(or None) on CPU"
        )
    if backend == "nccl" and not dist.is_nccl_available():
        raise ValueError("backend 'nccl' requested but this torch build has no NCCL: use 'gloo'")
    return backend


def init_distributed(device: str | None = None, *, backend: str | None = None) -> DistContext:
    """Read the torchrun environment and join the process group if there is more than one rank.

    ``device=None`` picks CUDA when available, else CPU; with several ranks a bare ``"cuda"``
    means ``cuda:LOCAL_RANK``. ``backend=None`` picks gloo on CPU and NCCL on CUDA. A process
    group initialised earlier (by the caller) is reused. Inconsistent settings fail with a
    ``ValueError`` that names them.

    >>> ctx = init_distributed("cpu")
    >>> (ctx.rank, ctx.world_size, ctx.local_rank, ctx.device)
    (0, 1, 0, device(type='cpu'))
    """
    rank, world_size, local_rank = _read_env()
    dev = _resolve_device(device, local_rank)
    if world_size == 1 and not (dist.is_available() and dist.is_initialized()):
        if backend is not None:
            _resolve_backend(backend, dev)  # still refuse nonsense such as nccl on cpu
        if dev.type == "cuda":
            torch.cuda.set_device(dev)
        return DistContext(rank, 1, local_rank, dev, None)
    if not dist.is_available():
        raise RuntimeError("torch.distributed is not available in this torch build")
    chosen = _resolve_backend(backend, dev)
    if dev.type == "cuda":
        torch.cuda.set_device(dev)  # before NCCL, so its communicator binds this GPU
    if not dist.is_initialized():
        dist.init_process_group(chosen, init_method="env://", rank=rank, world_size=world_size)
    else:
        chosen = dist.get_backend()
        rank, world_size = dist.get_rank(), dist.get_world_size()
    return DistContext(rank, world_size, local_rank, dev, chosen)


# --- collectives -----------------------------------------------------------------------------


def _agreed_grads(params: list[torch.Tensor], ctx: DistContext) -> list[torch.Tensor]:
    """The parameters that have a gradient on ANY rank; zeros where a rank has none.

    A parameter unused on one rank's shard contributes a zero gradient to the global mean, and
    every rank must pack the same tensors into the flat buffers or the sums mix parameters.
    """
    # per parameter: how many ranks hold a dense, and how many a sparse gradient
    kinds = [(0, 0) if p.grad is None else (0, 1) if p.grad.is_sparse else (1, 0) for p in params]
    counts = torch.tensor(kinds, dtype=torch.int64, device=ctx.device).reshape(-1, 2)
    dist.all_reduce(counts)
    chosen = []
    for i, (p, (dense, sparse)) in enumerate(zip(params, counts.tolist(), strict=True)):
        if dense and sparse:  # every rank sees the same counts, so every rank raises
            raise ValueError(f"parameter {i} has a dense gradient on some ranks, sparse on others")
        if p.grad is None and dense:
            p.grad = torch.zeros_like(p)
        elif p.grad is None and sparse:
            p.grad = torch.sparse_coo_tensor(
                torch.zeros(1, 0, dtype=torch.int64, device=p.device),
                torch.zeros(0, *p.shape[1:], dtype=p.dtype, device=p.device),
                p.shape,
            )
        if dense or sparse:
            chosen.append(p)
    return chosen


def _all_gather_rows(t: torch.Tensor, ctx: DistContext) -> torch.Tensor:
    """Concatenate every rank's ``t`` along dim 0 (the ranks may hold different lengths)."""
    n = torch.tensor([t.shape[0]], device=t.device)
    sizes = [torch.zeros_like(n) for _ in range(ctx.world_size)]
    dist.all_gather(sizes, n)
    sizes = [int(k) for k in sizes]
    padded = torch.zeros((max(sizes), *t.shape[1:]), dtype=t.dtype, device=t.device)
    padded[: t.shape[0]] = t
    parts = [torch.empty_like(padded) for _ in range(ctx.world_size)]
    dist.all_gather(parts, padded)
    return torch.cat([part[:k] for part, k in zip(parts, sizes, strict=True)])


def _mean_sparse(p: torch.Tensor, ctx: DistContext) -> None:
    # Gather only the rows each rank touched (a puzzle embedding can be huge and is touched
    # sparsely): the union of rows, duplicates summed by coalesce, then / world size.
    g = p.grad.coalesce()
    indices = _all_gather_rows(g.indices().t().contiguous(), ctx).t()
    values = _all_gather_rows(g.values(), ctx)
    p.grad = torch.sparse_coo_tensor(indices, values / ctx.world_size, g.shape).coalesce()


def all_reduce_gradients(parameters: Iterable[torch.Tensor], ctx: DistContext) -> None:
    """Replace every ``p.grad`` by its mean over ranks, in place (see the module's convention).

    Parameters without a gradient on every rank are skipped; one with a gradient on some ranks
    only gets zeros on the others first (its unused-shard contribution). Dense gradients travel
    as one flat buffer per (device, dtype): one collective each instead of one per tensor.
    Sparse gradients (a puzzle embedding for SignSGD) are gathered row-wise and stay sparse,
    holding the rows any rank touched. A no-op for a single process.

    >>> ctx = init_distributed("cpu")
    >>> p = torch.nn.Parameter(torch.ones(2)); p.grad = torch.tensor([1.0, 3.0])
    >>> all_reduce_gradients([p], ctx); p.grad          # one rank: the mean is itself
    tensor([1., 3.])
    """
    if ctx.world_size == 1:
        return
    groups: dict[tuple[torch.device, torch.dtype], list[torch.Tensor]] = {}
    for p in _agreed_grads(list(parameters), ctx):
        if p.grad.is_sparse:
            _mean_sparse(p, ctx)
        else:
            groups.setdefault((p.grad.device, p.grad.dtype), []).append(p.grad)
    for grads in groups.values():
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat, op=dist.ReduceOp.SUM)
        flat.div_(ctx.world_size)
        offset = 0
        for g in grads:
            g.copy_(flat[offset : offset + g.numel()].view_as(g))
            offset += g.numel()


def all_reduce_mean(tensor: torch.Tensor, ctx: DistContext) -> torch.Tensor:
    """The mean of ``tensor`` over ranks, as a new tensor (the input is left alone).

    For logging metrics. Integer and bool tensors are averaged in float64.

    >>> all_reduce_mean(torch.tensor([2, 4]), init_distributed("cpu"))
    tensor([2., 4.], dtype=torch.float64)
    """
    tensor = torch.as_tensor(tensor).detach()
    dtype = tensor.dtype if tensor.is_floating_point() or tensor.is_complex() else torch.float64
    out = tensor.to(ctx.device, dtype, copy=True)  # copy: the reduction works in place
    if ctx.world_size > 1:
        dist.all_reduce(out, op=dist.ReduceOp.SUM)
        out.div_(ctx.world_size)
    return out.to(tensor.device)


def gather_rows(local: torch.Tensor, global_batch_size: int, ctx: DistContext) -> torch.Tensor:
    """The whole batch from every rank's contiguous slice (``local_slice``), on every rank.

    Exact for any dtype and world size (a sum of disjoint slices, with the others zero).

    >>> gather_rows(torch.tensor([True, False]), 2, init_distributed("cpu"))
    tensor([ True, False])
    """
    if ctx.world_size == 1:
        return local
    rows = local_slice(global_batch_size, ctx)
    wide = torch.float64 if not local.is_floating_point() else local.dtype
    full = torch.zeros((global_batch_size, *local.shape[1:]), dtype=wide, device=ctx.device)
    full[rows] = local.to(ctx.device, wide)
    dist.all_reduce(full, op=dist.ReduceOp.SUM)
    return full.to(local.device, local.dtype)


def local_slice(global_batch_size: int, ctx: DistContext) -> slice:
    """This rank's contiguous rows ``[rank * b, (rank + 1) * b)`` of the global batch.

    >>> ctx = DistContext(rank=1, world_size=4, local_rank=1, device=torch.device("cpu"),
    ...                   backend="gloo")
    >>> local_slice(768, ctx)
    slice(192, 384, None)
    """
    if global_batch_size <= 0:
        raise ValueError(f"global batch size must be positive, got {global_batch_size}")
    if global_batch_size % ctx.world_size:
        raise ValueError(
            f"global batch size {global_batch_size} is not divisible by world size "
            f"{ctx.world_size}: use a multiple of {ctx.world_size}"
        )
    b = global_batch_size // ctx.world_size
    return slice(ctx.rank * b, (ctx.rank + 1) * b)


def barrier(ctx: DistContext) -> None:
    """Wait until every rank gets here (a no-op for a single process).

    >>> barrier(init_distributed("cpu"))
    """
    if ctx.world_size > 1:
        dist.barrier()


def cleanup(ctx: DistContext) -> None:
    """Leave the process group (idempotent; a no-op for a single process).

    >>> cleanup(init_distributed("cpu"))
    """
    if ctx.backend is not None and dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()
