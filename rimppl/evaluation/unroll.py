"""Held-out evaluation per supervision step, scored by the task's own metrics.

Every row of the split runs all ``sup_steps`` supervision steps from (y0, z0) with its puzzle
identifier (no halting, as in TRM's evaluation); after each step the prediction is the argmax
of the logits and the halting logit q_halt is kept. Then the task scores the predictions of
each step (``task.score``: Sudoku's exact/cell/blank, Maze's exact/valid_optimal, ARC's vote
and pass@K). ``sup_steps``, ``cycles``, ``steps`` and ``interpreter`` may exceed or differ from
training's (test-time compute).

Under data parallelism each rank runs every world_size-th row; the predictions are gathered
so every rank scores the whole split.

>>> import torch
>>> from rimppl.tasks import TASKS
>>> from rimppl.models.trm import TRMConfig
>>> from rimppl.training.reasoner import Reasoner
>>> task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=5)
>>> meta = task.meta
>>> r = Reasoner("trm", TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16,
...                               layers=1, puzzle_emb_len=1))
>>> res = evaluate(r, task, task.test_split(), sup_steps=3, batch_size=2, cycles=1, steps=1)
>>> len(res["exact"]), res["n"], sorted(res["metrics"])
(3, 5, ['blank', 'cell', 'exact'])
"""

from __future__ import annotations

import contextlib
from typing import Any

import torch
from tqdm.auto import tqdm


@torch.no_grad()
def predict(
    model,
    split,
    *,
    sup_steps: int,
    batch_size: int = 256,
    cycles: int | None = None,
    steps: int | None = None,
    interpreter: Any = None,
    ctx=None,
    autocast=contextlib.nullcontext,
    progress: bool = False,
    with_value: bool = False,
):
    """Predicted tokens (S, N, L) and q_halt (S, N) after each of ``sup_steps`` steps;
    ``with_value``: also the value head's logits (S, N) (None for a model without one)."""
    if sup_steps < 1:
        raise ValueError(f"sup_steps must be >= 1, got {sup_steps}")
    device = next(model.parameters()).device
    rank, world = (0, 1) if ctx is None else (ctx.rank, ctx.world_size)
    n = len(split)
    mine = torch.arange(rank, n, world)
    was_training = model.training
    model.eval()
    small = model.config.vocab_size <= 256
    preds = torch.zeros(
        sup_steps, len(mine), split.inputs.shape[1], dtype=torch.uint8 if small else torch.long
    )
    q_halt = torch.zeros(sup_steps, len(mine))
    value = torch.zeros(sup_steps, len(mine))
    has_value = False
    bar = tqdm(total=len(mine), unit="puzzle", desc="eval", disable=not progress, leave=False)
    try:
        for start in range(0, len(mine), batch_size):
            idx = mine[start : start + batch_size]
            x = split.inputs[idx].to(device)  # (b, L)
            ids = split.puzzle_ids[idx].to(device)  # (b,)
            y, z = model.initial_carry(len(idx))
            rows = slice(start, start + len(idx))
            for s in range(sup_steps):
                with autocast():
                    out = model(x, ids, y, z, cycles=cycles, steps=steps, interpreter=interpreter)
                y, z = out.y, out.z
                preds[s, rows] = out.logits.argmax(-1).to(preds.dtype).cpu()
                q_halt[s, rows] = out.q_halt.float().cpu()
                if out.value is not None:
                    value[s, rows], has_value = out.value.float().cpu(), True
            bar.update(len(idx))
    finally:
        bar.close()
        model.train(was_training)
    if world > 1:
        if with_value and has_value:
            _, value = _gather(preds, value, mine, n, ctx)
        preds, q_halt = _gather(preds, q_halt, mine, n, ctx)
    if with_value:
        return preds.long(), q_halt, value if has_value else None
    return preds.long(), q_halt


def _gather(preds, q_halt, mine, n, ctx):
    """Every rank's rows back in split order, on every rank."""
    from rimppl.training.distributed import _all_gather_rows

    device = ctx.device
    idx = _all_gather_rows(mine.to(device), ctx).cpu()
    p = _all_gather_rows(preds.transpose(0, 1).contiguous().to(device), ctx).cpu()
    q = _all_gather_rows(q_halt.t().contiguous().to(device), ctx).cpu()
    out_p = torch.empty((n, *p.shape[1:]), dtype=p.dtype)
    out_q = torch.empty((n, q.shape[1]), dtype=q.dtype)
    out_p[idx], out_q[idx] = p, q
    return out_p.transpose(0, 1), out_q.t()


def score_steps(task, split, preds: torch.Tensor, q_halt: torch.Tensor) -> dict:
    """{metric: [value after step 1, 2, ...]} from predictions (S, N, L) and q_halt (S, N)."""
    per_step = [task.score(split, preds[s], q_halt[s]) for s in range(preds.shape[0])]
    names = list(per_step[0])
    headline = getattr(task, "headline", names[0])
    names = [headline] + [k for k in names if k != headline] if headline in names else names
    result: dict[str, Any] = {k: [row[k] for row in per_step] for k in names}
    result["metrics"] = names
    result["n"] = len(split)
    return result


def evaluate(model, task, split, *, sup_steps: int, **kwargs) -> dict:
    """Task metrics per supervision step (lists of length ``sup_steps``), the metric names
    (``metrics``, the task's headline first) and ``n`` rows."""
    preds, q_halt = predict(model, split, sup_steps=sup_steps, **kwargs)
    return score_steps(task, split, preds, q_halt)
