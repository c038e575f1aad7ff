"""Held-out evaluation per supervision step: exact match and cell accuracies after 1..N_sup.

Every puzzle runs all ``sup_steps`` supervision steps from (y0, z0) (no halting, as in TRM's
evaluation); after each step the prediction is the argmax of the logits. Three numbers per
step: ``exact`` (the whole grid right), ``cell`` (all cells, clues included: the reference's
token accuracy) and ``blank`` (only the cells blank in the puzzle: what the model had to
find). ``sup_steps``, ``cycles``, ``steps`` and ``interpreter`` may exceed or differ from
training's (test-time compute).

Under data parallelism each rank scores every world_size-th puzzle and the counts are summed.

>>> import torch
>>> from rimppl.models.trm import TRMConfig
>>> from rimppl.training.reasoner import Reasoner
>>> r = Reasoner("trm", TRMConfig(vocab_size=6, seq_len=16, dim=16, layers=1, puzzle_emb_len=1))
>>> x, y = torch.randint(1, 6, (5, 16)), torch.randint(2, 6, (5, 16))
>>> res = evaluate(r, x, y, sup_steps=3, batch_size=2, cycles=1, steps=1)
>>> len(res["exact"]), res["n"]
(3, 5)
"""

from __future__ import annotations

import contextlib
from typing import Any

import torch

from rimppl.tasks.sudoku.tokens import BLANK


@torch.no_grad()
def evaluate(
    model,
    inputs: torch.Tensor,  # (N, C) puzzle tokens
    labels: torch.Tensor,  # (N, C) solution tokens
    *,
    sup_steps: int,
    batch_size: int = 256,
    cycles: int | None = None,
    steps: int | None = None,
    interpreter: Any = None,
    ctx=None,
    autocast=contextlib.nullcontext,
) -> dict:
    """Accuracies per supervision step (lists of length ``sup_steps``) and ``n`` puzzles."""
    device = next(model.parameters()).device
    rank, world = (0, 1) if ctx is None else (ctx.rank, ctx.world_size)
    mine = torch.arange(rank, len(inputs), world)
    was_training = model.training
    model.eval()
    # counts[s] = (exact grids, right cells, right blank cells) after s + 1 steps
    counts = torch.zeros(sup_steps, 3, dtype=torch.float64)
    totals = torch.zeros(3, dtype=torch.float64)  # grids, cells, blank cells
    for start in range(0, len(mine), batch_size):
        idx = mine[start : start + batch_size]
        x, target = inputs[idx].to(device), labels[idx].to(device)  # (b, C)
        b = len(idx)
        puzzle_ids = torch.zeros(b, dtype=torch.long, device=device)
        y, z = model.initial_carry(b)
        blank = x == BLANK  # (b, C)
        totals += torch.tensor([b, target.numel(), blank.sum().item()], dtype=torch.float64)
        for s in range(sup_steps):
            with autocast():
                out = model(x, puzzle_ids, y, z, cycles=cycles, steps=steps,
                            interpreter=interpreter)  # fmt: skip
            y, z = out.y, out.z
            right = out.logits.argmax(-1) == target  # (b, C)
            counts[s, 0] += right.all(-1).sum().item()
            counts[s, 1] += right.sum().item()
            counts[s, 2] += (right & blank).sum().item()
    model.train(was_training)
    if world > 1:
        from rimppl.training.distributed import all_reduce_mean

        counts, totals = (all_reduce_mean(t, ctx) * world for t in (counts, totals))
    acc = counts / totals.clamp(min=1)  # (S, 3)
    return {
        "exact": acc[:, 0].tolist(),
        "cell": acc[:, 1].tolist(),
        "blank": acc[:, 2].tolist(),
        "n": int(round(totals[0].item())),
    }
