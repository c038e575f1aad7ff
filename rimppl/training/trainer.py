"""The training loop: deep supervision with ACT on any task's resumable stream.

One optimizer step is one supervision step for every row of the batch (TRM/HRM)::

    refill halted rows from the task's stream   (ACT; inputs, labels, puzzle ids; their (y, z)
                                                 reset to y0, z0)
    logits, q_halt, carry = reasoner(rows)      (one supervision step, carry detached)
    loss = stablemax CE + 0.5 BCE(q_halt, exact) / batch
                                                (+ HRM's Q-learning continue term)
    backward; all-reduce gradients; warmup lr; AdamATan2 (network) + SignSGD (puzzle emb)
    EMA update; decide which rows halt

Nothing here knows a particular task: the network's vocabulary, length and number of puzzle
identifiers come from ``task.meta``, rows from ``task.stream(seed)``, held-out scores from
``task.score`` (:mod:`rimppl.evaluation.unroll`). The task's ignore label (ARC's PAD) is
excluded from the loss.

Determinism and resume: every random draw of a step (its rows, augmentations, exploration)
comes from generators seeded by (seed, step), and a checkpoint holds everything else
(model, EMA, optimizers, schedule step, ACT carry, RNG states), so a run resumed from a
checkpoint at step s continues exactly as the uninterrupted run (same parameters, same
metrics). The data stream's position is the step itself.

Faults: a non-finite loss stops the run with :class:`TrainingDiverged` before the update, so
the last checkpoint written stays the last good one; a checkpoint is never written from
non-finite weights. Checkpoints are atomic (rimppl.checkpoint).

Precision and compilation are chosen at start-up and said in the run's header:
``bf16="auto"`` autocasts to bf16 only on hardware that computes it fast
(:mod:`rimppl.training.precision`), ``compile="auto"`` compiles the networks when the run is
long enough to repay it (:mod:`rimppl.training.compiling`; the first step's time, which
includes the compile, is in the summary).

Training as a stochastic program (``noise``, ``init_noise`` > 0): the reasoner's updates are
the Gaussian proposals SMC uses and each step runs under ``Unroll(draw=True)``, so the noise
is drawn with the reparameterisation and gradients flow through ``mean + sigma * eps``; the
scale is fixed, annealed over optimizer steps (``noise_schedule=anneal``) or multiplied by a
learned per-row head (``learned``). The noise comes from its own stream per (seed, step,
rank) (:func:`noise_seed`; torch's global generator is forked for the step and left as it
was), so each rank draws its own noise for its rows and a resume does not depend on the
saved RNG state. Without noise no interpreter is passed: the step is the deterministic one,
computed exactly as before these options existed.

The value head (``value=true``) learns, per supervision step of a row's trajectory, whether
the trajectory's final answer (its answer when ACT halts it) is exactly right: the head's
input y[:, 0] of every step is kept (detached), and when the row halts every kept step is
trained by BCE against that final correctness (the direct Monte Carlo target, no
bootstrapping), in the next optimizer step's backward. Its input is detached, so the rest of
the model trains exactly as without it; ``value_loss`` is logged apart from ``loss``.

Reporting: ``echo`` (the CLI passes stdout) gets a start-of-run header
(:mod:`rimppl.training.header`) and, off a terminal or with progress off, one plain line per
log interval and evaluation instead of a bar (:mod:`rimppl.training.logline`). ``elapsed_s``
counts every session of a run (a checkpoint records it).

Distributed (torchrun): each rank holds its slice of the global batch (its own rows and ACT
carry), gradients are averaged over ranks, metrics averaged, and only rank 0 writes files.
Every rank draws the whole batch's replacement rows from the one stream and keeps its own,
so N ranks reproduce a single process with the same global batch (up to float summation order).

>>> import tempfile
>>> from rimppl.training.presets import PRESETS
>>> from dataclasses import replace
>>> cfg = replace(PRESETS.build("tiny"), train_steps=2, eval_every=0, checkpoint_every=0)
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
import torch.nn.functional as F

from rimppl.errors import RimError
from rimppl.evaluation.unroll import evaluate
from rimppl.interpreters.unroll import Unroll
from rimppl.models.layers import swiglu_width
from rimppl.seeding import seeded, stream_seed
from rimppl.training import distributed as dist
from rimppl.training.act import ACT, ACTCarry
from rimppl.training.compiling import Decision, compile_reasoner, decide_compile, parse_choice
from rimppl.training.config import ConfigError, TrainConfig, resume_changes
from rimppl.training.ema import EMA
from rimppl.training.header import format_header, header_rows
from rimppl.training.logline import Progress
from rimppl.training.loss import IGNORE_INDEX, deep_supervision_loss
from rimppl.training.metrics import MetricsWriter, summary_writer
from rimppl.training.precision import decide_bf16
from rimppl.training.provenance import run_info
from rimppl.training.reasoner import Reasoner
from rimppl.training.rundir import RunDir
from rimppl.training.schedule import WarmupConstant, make_optimizers
from rimppl.training.trained import (
    CHECKPOINT_NAME,
    FORMAT,
    TrainingCheckpoint,
    build_reasoner,
    read_checkpoint,
)


class TrainingDiverged(RimError):
    """The loss (or the weights) became non-finite; the last good checkpoint is kept."""


def _step_generator(seed: int, step: int, stream: int) -> torch.Generator:
    """The random stream ``stream`` of optimizer step ``step`` (0: refills, 1: exploration)."""
    key = np.random.SeedSequence([seed, step, stream, 0xAC7]).generate_state(1)[0]
    return torch.Generator().manual_seed(int(key))


NOISE_STREAM = 2  # after 0 (refills) and 1 (exploration) of _step_generator


def noise_seed(seed: int, step: int, rank: int, call: int = 0) -> int:
    """The seed of the noise rank ``rank`` draws in forward ``call`` of optimizer step ``step``
    when training under noise (call 1: HRM's Q-learning target): one stream per (seed, step,
    rank, call), so ranks draw independent noise for their rows and a resumed run draws what
    the uninterrupted one would have, whatever the global generator's state.

    >>> noise_seed(0, 1, 0) == noise_seed(0, 1, 0) != noise_seed(0, 1, 1)
    True
    """
    return stream_seed(seed, step, NOISE_STREAM, rank, call, 0xAC7)


class Trainer:
    """Builds task, model, EMA, optimizers, stream, test split and ACT carry from a
    ``TrainConfig``; ``fit()`` trains to ``config.train_steps`` (continuing from ``resume``).

    ``out_dir`` None keeps everything in memory (no files). ``overwrite`` lets a new run
    replace a run found in ``out_dir`` (refused otherwise, see rimppl.training.rundir).
    """

    def __init__(
        self,
        config: TrainConfig,
        out_dir: str | Path | None = None,
        *,
        resume: str | Path | TrainingCheckpoint | None = None,
        ctx: dist.DistContext | None = None,
        overwrite: bool = False,
        echo=None,
        origin: str | None = None,
    ):
        config.validate()
        if config.tensorboard:
            summary_writer()  # before any work, so a missing extra leaves no half-made run
        if config.threads:
            torch.set_num_threads(config.threads)
        self.ctx = ctx or dist.init_distributed(config.device or None)
        self.device = self.ctx.device
        checkpoint = resume
        if resume is not None and not isinstance(resume, TrainingCheckpoint):
            checkpoint = read_checkpoint(resume)  # once: the config check and the state
        if checkpoint is not None:
            config = self._config_from(checkpoint, config)
        self.resume_path = str(checkpoint.path) if checkpoint is not None else None
        self.config = config
        self.overwrite = overwrite
        self.q_learning = config.q_learning  # resolved once; fails early on an unknown rule
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.echo, self.origin = echo, origin  # the header and plain log lines (logline.py)
        if self.out_dir is not None:  # a folder we may not use fails before the data is built
            RunDir(self.out_dir, overwrite=overwrite, resume=resume is not None,
                   enabled=self.ctx.is_main).check()  # fmt: skip
        self.task = config.build_task()
        self.meta = self.task.meta
        torch.manual_seed(config.seed)  # the initial weights (and y0, z0) depend on the seed
        self.model = build_reasoner(config, self.meta).to(self.device)
        emb = self.model.puzzle_embedding_parameters()
        self.ema = (
            EMA(self.model, config.ema_rate, skip=emb, warmup=config.ema_warmup)
            if config.ema_rate > 0
            else None
        )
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
        self.test = self.task.test_split()
        self.stream = self.task.stream(config.seed)
        self.local_rows = dist.local_slice(config.batch_size, self.ctx)
        self.local_batch = self.local_rows.stop - self.local_rows.start
        y0, z0 = self.model.initial_carry(self.local_batch)
        self.carry = self.act.initial_carry(y0, z0, self.meta.seq_len)
        # Training under noise: the steps run under a drawing Unroll (None: the plain call).
        self.draw = Unroll(draw=True) if config.trained_with_noise else None
        if config.value:  # each row's value-head inputs per step, and its last correctness
            shape = (self.local_batch, config.max_sup_steps, config.dim)
            self.value_memory = torch.zeros(shape, device=self.device)
            self.value_correct = torch.zeros(self.local_batch, dtype=torch.bool,
                                             device=self.device)  # fmt: skip
        self.step = 0
        self.samples = 0  # rows started so far (all ranks)
        self.elapsed_s = 0.0  # wall-clock seconds of the sessions before this one (resume)
        self._t0 = time.perf_counter()
        rows = self.local_batch * self.meta.seq_len
        width = swiglu_width(config.dim, config.expansion)
        self.bf16 = self._precision(checkpoint, shape=(rows, config.dim, width))
        self.autocast = lambda: torch.autocast(
            self.device.type, dtype=torch.bfloat16, enabled=self.bf16.enabled
        )
        self.last_eval: dict | None = None
        self.metrics: MetricsWriter | None = None
        self.progress: Progress | None = None  # the bar or plain lines, while fit() runs
        if checkpoint is not None:
            self.load(checkpoint)
        # After the load: whether compiling pays depends on the steps still to run.
        self.compile = decide_compile(
            config.compile, steps=config.train_steps - self.step, device=self.device
        )
        self.compiled = [compile_reasoner(m) for m in self._models() if self.compile.enabled]

    def _precision(self, checkpoint: TrainingCheckpoint | None, shape) -> Decision:
        """The bf16 decision (:mod:`rimppl.training.precision`), made once per run: ``auto``
        resumes in the precision the checkpoint trained in (a new measurement, or another
        machine, could pick the other one, and the resumed run would then not continue the
        uninterrupted one), and every rank takes the one precision (each times its own
        matmul; where they disagree, fp32)."""
        cfg = self.config
        measured = decide_bf16(cfg.bf16, self.device, shape=shape)
        if parse_choice(cfg.bf16, "bf16") != "auto":
            return measured
        kept = None if checkpoint is None else checkpoint.state.get("bf16")
        if isinstance(kept, bool):  # older checkpoints did not record it: measure
            here = measured.reason.removeprefix("auto: ")
            what = "bf16" if kept else "fp32"
            return Decision(kept, f"auto: {what} kept from the checkpoint, as the run trained "
                                  f"(this machine alone: {here})")  # fmt: skip
        agreed = dist.all_reduce_mean(torch.tensor(float(measured.enabled)), self.ctx).item()
        if 0.0 < agreed < 1.0:
            return Decision(False, f"auto: {agreed:.0%} of the ranks measured bf16 faster: "
                                   "fp32 on every rank")  # fmt: skip
        return measured

    def _models(self) -> list[Reasoner]:
        return [self.model] + ([self.ema.module] if self.ema is not None else [])

    def header(self) -> str:
        """The lines a run prints before its first step (:mod:`rimppl.training.header`): what
        it trains, on what, and what it chose for compile and precision, and why."""
        return format_header(header_rows(self, self.origin))

    def compiled_graphs(self) -> int:
        """Graphs compiled so far for the model and its EMA copy (0 when not compiling)."""
        return sum(c.graphs for c in self.compiled)

    # ---- one supervision step ------------------------------------------------------------

    def _labels(self, labels: torch.Tensor) -> torch.Tensor:
        ignore = self.meta.ignore_label
        return labels if ignore is None else labels.masked_fill(labels == ignore, IGNORE_INDEX)

    def noise_rng(self, step: int, call: int = 0):
        """The block in which step ``step``'s ``call``-th forward draws its noise: torch's
        generator seeded by :func:`noise_seed` (restored after), so the noise depends on
        (seed, step, rank, call) only. No noise: an empty block (the generator untouched)."""
        if self.draw is None:
            return seeded(None)
        return seeded(noise_seed(self.config.seed, step, self.ctx.rank, call), self.device)

    def train_step(self) -> dict:
        step, cfg, ctx = self.step + 1, self.config, self.ctx
        # Every rank draws the whole batch's replacements from one stream and keeps its own
        # rows, so a run gives the same rows whatever the number of ranks.
        gen = _step_generator(cfg.seed, step, 0)
        draw = lambda n: self.stream.draw(n, step, 0)  # noqa: E731
        halted = dist.gather_rows(self.carry.halted, cfg.batch_size, ctx)
        value_loss = self._value_loss() if cfg.value else None  # rows halted last step
        carry, reset = self.act.refill(self.carry, draw, gen, halted, self.local_rows)
        self.model.train()
        if cfg.noise_schedule == "anneal":
            self.model.set_noise_factor(cfg.noise_factor(step))
        with self.noise_rng(step), self.autocast():
            out = self.model(carry.inputs, carry.puzzle_ids, carry.y, carry.z, reset,
                             interpreter=self.draw)  # fmt: skip
        if cfg.value:
            rows = torch.arange(self.local_batch, device=self.device)
            memory = self.value_memory.clone()  # the value loss above still reads the old one
            memory[rows, carry.steps] = out.y[:, 0].float()
            self.value_memory = memory
        # Each rank's loss is its sum over rows / local batch; averaging the gradients over
        # ranks then gives sum over all rows / global batch (distributed.py's convention).
        q_learning = {}
        if self.q_learning:
            # HRM's Q-learning target: one more supervision step from the new state, without
            # gradient, with the weights before this update (as the reference does).
            with torch.no_grad(), self.noise_rng(step, 1), self.autocast():
                nxt = self.model(carry.inputs, carry.puzzle_ids, out.y, out.z,
                                 interpreter=self.draw)  # fmt: skip
            target = self.act.q_continue_target(carry.steps, nxt.q_halt, nxt.q_continue)
            q_learning = dict(q_continue=out.q_continue, q_continue_target=target)
        res = deep_supervision_loss(
            out.logits, self._labels(carry.labels), out.q_halt, self.local_batch, **q_learning
        )
        finite = dist.all_reduce_mean(torch.isfinite(res.loss.detach()).double(), ctx)
        if finite.item() < 1.0:  # every rank sees the same mean, so every rank stops
            raise TrainingDiverged(
                f"step {step}: the loss is {res.loss.item()} (not finite), so training stopped "
                f"before updating the weights (lr={cfg.lr}, emb_lr={cfg.emb_lr}); the last "
                "checkpoint written is the last good one: lower the learning rate or check "
                "the data, then --resume it"
            )
        for opt in self.optimizers:
            opt.zero_grad(set_to_none=True)
        (res.loss if value_loss is None else res.loss + value_loss).backward()
        if cfg.value:
            self.value_correct = res.correct.clone()
        dist.all_reduce_gradients(self.model.parameters(), ctx)
        self.schedule.step()
        for opt in self.optimizers:
            opt.step()
        if self.ema is not None:
            self.ema.update(self.model, step)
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
        if value_loss is not None:
            record["value_loss"] = dist.all_reduce_mean(value_loss.detach().double(), ctx).item()
        if self.draw is not None:
            record["noise"] = cfg.noise * self.model.noise_factor
            if self.model.noise_head is not None and self.model.noise_head.last is not None:
                record["noise_scale"] = self.model.noise_head.last.item()
        return record

    def _value_loss(self) -> torch.Tensor:
        """BCE of the value head, on every kept step of the rows that halted at the last
        step, against their final correctness: per row the mean over its steps, summed over
        rows / local batch (the loss's convention; rows that did not halt add 0)."""
        c = self.carry
        kept = torch.arange(self.config.max_sup_steps, device=self.device)[None] < c.steps[:, None]
        mask = kept & c.halted[:, None]  # (B, S)
        logits = self.model.trm.value_head(self.value_memory)  # (B, S)
        target = self.value_correct[:, None].float().expand_as(logits)
        bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
        per_row = (bce * mask).sum(-1) / c.steps.clamp(min=1)
        return per_row.sum() / self.local_batch

    # ---- evaluation and checkpoints ------------------------------------------------------

    @property
    def eval_model(self) -> Reasoner:
        return self.ema.module if self.ema is not None else self.model

    @property
    def eval_weights(self) -> str:
        return "ema" if self.ema is not None else "raw"

    def evaluate(self, **overrides) -> dict:
        cfg = self.config
        kwargs = dict(
            sup_steps=cfg.test_time()[0],
            batch_size=cfg.eval_batch_size,
            ctx=self.ctx,
            autocast=self.autocast,
        )
        kwargs.update(overrides)
        return evaluate(self.eval_model, self.task, self.test, **kwargs)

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
            "elapsed_s": self.elapsed(),
            "rng": rng_state(),
            "bf16": self.bf16.enabled,  # a resume under bf16=auto keeps it (_precision)
            **self._value_state(),
        }

    def _value_state(self) -> dict:
        """The value head's kept inputs and last correctness, whole batch (value runs only)."""
        if not self.config.value:
            return {}
        gather = lambda t: dist.gather_rows(t, self.config.batch_size, self.ctx).cpu()  # noqa: E731
        return {"value_memory": gather(self.value_memory),
                "value_correct": gather(self.value_correct)}  # fmt: skip

    def save(self, path: str | Path | None = None) -> Path | None:
        from rimppl.checkpoint import save_checkpoint

        bad = [n for n, p in self.model.named_parameters() if not torch.isfinite(p).all()]
        if bad:
            raise TrainingDiverged(
                f"step {self.step}: weights {bad[:3]} are not finite; the checkpoint was not "
                "written (the last one on disk is the last good one)"
            )
        state = self.state_dict()  # on every rank: gathering the carry is collective
        path = Path(path) if path is not None else self.out_dir / CHECKPOINT_NAME
        if self.ctx.is_main:
            meta = {"format": FORMAT, "step": self.step, "program": self.config.program,
                    "task": self.config.task}  # fmt: skip
            save_checkpoint(str(path), state, meta)
        dist.barrier(self.ctx)
        return path

    @staticmethod
    def _config_from(checkpoint: TrainingCheckpoint, config: TrainConfig) -> TrainConfig:
        """The checkpoint's config with the run-length settings of ``config``; any other
        difference is refused (a resume continues a run; it cannot change what it trains)."""
        changed = resume_changes(checkpoint.config, config)
        if changed:
            text = ", ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in sorted(changed.items()))
            raise ConfigError(
                f"--resume {checkpoint.path} cannot change what the run trains ({text}); only "
                "run-length and logging settings may change (start a new run to change the "
                "rest)"
            )
        if config.train_steps <= checkpoint.step:
            # It would log a second evaluation of the same step into the run's files and
            # say it trained: refuse, naming the settings that do train on.
            raise ConfigError(
                f"--resume {checkpoint.path} is at step {checkpoint.step} already, so "
                f"train_steps={config.train_steps} leaves nothing to train: pass --set "
                f"train_steps=N with N > {checkpoint.step} to train on (rimppl eval "
                "--checkpoint evaluates it as it is)"
            )
        return config

    def load(self, checkpoint: TrainingCheckpoint | str | Path) -> None:
        """Continue from ``checkpoint`` (read already, or a path): weights, EMA, optimizers,
        schedule, this rank's ACT carry, counters and RNG states."""
        from rimppl.checkpoint import set_rng_state

        if not isinstance(checkpoint, TrainingCheckpoint):
            checkpoint = read_checkpoint(checkpoint)
        state, path = checkpoint.state, checkpoint.path
        try:
            self.model.load_state_dict(state["model"])
            if self.ema is not None:
                self.ema.load_state_dict(state["ema"], step=int(state["step"]))
            for opt, s in zip(self.optimizers, state["optimizers"], strict=True):
                opt.load_state_dict(s)
            self.schedule.load_state_dict(state["schedule"])
            carry = {k: v[self.local_rows] for k, v in state["carry"].items()}
            self.carry = ACTCarry.from_state_dict(carry).to(self.device)
            self.step, self.samples = int(state["step"]), int(state["samples"])
            self.elapsed_s = float(state.get("elapsed_s", 0.0))  # older checkpoints: none
            if self.config.value:
                self.value_memory = state["value_memory"][self.local_rows].to(self.device)
                self.value_correct = state["value_correct"][self.local_rows].to(self.device)
            set_rng_state(state["rng"])
        except (KeyError, RuntimeError, ValueError, TypeError) as err:
            raise ConfigError(
                f"{path}: the checkpoint's training state does not fit its config "
                f"({' '.join(str(err).split())[:200]})"
            ) from None

    # ---- the loop ------------------------------------------------------------------------

    def elapsed(self) -> float:
        """Wall-clock seconds of the run so far, earlier sessions (before a resume) included."""
        return self.elapsed_s + time.perf_counter() - self._t0

    def _log_eval(self) -> None:
        t = time.perf_counter()
        res = self.evaluate()
        self.last_eval = res
        record = {"kind": "eval", "step": self.step, "weights": self.eval_weights, **res,
                  "eval_s": time.perf_counter() - t}  # fmt: skip
        self.metrics.log(record)
        if self.progress is not None:
            self.progress.eval(record)

    def _write_run_files(self) -> None:
        from rimppl.files import atomic_write

        atomic_write(self.out_dir / "config.json", (self.config.to_json() + "\n").encode())
        runs_path = self.out_dir / "run.json"
        runs = []
        if self.resume_path is not None and runs_path.exists():
            try:
                runs = json.loads(runs_path.read_text()).get("sessions", [])
            except (ValueError, AttributeError):
                runs = []
        runs.append({**run_info(self.resume_path), "compile": str(self.compile),
                     "bf16": str(self.bf16)})  # fmt: skip
        atomic_write(runs_path, (json.dumps({"sessions": runs}, indent=2) + "\n").encode())

    def fit(self) -> dict:
        main = self.ctx.is_main and self.out_dir is not None
        with RunDir(self.out_dir or ".", overwrite=self.overwrite,
                    resume=self.resume_path is not None, enabled=main):  # fmt: skip
            return self._fit(main)

    def _fit(self, main: bool) -> dict:
        cfg = self.config
        if main:
            self._write_run_files()
        self.metrics = MetricsWriter(
            self.out_dir or ".",
            enabled=main,
            resume_step=self.step if self.resume_path is not None else None,
            tensorboard=cfg.tensorboard,
        )
        headline = getattr(self.task, "headline", "exact")
        self.progress = Progress(cfg.train_steps, self.step, progress=cfg.progress, echo=self.echo,
                                 enabled=self.ctx.is_main, headline=headline)  # fmt: skip
        if self.echo is not None and self.ctx.is_main:
            print(self.header(), file=self.echo, flush=True)
        t0, s0, train_time = time.perf_counter(), self.samples, 0.0
        self._t0 = t0
        first, compile_s = self.step + 1, None
        try:
            while self.step < cfg.train_steps:
                ts = time.perf_counter()
                record = self.train_step()
                train_time += time.perf_counter() - ts
                if self.compiled and self.step == first:  # the first step compiles
                    compile_s = time.perf_counter() - ts
                    if self.echo is not None and self.ctx.is_main:
                        print(f"rimppl train: compiled {self.compiled_graphs()} graphs, first "
                              f"step {compile_s:.1f} s", file=self.echo, flush=True)  # fmt: skip
                self.progress.update(1)
                last = self.step == cfg.train_steps
                if cfg.log_every and (self.step % cfg.log_every == 0 or last):
                    record["elapsed_s"] = self.elapsed()  # cumulative across resumes
                    record["samples_per_s"] = (self.samples - s0) / max(train_time, 1e-9)
                    self.metrics.log(record)
                    self.progress.train(record)
                if cfg.eval_every and self.step % cfg.eval_every == 0:
                    self._log_eval()
                if cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0:
                    if self.out_dir is not None:
                        self.save()
            if self.last_eval is None or (cfg.eval_every and self.step % cfg.eval_every):
                self._log_eval()
            if self.out_dir is not None:
                if not (cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0):
                    self.save()
        finally:
            self.progress.close()
            self.metrics.close()
        summary = {"step": self.step, "samples": self.samples, "task": cfg.task,
                   "weights": self.eval_weights, "eval": self.last_eval,
                   "wall_s": time.perf_counter() - t0, "compile": str(self.compile),
                   "first_step_s": compile_s, "bf16": str(self.bf16)}  # fmt: skip
        if main:
            from rimppl.files import atomic_write

            atomic_write(self.out_dir / "summary.json", json.dumps(summary, indent=2).encode())
        return summary


def train(config: TrainConfig, out_dir=None, *, resume=None, overwrite: bool = False,
          echo=None, origin: str | None = None) -> dict:  # fmt: skip
    """Train (or resume) one run; returns its summary (final held-out eval, steps, time).
    ``echo``: a stream for the start-of-run header and plain log lines (the CLI's stdout);
    ``origin``: where the config came from, for the header."""
    ctx = dist.init_distributed(config.device or None)
    try:
        return Trainer(config, out_dir, resume=resume, ctx=ctx, overwrite=overwrite, echo=echo,
                       origin=origin).fit()  # fmt: skip
    finally:
        dist.cleanup(ctx)


__all__ = [
    "Trainer",
    "TrainingDiverged",
    "train",
]
