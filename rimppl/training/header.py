"""The few lines a run prints before its first step: what it trains, on what, and where.

A log should say, without reading the config: the task and its data, where the config came
from (a preset, a config file, a resumed checkpoint), the network and its parameter count,
the device, threads, precision, compile, the steps to run, and the output folder.

>>> print(format_header([("task", "sudoku"), ("parameters", "1,234")]))
rimppl train
  task        sudoku
  parameters  1,234
"""

from __future__ import annotations

import torch


def format_header(rows: list[tuple[str, str]], title: str = "rimppl train") -> str:
    width = max(len(k) for k, _ in rows) + 2
    return "\n".join([title] + [f"  {k:<{width}}{v}" for k, v in rows])


def header_rows(trainer, origin: str | None = None) -> list[tuple[str, str]]:
    """The header of a built :class:`~rimppl.training.trainer.Trainer` (before it trains)."""
    cfg, meta = trainer.config, trainer.meta
    options = ", ".join(f"{k}={v}" for k, v in sorted(cfg.task_options.items()))
    params = sum(p.numel() for p in trainer.model.parameters())
    emb = sum(p.numel() for p in trainer.model.puzzle_embedding_parameters())
    device = str(trainer.device)
    if trainer.ctx.world_size > 1:
        device += f" x {trainer.ctx.world_size} ranks"
    bf16 = trainer.bf16.enabled
    start = f"from step {trainer.step}" if trainer.step else "from scratch"
    rows = [
        ("task", f"{cfg.task}" + (f" ({options})" if options else "")),
        ("data", f"{len(trainer.test):,} held-out rows of {meta.seq_len} tokens "
                 f"(vocabulary {meta.vocab_size}, {_n(meta.num_puzzle_identifiers, 'puzzle id')})"),
        *([("selection", note)] if (note := trainer.task.data_note()) else []),
        ("config", origin or "given by the caller"),
        ("model", f"{cfg.program}, {cfg.mixer} dim {cfg.dim} x {cfg.layers} layers, "
                  f"T={cfg.cycles} n={cfg.latent_steps}, N_sup={cfg.max_sup_steps}"),
        ("parameters", f"{params:,} ({emb:,} in the puzzle embedding)"),
        ("device", f"{device}, {_n(torch.get_num_threads(), 'thread')}"),
        ("precision", ("bf16 autocast, " if bf16 else "float32, bf16 ")
                      + _decided(trainer.bf16, "bf16", cfg.bf16)),
        ("compile", _decided(trainer.compile, "compile", cfg.compile)),
        ("noise", noise_text(cfg)),
        ("steps", f"{cfg.train_steps:,} of batch {cfg.batch_size}, {start}; eval every "
                  f"{cfg.eval_every}, checkpoint every {cfg.checkpoint_every}"),
        ("out", str(trainer.out_dir) if trainer.out_dir is not None else "(no files)"),
    ]  # fmt: skip
    return rows


def noise_text(cfg) -> str:
    """How the run draws its noise (and whether it learns a value), in one phrase."""
    if cfg.trained_with_noise:
        text = "no update noise"  # init_noise alone (noise 0 has no schedule or place)
        if cfg.noise > 0:
            text = f"sigma {cfg.noise} on {cfg.noise_on}, {cfg.noise_schedule}"
        if cfg.noise_schedule == "anneal":
            text += f" to {cfg.noise_end}"
        if cfg.init_noise:
            text += f"; initial states sigma {cfg.init_noise} on {cfg.init_on}"
        text += " (Unroll(draw=True): reparameterised draws)"
    else:
        text = "none (the deterministic reasoner)"
    return text + ("; value head learned" if cfg.value else "")


def _n(count: int, noun: str) -> str:
    return f"{count:,} {noun}{'' if count == 1 else 's'}"


def _decided(decision, key: str, choice) -> str:
    """A Decision and the setting it came from, said once: 'off (bf16=off)', not
    'off (bf16=off) (bf16=off)' when the setting is the whole reason.

    >>> from rimppl.training.compiling import Decision
    >>> _decided(Decision(False, "bf16=off"), "bf16", "off")
    'off (bf16=off)'
    >>> _decided(Decision(False, "auto: fp32 on cpu"), "bf16", "auto")
    'off (auto: fp32 on cpu) (bf16=auto)'
    """
    given = f"{key}={choice}"
    return str(decision) if decision.reason == given else f"{decision} ({given})"
