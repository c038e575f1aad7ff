"""The training loop: deep supervision with ACT on a resumable Sudoku stream.

One optimizer step is one supervision step for every row of the batch (TRM/HRM)::

    refill halted rows from the stream          (ACT; their (y, z) reset to y0, z0)
    logits, q_halt, carry = reasoner(rows)      (one supervision step, carry detached)
    loss = stablemax CE + 0.5 BCE(q_halt, exact) / batch
                                                (+ HRM's Q-learning continue term)
    backward; all-reduce gradients; warmup lr; AdamATan2 (network) + SignSGD (puzzle emb)
    EMA update; decide which rows halt

Determinism and resume: every random draw of a step (its puzzles, augmentations, exploration)
comes from generators seeded by (seed, step), and a checkpoint holds everything else
(model, EMA, optimizers, schedule step, ACT carry, RNG states), so a run resumed from a
checkpoint at step s continues exactly as the uninterrupted run (same parameters, same
metrics). The data stream's position is the step itself.

Precision: ``bf16="auto"`` turns autocast on for CUDA devices that support bf16 and leaves it
off on CPU. On CPU it is an option, off by default, because (a) CPUs without native bf16
matmul (no AVX512-BF16 / AMX) emulate it, which for the small CPU presets costs more than it
saves (their time goes to many small ops, not to large matmuls), (b) it breaks the bit-exact
equivalence and resume checks, and (c) a tiny net learns less reliably in bf16. (The
reference's full-size Sudoku step on a 2-core CPU is reported faster in bf16: 26 s vs 50 s.)

Distributed (torchrun): each rank holds its slice of the global batch (its own rows and ACT
carry), gradients are averaged over ranks, metrics averaged, and only rank 0 writes files.
Every rank draws the whole batch's replacement puzzles from the one stream and keeps its own,
so N ranks reproduce a single process with the same global batch (up to float summation order).

>>> import tempfile
>>> from rimppl.training.presets import PRESETS
>>> from dataclasses import replace
>>> cfg = replace(PRESETS["tiny"], train_steps=2, eval_every=0, checkpoint_every=0)
>>> summary = Trainer(cfg, tempfile.mkdtemp()).fit()
>>> summary["step"], len(summary["eval"]["exact"])
(2, 3)
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from rimppl.tasks.sudoku.stream import SudokuStream, load_test_file, make_test_set
from rimppl.training import distributed as dist
from rimppl.training.act import ACT, ACTCarry
from rimppl.training.ema import EMA
from rimppl.training.evaluate import evaluate
from rimppl.training.loss import deep_supervision_loss
from rimppl.training.metrics import MetricsWriter
from rimppl.training.presets import TrainConfig
from rimppl.training.reasoner import Reasoner
from rimppl.training.schedule import WarmupConstant, make_optimizers

CHECKPOINT_NAME = "checkpoint.safetensors"
FORMAT = "rimppl-train-1"


def build_reasoner(config: TrainConfig) -> Reasoner:
    return Reasoner(
        config.program,
        config.net(),
        cycles=config.cycles,
        steps=config.steps,
        reweighter=config.reweighter,
        alpha=config.alpha,
        k=config.k,
        interpreter=config.interpreter,
    )


def build_test_set(config: TrainConfig):
    if config.test_path:
        return load_test_file(config.test_path, config.spec, limit=config.test_size or None)
    return make_test_set(config.spec, config.num_blanks, config.test_size, config.test_seed)


def build_stream(config: TrainConfig, exclude: torch.Tensor) -> SudokuStream:
    puzzles = solutions = None
    if config.data_path:
        from rimppl.tasks.sudoku.io import read_sudoku_extreme

        rows = read_sudoku_extreme(config.data_path, config.spec, limit=config.data_limit or None)
        puzzles, solutions = rows.questions, rows.answers
    return SudokuStream(
        config.spec,
        config.num_blanks,
        config.seed,
        pool=config.pool,
        puzzles=puzzles,
        solutions=solutions,
        augment=config.augment,
        exclude=exclude,
    )


def use_bf16(config: TrainConfig, device: torch.device) -> bool:
    choice = str(config.bf16).lower()
    if choice == "auto":
        return device.type == "cuda" and torch.cuda.is_bf16_supported()
    return choice in ("1", "true", "yes", "on")


def _step_generator(seed: int, step: int, stream: int) -> torch.Generator:
    """The random stream ``stream`` of optimizer step ``step`` (0: refills, 1: exploration)."""
    key = np.random.SeedSequence([seed, step, stream, 0xAC7]).generate_state(1)[0]
    return torch.Generator().manual_seed(int(key))


class Trainer:
    """Builds model, EMA, optimizers, stream, test set and ACT carry from a ``TrainConfig``;
    ``fit()`` trains to ``config.train_steps`` (continuing from ``resume`` if given)."""

    def __init__(
        self,
        config: TrainConfig,
        out_dir: str | Path | None = None,
        *,
        resume: str | Path | None = None,
        ctx: dist.DistContext | None = None,
    ):
        if config.threads:
            torch.set_num_threads(config.threads)
        self.ctx = ctx or dist.init_distributed(config.device or None)
        self.device = self.ctx.device
        if resume is not None:
            config = self._config_from(resume, config)
        self.config = config
        self.q_learning = config.q_learning  # resolved once; fails early on an unknown rule
        self.out_dir = Path(out_dir) if out_dir is not None else None
        torch.manual_seed(config.seed)  # the initial weights (and y0, z0) depend on the seed
        self.model = build_reasoner(config).to(self.device)
        if config.compile:
            nets = [self.model.trm.net] + ([self.model.net_h] if self.model.net_h else [])
            for net in nets:
                net.compile()  # in place: state_dict keys stay those of the plain module
        emb = self.model.puzzle_embedding_parameters()
        self.ema = EMA(self.model, config.ema_rate, skip=emb) if config.ema_rate > 0 else None
        self.optimizers = make_optimizers(
            self.model.network_parameters(),
            emb,
            optimizer=config.optimizer,
            weight_decay=config.weight_decay,
            betas=(config.beta1, config.beta2),
            emb_weight_decay=config.emb_weight_decay,
        )
        self.schedule = WarmupConstant(self.optimizers, [config.lr, config.emb_lr], config.warmup)
        self.act = ACT(config.max_sup_steps, config.exploration_prob)
        self.test = build_test_set(config)
        self.stream = build_stream(config, exclude=self.test.inputs)
        self.local_rows = dist.local_slice(config.batch_size, self.ctx)
        self.local_batch = self.local_rows.stop - self.local_rows.start
        y0, z0 = self.model.initial_carry(self.local_batch)
        self.carry = self.act.initial_carry(y0, z0, config.spec.cells)
        self.step = 0
        self.samples = 0  # puzzles started so far (all ranks)
        self.autocast = lambda: torch.autocast(
            self.device.type, dtype=torch.bfloat16, enabled=use_bf16(config, self.device)
        )
        self.last_eval: dict | None = None
        if resume is not None:
            self.load(resume)
        self.metrics = MetricsWriter(
            self.out_dir or ".",
            enabled=self.ctx.is_main and self.out_dir is not None,
            resume_step=self.step if resume is not None else None,
        )

    # ---- one supervision step ------------------------------------------------------------

    def train_step(self) -> dict:
        step, cfg, ctx = self.step + 1, self.config, self.ctx
        # Every rank draws the whole batch's replacements from one stream and keeps its own
        # rows, so a run gives the same rows whatever the number of ranks.
        gen = _step_generator(cfg.seed, step, 0)
        draw = lambda n: self.stream.draw(n, step, 0)  # noqa: E731
        halted = dist.gather_rows(self.carry.halted, cfg.batch_size, ctx)
        carry, reset = self.act.refill(self.carry, draw, gen, halted, self.local_rows)
        self.model.train()
        with self.autocast():
            out = self.model(carry.inputs, carry.puzzle_ids, carry.y, carry.z, reset)
        # Each rank's loss is its sum over rows / local batch; averaging the gradients over
        # ranks then gives sum over all rows / global batch (distributed.py's convention).
        q_learning = {}
        if self.q_learning:
            # HRM's Q-learning target: one more supervision step from the new state, without
            # gradient, with the weights before this update (as the reference does).
            with torch.no_grad(), self.autocast():
                nxt = self.model(carry.inputs, carry.puzzle_ids, out.y, out.z)
            target = self.act.q_continue_target(carry.steps, nxt.q_halt, nxt.q_continue)
            q_learning = dict(q_continue=out.q_continue, q_continue_target=target)
        res = deep_supervision_loss(
            out.logits, carry.labels, out.q_halt, self.local_batch, **q_learning
        )
        for opt in self.optimizers:
            opt.zero_grad(set_to_none=True)
        res.loss.backward()
        dist.all_reduce_gradients(self.model.parameters(), ctx)
        self.schedule.step()
        for opt in self.optimizers:
            opt.step()
        if self.ema is not None:
            self.ema.update(self.model)
        # Exploration as in the reference: every step, each row draws afresh whether it must
        # run a random minimum of 2..N_sup steps before it may halt (whole batch, then our rows).
        explore = self.act.sample_min_steps(cfg.batch_size, _step_generator(cfg.seed, step, 1))
        carry = replace(carry, y=out.y, z=out.z, min_steps=explore[self.local_rows].to(self.device))
        self.carry = self.act.advance(carry, out.q_halt, q_continue=q_learning.get("q_continue"))
        self.step = step
        halted = self.carry.halted
        stats = torch.stack([
            res.loss.detach().double(),
            res.lm_loss.double() / self.local_batch,
            res.q_loss.double() / self.local_batch,
            res.correct.double().mean(),
            res.token_correct.sum().double() / res.tokens.sum().clamp(min=1),
            halted.double().mean(),
            (self.carry.steps * halted).sum().double() / halted.sum().clamp(min=1),
            reset.sum().double(),
        ])  # fmt: skip
        stats = dist.all_reduce_mean(stats, ctx)
        self.samples += int(round(stats[-1].item() * ctx.world_size))
        names = ("loss", "lm_loss", "q_loss", "exact", "token_acc", "halted", "halt_steps")
        record = {"kind": "train", "step": step, **dict(zip(names, stats.tolist(), strict=False))}
        record["lr"] = self.optimizers[0].param_groups[0]["lr"]
        record["samples"] = self.samples
        return record

    # ---- evaluation and checkpoints ------------------------------------------------------

    @property
    def eval_model(self) -> Reasoner:
        return self.ema.module if self.ema is not None else self.model

    def evaluate(self, **overrides) -> dict:
        cfg = self.config
        kwargs = dict(
            sup_steps=cfg.eval_sup_steps or cfg.max_sup_steps,
            batch_size=cfg.eval_batch_size,
            ctx=self.ctx,
            autocast=self.autocast,
        )
        kwargs.update(overrides)
        return evaluate(self.eval_model, self.test.inputs, self.test.labels, **kwargs)

    def _gather_carry(self) -> dict[str, torch.Tensor]:
        """The whole batch's carry (every rank's rows), so a checkpoint holds all of it."""
        return {
            name: dist.gather_rows(t, self.config.batch_size, self.ctx)
            for name, t in self.carry.state_dict().items()
        }

    def state_dict(self) -> dict:
        from rimppl.checkpoint import rng_state

        return {
            "format": FORMAT,
            "config": json.dumps(self.config.to_dict()),
            "step": self.step,
            "samples": self.samples,
            "model": self.model.state_dict(),
            "ema": self.ema.state_dict() if self.ema is not None else {},
            "optimizers": [opt.state_dict() for opt in self.optimizers],
            "schedule": self.schedule.state_dict(),
            "carry": {k: v.cpu() for k, v in self._gather_carry().items()},
            "stream": {"seed": self.config.seed, "step": self.step},
            "rng": rng_state(),
        }

    def save(self, path: str | Path | None = None) -> Path | None:
        from rimppl.checkpoint import save_checkpoint

        state = self.state_dict()  # on every rank: gathering the carry is collective
        path = Path(path) if path is not None else self.out_dir / CHECKPOINT_NAME
        if self.ctx.is_main:
            meta = {"format": FORMAT, "step": self.step, "program": self.config.program}
            save_checkpoint(str(path), state, meta)
        dist.barrier(self.ctx)
        return path

    @staticmethod
    def _config_from(path, config: TrainConfig) -> TrainConfig:
        from rimppl.checkpoint import load_checkpoint

        state, _ = load_checkpoint(str(path))
        saved = TrainConfig.from_dict(json.loads(state["config"]))
        # A resume may change only how long and how the run is observed, not what it trains.
        keep = ("train_steps", "eval_every", "checkpoint_every", "log_every", "progress",
                "threads", "device")  # fmt: skip
        return replace(saved, **{k: getattr(config, k) for k in keep})

    def load(self, path: str | Path) -> None:
        from rimppl.checkpoint import load_checkpoint, set_rng_state

        state, _ = load_checkpoint(str(path), map_location="cpu")
        if state.get("format") != FORMAT:
            raise ValueError(f"{path} is not a rimppl training checkpoint ({FORMAT})")
        self.model.load_state_dict(state["model"])
        if self.ema is not None:
            self.ema.load_state_dict(state["ema"])
        for opt, s in zip(self.optimizers, state["optimizers"], strict=True):
            opt.load_state_dict(s)
        self.schedule.load_state_dict(state["schedule"])
        carry = {k: v[self.local_rows] for k, v in state["carry"].items()}
        self.carry = ACTCarry.from_state_dict(carry).to(self.device)
        self.step, self.samples = int(state["step"]), int(state["samples"])
        set_rng_state(state["rng"])

    # ---- the loop ------------------------------------------------------------------------

    def _log_eval(self) -> None:
        t = time.perf_counter()
        res = self.evaluate()
        self.last_eval = res
        self.metrics.log({"kind": "eval", "step": self.step, **res,
                          "eval_s": time.perf_counter() - t})  # fmt: skip

    def fit(self) -> dict:
        cfg = self.config
        bar = tqdm(total=cfg.train_steps, initial=self.step, unit="step", dynamic_ncols=True,
                   disable=not (cfg.progress and self.ctx.is_main))  # fmt: skip
        t0, s0, train_time = time.perf_counter(), self.samples, 0.0
        if self.out_dir is not None and self.ctx.is_main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            (self.out_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
        while self.step < cfg.train_steps:
            ts = time.perf_counter()
            record = self.train_step()
            train_time += time.perf_counter() - ts
            bar.update(1)
            if cfg.log_every and (self.step % cfg.log_every == 0 or self.step == cfg.train_steps):
                record["elapsed_s"] = time.perf_counter() - t0
                record["samples_per_s"] = (self.samples - s0) / max(train_time, 1e-9)
                self.metrics.log(record)
                bar.set_postfix(loss=f"{record['loss']:.3f}", exact=f"{record['exact']:.2f}")
            if cfg.eval_every and self.step % cfg.eval_every == 0:
                self._log_eval()
                bar.set_postfix(test_exact=f"{self.last_eval['exact'][-1]:.3f}")
            if cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0:
                if self.out_dir is not None:
                    self.save()
        bar.close()
        if self.last_eval is None or (cfg.eval_every and self.step % cfg.eval_every):
            self._log_eval()
        if self.out_dir is not None:
            if not (cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0):
                self.save()
        summary = {"step": self.step, "samples": self.samples, "eval": self.last_eval,
                   "wall_s": time.perf_counter() - t0}  # fmt: skip
        if self.out_dir is not None and self.ctx.is_main:
            (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        self.metrics.close()
        return summary


def train(config: TrainConfig, out_dir=None, *, resume=None) -> dict:
    """Train (or resume) one run; returns its summary (final held-out eval, steps, time)."""
    ctx = dist.init_distributed(config.device or None)
    try:
        return Trainer(config, out_dir, resume=resume, ctx=ctx).fit()
    finally:
        dist.cleanup(ctx)
