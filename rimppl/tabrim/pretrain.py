"""Pretrain the in-project PFN (models/tabular/pfn.py) on the prior (models/tabular/pfn_prior.py).

``rimppl pretrain-pfn --out runs/pfn --tables 200000`` (or ``python -m rimppl.tabrim.pretrain``)

A run lives in one folder (:class:`~rimppl.files.RunFolder`: locked, its
configuration recorded): ``state.safetensors`` is the whole training state (model, optimizer,
the prior's random stream, counters), rewritten atomically every ``save_every`` seconds, at the
end and on Ctrl-C; ``pfn.safetensors`` the model alone (what ``PFNBackend(checkpoint=...)``
loads), written with it; ``metrics.jsonl`` one line per ``eval_every`` tables: the training
loss, the cross-entropy, accuracy and binary ROC AUC on a fixed set of held-out prior tables
(a seed never trained on), and the time per 1,000 tables. Rerunning the same command resumes
where the state was saved (metrics after that point are dropped, so the curve never holds a
step twice); a finished run is refused without ``overwrite``, as is a folder of another
configuration. ``minutes`` caps one session (resume later); the schedule is in *tables*, so a
resumed run follows the same learning-rate curve: linear warmup over the first ``warmup``
share, then a cosine down to 10% of ``lr``.

``init`` warm-starts from a PFN checkpoint (its architecture is taken; the curve counts its
tables too). One thread by default: the machine is shared.

>>> import tempfile
>>> cfg = PretrainConfig(out=tempfile.mkdtemp(), tables=64, batch=16, max_rows=60,
...                      d_model=16, n_heads=2, n_layers=1, d_ff=32, eval_every=32,
...                      eval_tables=8, progress=False)
>>> summary = pretrain(cfg)
>>> summary["tables"], sorted(p.name for p in Path(cfg.out).iterdir() if p.suffix != ".json")
(64, ['.rimppl.lock', 'metrics.jsonl', 'pfn.safetensors', 'state.safetensors'])
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch
import torch.nn.functional as F
from tqdm import tqdm

from rimppl.checkpoint import load_checkpoint, save_checkpoint
from rimppl.files import RunFolder, RunFolderError
from rimppl.models.tabular.pfn import PFN, PFNConfig, load_pfn, save_pfn
from rimppl.models.tabular.pfn_prior import TableBatch, sample_tables

STATE, MODEL, METRICS = "state.safetensors", "pfn.safetensors", "metrics.jsonl"
# Options that may change between sessions of one run without changing what it computes.
SESSION = ("out", "minutes", "threads", "save_every", "progress", "overwrite")


@dataclass
class PretrainConfig:
    """What a pretraining run computes (and, in ``SESSION``, how one session runs)."""

    out: str = "runs/pfn"
    tables: int = 200_000  # synthetic tables to train on: the schedule's length
    batch: int = 32  # tables per step
    max_features: int = 18
    min_rows: int = 50
    max_rows: int = 250
    max_classes: int = 10
    d_model: int = 96
    n_heads: int = 4
    n_layers: int = 3
    d_ff: int = 192
    lr: float = 1e-3
    warmup: float = 0.03  # share of the tables
    init: str | None = None  # warm start from this PFN checkpoint
    seed: int = 0
    eval_every: int = 4096  # tables between held-out evaluations
    eval_tables: int = 128
    minutes: float | None = None  # wall-clock cap of this session
    threads: int = 1
    save_every: float = 300.0  # seconds
    progress: bool = True
    overwrite: bool = False

    def __post_init__(self) -> None:
        for name in ("tables", "batch", "max_features", "min_rows", "eval_every", "eval_tables"):
            if int(getattr(self, name)) < 1:
                raise PretrainError(f"--{name.replace('_', '-')} must be >= 1")
        if self.max_rows < self.min_rows or self.min_rows < 20:
            raise PretrainError("--min-rows must be >= 20 and <= --max-rows")
        if not self.lr > 0 or not 0 <= self.warmup < 1:
            raise PretrainError("--lr must be > 0 and --warmup in [0, 1)")
        if self.minutes is not None and self.minutes <= 0:
            raise PretrainError("--minutes must be > 0")


class PretrainError(RunFolderError):
    """A pretraining option or run folder that cannot be used."""


def learning_rate(cfg: PretrainConfig, tables: int) -> float:
    """Linear warmup over ``warmup`` of the tables, then a cosine to 10% of the peak.

    >>> cfg = PretrainConfig(tables=1000, lr=1.0, warmup=0.1)
    >>> [round(learning_rate(cfg, t), 3) for t in (0, 50, 100, 550, 1000)]
    [0.02, 0.5, 1.0, 0.55, 0.1]
    """
    frac = min(tables / cfg.tables, 1.0)
    if frac < cfg.warmup:
        return cfg.lr * max(frac / cfg.warmup, 0.02)
    t = (frac - cfg.warmup) / (1 - cfg.warmup)
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * t)))


def draw_batch(cfg: PretrainConfig, g: torch.Generator) -> tuple[TableBatch, int]:
    """A prior batch with a random feature count and row count, and its number of train rows."""
    n_features = int(torch.randint(1, cfg.max_features + 1, (1,), generator=g))
    n_rows = int(torch.randint(cfg.min_rows, cfg.max_rows + 1, (1,), generator=g))
    share = float(torch.empty(1).uniform_(0.5, 0.9, generator=g))
    n_train = min(max(int(share * n_rows), 8), n_rows - 8)
    batch = sample_tables(cfg.batch, n_rows, n_features, max_classes=cfg.max_classes, generator=g)
    return batch, n_train


def held_out_tables(cfg: PretrainConfig) -> list[tuple[TableBatch, int]]:
    """A fixed set of ``eval_tables`` prior tables from a seed training never draws from.

    Sized like the real tables TabRIM sees: 2-13 features, 250 rows of which 150 train.
    """
    g = torch.Generator().manual_seed(cfg.seed + 1_000_003)
    out, left = [], cfg.eval_tables
    while left > 0:
        n_features = int(torch.randint(2, 14, (1,), generator=g))
        k = min(8, left)
        batch = sample_tables(k, 250, n_features, max_classes=cfg.max_classes, generator=g)
        out.append((batch, 150))
        left -= k
    return out


def loss_of(model: PFN, batch: TableBatch, n_train: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Cross-entropy and (B, M, C) logits on the test rows of a batch."""
    logits = model(batch.x, batch.y[:, :n_train], batch.n_classes)  # (B, M, C)
    target = batch.y[:, n_train:]
    return F.cross_entropy(logits.flatten(0, 1), target.flatten()), logits


