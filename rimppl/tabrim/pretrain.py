"""Pretrain the in-project PFN (models/tabular/pfn.py) on the prior (models/tabular/pfn_prior.py).

``rimppl pretrain-pfn --out runs/pfn --tables 200000`` (its flags are the fields of
:class:`PretrainConfig`, described once with :func:`rimppl.settings.setting`)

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

from rimppl import settings
from rimppl.checkpoint import load_checkpoint, save_checkpoint
from rimppl.files import RunFolder, RunFolderError
from rimppl.models.tabular.pfn import PFN, PFNConfig, load_pfn, save_pfn
from rimppl.models.tabular.pfn_prior import TableBatch, sample_tables
from rimppl.settings import setting

STATE, MODEL, METRICS = "state.safetensors", "pfn.safetensors", "metrics.jsonl"
# Options that may change between sessions of one run without changing what it computes.
SESSION = ("out", "minutes", "threads", "save_every", "progress", "overwrite")


def _count(default: int, help: str, low: int = 1) -> int:
    return setting(default, low=low, help=help)


@dataclass
class PretrainConfig:
    """What a pretraining run computes (and, in ``SESSION``, how one session runs).

    A value a field cannot take is a :class:`PretrainFieldError` naming the field:

    >>> PretrainConfig(min_rows=100, max_rows=60)
    Traceback (most recent call last):
    ...
    rimppl.tabrim.pretrain.PretrainFieldError: min_rows: must be <= max_rows (60), got 100
    """

    out: str = setting("runs/pfn", help="run folder (state, model, metrics)")
    tables: int = _count(200_000, "synthetic tables to train on (the schedule's length)")
    batch: int = _count(32, "tables per step")
    max_features: int = _count(18, "features per prior table, at most")
    min_rows: int = _count(50, "rows per prior table, at least", low=20)
    max_rows: int = _count(250, "rows per prior table, at most", low=20)
    max_classes: int = _count(10, "classes per prior table, at most", low=2)
    d_model: int = _count(96, "the PFN's width")
    n_heads: int = _count(4, "attention heads")
    n_layers: int = _count(3, "transformer layers")
    d_ff: int = _count(192, "feed-forward width")
    lr: float = setting(1e-3, low=0.0, low_open=True, help="peak learning rate")
    warmup: float = setting(
        0.03, low=0.0, high=1.0, high_open=True, help="share of the tables spent warming up"
    )
    init: str | None = setting(
        None, help="warm-start from this PFN checkpoint (its architecture is used)"
    )
    seed: int = setting(0, help="seed of the prior's stream and the initial weights")
    eval_every: int = _count(4096, "tables between held-out evaluations")
    eval_tables: int = _count(128, "held-out prior tables")
    minutes: float | None = setting(
        None,
        low=0.0,
        low_open=True,
        help="stop this session after so many minutes, past at least one batch (rerun to resume)",
    )
    threads: int = _count(1, "torch threads (the machine is shared)")
    save_every: float = setting(300.0, low=0.0, help="seconds between state saves")
    progress: bool = setting(True, help="show the tqdm progress bar")
    overwrite: bool = setting(
        False, help="replace a finished run or another configuration's folder"
    )

    def __post_init__(self) -> None:
        settings.validate(self, error=PretrainFieldError)
        if self.min_rows > self.max_rows:
            raise PretrainFieldError(
                "min_rows", f"must be <= max_rows ({self.max_rows}), got {self.min_rows}"
            )
        if self.d_model % self.n_heads:  # attention splits the width among the heads
            raise PretrainFieldError(
                "d_model", f"must be a multiple of n_heads ({self.n_heads}), got {self.d_model}"
            )


class PretrainError(RunFolderError):
    """A pretraining option or run folder that cannot be used."""


class PretrainFieldError(PretrainError):
    """A :class:`PretrainConfig` field with a value it cannot take: ``field`` names it,
    ``problem`` says why (a command line maps the field to its flag)."""

    def __init__(self, field: str, problem: str):
        super().__init__(f"{field}: {problem}")
        self.field, self.problem = field, problem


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
                    # the budget counts from the session's start (the first evaluation too),
                    # but a session trains at least one batch: a budget spent before it would
                    # stop with nothing trained
                    trained = counters["tables"] > session_start_tables
                    if (
                        trained
                        and cfg.minutes is not None
                        and time.time() - start > cfg.minutes * 60
                    ):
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
