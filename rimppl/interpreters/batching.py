"""Batched inputs: a run takes a batch of B problems (dim 0 of every tensor input) and gives
each problem R rows (particles, chains) by repeating the inputs problem-major, row b*R + r.
Tensors are found inside pytrees and dataclass instances alike
(:mod:`rimppl.interpreters.containers`).

>>> import torch
>>> x = torch.tensor([[1.0], [2.0]])
>>> batch_size((x,), {}, "SMC")
(2, device(type='cpu'))
>>> rows = expand_inputs(x, 3)
>>> rows.flatten().tolist()
[1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
>>> unflatten(rows, 2, 3).shape
torch.Size([2, 3, 1])
"""

from __future__ import annotations

from typing import Any

import torch

from rimppl.errors import SiteShapeError
from rimppl.interpreters.containers import map_tensors, tensors


def batch_size(args: tuple, kwargs: dict, who: str) -> tuple[int, torch.device]:
    """The batch size B (dim 0 shared by every tensor input) and the inputs' device."""
    leaves = tensors((args, kwargs))
    batched = [t for t in leaves if t.dim() > 0]
    if not batched:
        raise SiteShapeError(
            f"{who} needs at least one tensor input with a batch dimension (dim 0 = problems)"
        )
    sizes = {t.shape[0] for t in batched}
    if len(sizes) != 1:
        shapes = [tuple(t.shape) for t in batched]
        raise SiteShapeError(
            f"{who} expands every tensor input along dim 0 (the batch of problems), but the "
            f"inputs disagree on it: shapes {shapes}; give every input the same leading size"
        )
    return sizes.pop(), batched[0].device


def weight_dtype(args: Any) -> torch.dtype:
    """The dtype of log-weights: the floating inputs' promoted dtype, else the default; at
    least float32 (half-precision weights would round log Z by about 1e-3 at every step).

    >>> weight_dtype((torch.zeros(2, dtype=torch.float64),)), weight_dtype(torch.zeros(1).half())
    (torch.float64, torch.float32)
    """
    dtype = None
    for t in tensors(args):
        if t.is_floating_point():
            dtype = t.dtype if dtype is None else torch.promote_types(dtype, t.dtype)
    if dtype is None:
        return torch.get_default_dtype()
    return dtype if torch.finfo(dtype).bits >= 32 else torch.promote_types(dtype, torch.float32)


def expand_inputs(args: Any, copies: int) -> Any:
    """Repeat every batched tensor ``copies`` times along dim 0, problem-major (b*copies + k).

    The result is always the run's own copy, 0-dim tensors (shared by every row) too. The
    reshape alone would be a view of the caller's tensor at K = 1 and, with one problem, a
    stride-0 view: a program that updates one particle's input row in place (``x[0].add_(1)``)
    would then change the caller's tensor and every particle at once, where with two problems
    only that particle changes; a 0-dim input updated in place (a step counter) would change
    the caller's, and a second run from it would start elsewhere.
    """

    def rep(t: Any) -> Any:
        if t.dim() > 0:
            b, rest = t.shape[0], t.shape[1:]
            out = t.unsqueeze(1).expand(b, copies, *rest).reshape(b * copies, *rest)
            return out if out.data_ptr() != t.data_ptr() or out.numel() == 0 else out.clone()
        return t.clone()

    return map_tensors(rep, args)


def unflatten(value: Any, batch: int, copies: int) -> Any:
    """Reshape every tensor with leading size batch*copies to (batch, copies, ...)."""

    def split(t: Any) -> Any:
        if t.dim() > 0 and t.shape[0] == batch * copies:
            return t.reshape(batch, copies, *t.shape[1:])
        return t

    return map_tensors(split, value)


class InPlaceInputs:
    """The run's (N, ...) input tensors, watched. Inputs are the same across a problem's rows
    (particles, chains), so resampling skips them, unless the program updated one in place
    (its version counter moved): from then on it holds per-row values and is re-indexed with
    the rows, in place (it is the run's copy, not the caller's)."""

    def __init__(self) -> None:
        self.watched: list[tuple[torch.Tensor, int]] = []
        self.mutated: list[torch.Tensor] = []

    def watch(self, t: torch.Tensor) -> None:
        if all(t is not w for w, _ in self.watched):  # a tensor given twice moves once
            self.watched.append((t, t._version))

    def __bool__(self) -> bool:
        return bool(self.watched or self.mutated)

    def reindex(self, rows: torch.Tensor) -> None:
        """Re-index the inputs changed so far by the flat ancestor ``rows`` (N,)."""
        still = []
        for t, version in self.watched:
            if t._version != version:
                self.mutated.append(t)
            else:
                still.append((t, version))
        self.watched = still
        for t in self.mutated:
            t.copy_(t.index_select(0, rows.to(t.device)))