def binary_auc(score: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(B,) ROC AUC per row of scores (B, M) and 0/1 labels (B, M); NaN without both classes.

    The Mann-Whitney form: P(score of a positive > score of a negative), ties count half.

    >>> binary_auc(torch.tensor([[0.1, 0.4, 0.35, 0.8]]), torch.tensor([[0, 0, 1, 1]]))
    tensor([0.7500])
    """
    pos, neg = (y == 1).float(), (y == 0).float()
    diff = score[:, :, None] - score[:, None, :]  # (B, M, M): row i positive, column j negative
    wins = (diff > 0).float() + 0.5 * (diff == 0).float()
    pairs = pos[:, :, None] * neg[:, None, :]
    n = pairs.sum((1, 2))
    return torch.where(n > 0, (wins * pairs).sum((1, 2)) / n.clamp(min=1), torch.nan)


def evaluate(model: PFN, tables: list[tuple[TableBatch, int]]) -> dict[str, float]:
    """Held-out cross-entropy, accuracy and mean binary ROC AUC (binary tables only)."""
    model.eval()
    losses, accs, aucs = [], [], []
    with torch.no_grad():
        for batch, n_train in tables:
            loss, logits = loss_of(model, batch, n_train)
            target = batch.y[:, n_train:]
            losses.append(loss.item())
            accs.append((logits.argmax(-1) == target).float().mean().item())
            binary = batch.n_classes == 2
            if binary.any():
                p1 = logits[binary].softmax(-1)[..., 1]
                aucs.extend(a for a in binary_auc(p1, target[binary]).tolist() if a == a)
    model.train()
    mean = lambda v: round(sum(v) / len(v), 4) if v else float("nan")  # noqa: E731
    return {"held_out_loss": mean(losses), "held_out_acc": mean(accs), "held_out_auc": mean(aucs)}


def _architecture(cfg: PretrainConfig) -> tuple[PFN, int]:
    """A fresh PFN, or the ``init`` checkpoint's (its architecture wins), and its tables."""
    if cfg.init is None:
        arch = PFNConfig(cfg.d_model, cfg.n_heads, cfg.n_layers, cfg.d_ff, cfg.max_classes)
        return PFN(arch), 0
    model, meta = load_pfn(cfg.init)
    for f in fields(PFNConfig):
        setattr(cfg, f.name, getattr(model.cfg, f.name))
    return model.train(), int(meta.get("progress", {}).get("tables_seen", 0))


def _terminate_as_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def pretrain(cfg: PretrainConfig) -> dict:
    """Train (or resume) the run in ``cfg.out``; returns its summary (also in the model's meta).

    Ctrl-C or SIGTERM stops after the current step, saving the state first.
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    model, init_tables = _architecture(cfg)
    config = {k: v for k, v in asdict(cfg).items()}
    with RunFolder(cfg.out, config, overwrite=cfg.overwrite, ignore=SESSION) as run:
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=0.0)
        g = torch.Generator().manual_seed(cfg.seed)
        counters = {"step": 0, "tables": 0, "train_seconds": 0.0}
        if run.file(STATE).exists():
            state, _ = load_checkpoint(run.file(STATE))
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["optim"])
            g.set_state(state["prior_rng"])
            counters = state["counters"]
        if counters["tables"] >= cfg.tables:
            raise PretrainError(
                f"{run.path} holds a finished run ({counters['tables']} tables); pass "
                "--overwrite to train again, or --init its pfn.safetensors in a new --out"
            )
        _truncate_metrics(run.file(METRICS), counters["tables"])
        held_out = held_out_tables(cfg)

        def save() -> None:
            state = {"model": model.state_dict(), "optim": opt.state_dict()}
            state.update(prior_rng=g.get_state(), counters=dict(counters))
            save_checkpoint(run.file(STATE), state, meta={"config": config})
            progress = {
                "steps": counters["step"],
                "tables_seen": init_tables + counters["tables"],
                "train_seconds": round(counters["train_seconds"], 1),
            }
            prior = {k: config[k] for k in ("max_features", "min_rows", "max_rows", "seed")}
            save_pfn(model, run.file(MODEL), progress=progress, prior=prior, init=cfg.init)

        start = last_save = time.time()
        session_start_tables, session_seconds, ema = counters["tables"], 0.0, None
        bar = tqdm(
            total=cfg.tables, initial=counters["tables"], unit="table", disable=not cfg.progress
        )
        try:
            with run.file(METRICS).open("a") as log:
                if counters["tables"] == 0:  # where the curve starts (the init's quality)
                    record = {"step": 0, "tables": 0, "tables_seen": init_tables}
                    log.write(json.dumps(record | evaluate(model, held_out)) + "\n")
                    log.flush()
                while counters["tables"] < cfg.tables:
                    if cfg.minutes is not None and time.time() - start > cfg.minutes * 60:
                        break
                    t0 = time.perf_counter()
                    for group in opt.param_groups:
                        group["lr"] = learning_rate(cfg, counters["tables"])
                    batch, n_train = draw_batch(cfg, g)
                    loss, _ = loss_of(model, batch, n_train)
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                    opt.step()
                    dt = time.perf_counter() - t0
                    counters["step"] += 1
                    counters["tables"] += cfg.batch
                    counters["train_seconds"] += dt
                    session_seconds += dt
                    ema = loss.item() if ema is None else 0.98 * ema + 0.02 * loss.item()
                    bar.update(cfg.batch)
                    bar.set_postfix(loss=f"{ema:.3f}")
                    if counters["tables"] % cfg.eval_every < cfg.batch:
                        done = counters["tables"] - session_start_tables
                        record = {
                            "step": counters["step"],
                            "tables": counters["tables"],
                            "tables_seen": init_tables + counters["tables"],
                            "train_seconds": round(counters["train_seconds"], 1),
                            "s_per_1k_tables": round(1000 * session_seconds / done, 2),
                            "loss_ema": round(ema, 4),
                            "lr": opt.param_groups[0]["lr"],
                        }
                        record.update(evaluate(model, held_out))
                        log.write(json.dumps(record) + "\n")
                        log.flush()
                    if time.time() - last_save > cfg.save_every:
                        save()
                        last_save = time.time()
        finally:  # Ctrl-C too: what was trained is kept
            bar.close()
            save()
    return {
        "tables": counters["tables"],
        "tables_seen": init_tables + counters["tables"],
        "finished": counters["tables"] >= cfg.tables,
        "train_seconds": round(counters["train_seconds"], 1),
    }


def _truncate_metrics(path: Path, tables: int) -> None:
    """Drop metric lines past the saved state's tables: they will be trained (and logged) again."""
    if not path.exists():
        return
    keep = [
        line
        for line in path.read_text().splitlines()
        if line.strip() and json.loads(line)["tables"] <= tables
    ]
    path.write_text("".join(line + "\n" for line in keep))


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of :class:`PretrainConfig` as flags (``--max-rows``, ...)."""
    defaults = PretrainConfig()
    helps = {
        "out": "run folder (state, model, metrics)",
        "tables": "synthetic tables to train on (the schedule's length)",
        "init": "warm-start from this PFN checkpoint (its architecture is used)",
        "minutes": "stop this session after so many minutes (rerun to resume)",
        "eval_every": "tables between held-out evaluations",
        "save_every": "seconds between state saves",
        "overwrite": "replace a finished run or another configuration's folder",
        "progress": "show the tqdm progress bar (--no-progress hides it)",
    }
    for f in fields(PretrainConfig):
        flag = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        if isinstance(default, bool):
            p.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=default, help=helps.get(f.name)
            )
        else:
            kind = {"init": str, "minutes": float}.get(f.name, type(default))
            p.add_argument(flag, type=kind, default=default, help=helps.get(f.name))
    return p


def config_from(args: argparse.Namespace) -> PretrainConfig:
    return PretrainConfig(**{f.name: getattr(args, f.name) for f in fields(PretrainConfig)})


def main(argv: list[str] | None = None) -> None:
    p = add_arguments(argparse.ArgumentParser(description=__doc__.split("\n")[0]))
    print(json.dumps(pretrain(config_from(p.parse_args(argv)))))


if __name__ == "__main__":
    main()
