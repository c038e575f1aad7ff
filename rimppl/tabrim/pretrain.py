"""Pretrain the in-project PFN (models/pfn.py) on the MLP-SCM prior (models/pfn_prior.py).

``python -m rimppl.tabrim.pretrain --out models/checkpoints/pfn.safetensors --minutes 45``

Training runs for a wall-clock budget, not a step count, since the machine is shared and the
speed unknown in advance: the learning rate warms up, then follows a cosine over the *time*
budget. Each step draws a fresh batch of tables (one feature count and row count per batch,
drawn anew every step). The checkpoint is rewritten atomically every ``--save-every`` seconds
and at the end (safetensors, config and progress in its metadata), and one JSON line per
``--log-every`` steps goes to the metrics file (default: the checkpoint path with ``.jsonl``).
``--threads 1`` by default, so the job shares the cores with others.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from tqdm import tqdm

from rimppl.models.tabular.pfn import PFN, PFNConfig, save_pfn
from rimppl.models.tabular.pfn_prior import TableBatch, sample_tables


def draw_batch(args: argparse.Namespace, g: torch.Generator) -> tuple[TableBatch, int]:
    """A prior batch with a random feature count and row count, and its number of train rows."""
    n_features = int(torch.randint(1, args.max_features + 1, (1,), generator=g))
    n_rows = int(torch.randint(args.min_rows, args.max_rows + 1, (1,), generator=g))
    share = float(torch.empty(1).uniform_(0.5, 0.9, generator=g))
    n_train = min(max(int(share * n_rows), 8), n_rows - 8)
    batch = sample_tables(args.batch, n_rows, n_features, max_classes=args.max_classes, generator=g)
    return batch, n_train


def loss_of(model: PFN, batch: TableBatch, n_train: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Cross-entropy and accuracy on the test rows of a batch."""
    logits = model(batch.x, batch.y[:, :n_train], batch.n_classes)  # (B, M, C)
    target = batch.y[:, n_train:]
    loss = F.cross_entropy(logits.flatten(0, 1), target.flatten())
    acc = (logits.argmax(-1) == target).float().mean()
    return loss, acc


def learning_rate(args: argparse.Namespace, elapsed: float) -> float:
    """Linear warmup over the first 3% of the time budget, then cosine to 10% of the peak."""
    frac = min(elapsed / (args.minutes * 60.0), 1.0)
    if frac < 0.03:
        return args.lr * max(frac / 0.03, 0.02)
    t = (frac - 0.03) / 0.97
    return args.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * t)))


def train(args: argparse.Namespace) -> PFN:
    """Train for ``args.minutes`` of wall time; returns the model (also saved at args.out)."""
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    g = torch.Generator().manual_seed(args.seed)
    cfg = PFNConfig(args.d_model, args.n_heads, args.n_layers, args.d_ff, args.max_classes)
    model = PFN(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=0.0)
    # A fixed held-out batch (its own seed), to watch progress on tables never trained on.
    held_out = draw_batch(args, torch.Generator().manual_seed(args.seed + 10_000))
    metrics = Path(args.metrics or Path(args.out).with_suffix(".jsonl"))
    start, last_save, step, tables, ema = time.time(), time.time(), 0, 0, None
    bar = tqdm(total=int(args.minutes * 60), unit="s", desc="pretrain PFN")
    with metrics.open("a") as log:
        while (elapsed := time.time() - start) < args.minutes * 60:
            for group in opt.param_groups:
                group["lr"] = learning_rate(args, elapsed)
            batch, n_train = draw_batch(args, g)
            loss, _ = loss_of(model, batch, n_train)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            step, tables = step + 1, tables + args.batch
            ema = loss.item() if ema is None else 0.98 * ema + 0.02 * loss.item()
            bar.update(int(time.time() - start) - bar.n)
            bar.set_postfix(loss=f"{ema:.3f}", tables=tables)
            if step % args.log_every == 0:
                record = {"step": step, "tables": tables, "elapsed_s": round(elapsed, 1)}
                record.update(loss_ema=round(ema, 4), lr=opt.param_groups[0]["lr"])
                record.update(_held_out(model, held_out))
                log.write(json.dumps(record) + "\n")
                log.flush()
            if time.time() - last_save > args.save_every:
                _save(model, args, step, tables, time.time() - start)
                last_save = time.time()
    bar.close()
    _save(model, args, step, tables, time.time() - start)
    return model


def _held_out(model: PFN, held_out: tuple[TableBatch, int]) -> dict[str, float]:
    model.eval()
    with torch.no_grad():
        loss, acc = loss_of(model, *held_out)
    model.train()
    return {"held_out_loss": round(loss.item(), 4), "held_out_acc": round(acc.item(), 4)}


def _save(model: PFN, args: argparse.Namespace, step: int, tables: int, seconds: float) -> None:
    progress = {"steps": step, "tables_seen": tables, "train_seconds": round(seconds, 1)}
    prior = {k: getattr(args, k) for k in ("max_features", "min_rows", "max_rows", "seed")}
    save_pfn(model, args.out, progress=progress, prior=prior)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="models/checkpoints/pfn.safetensors")
    p.add_argument("--minutes", type=float, default=45.0)
    p.add_argument("--metrics", default=None, help="JSONL file (default: OUT with .jsonl)")
    p.add_argument("--batch", type=int, default=32, help="tables per step")
    p.add_argument("--max-features", type=int, default=18)
    p.add_argument("--min-rows", type=int, default=50)
    p.add_argument("--max-rows", type=int, default=250)
    p.add_argument("--max-classes", type=int, default=10)
    p.add_argument("--d-model", type=int, default=96)
    p.add_argument("--n-heads", type=int, default=4)
    p.add_argument("--n-layers", type=int, default=3)
    p.add_argument("--d-ff", type=int, default=192)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--log-every", type=int, default=25)
    p.add_argument("--save-every", type=float, default=120.0, help="seconds")
    return p.parse_args(argv)


if __name__ == "__main__":
    train(parse_args())
