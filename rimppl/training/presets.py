"""Named training presets, each written as its differences from a base preset.

``PRESETS.build(name)`` gives a ``TrainConfig``; ``preset_task(name)`` the task it trains;
``default_preset(task)`` the preset ``rimppl train --task T`` uses when no ``--preset`` is
given. What the presets cost and reach is measured elsewhere: the README's preset notes and
``benchmarks/`` (preset_throughput.py, variant_quality.py, maze_generation.py, ...).

- ``paper``: the TRM paper's shared settings (D=512, 2 layers, 16 puzzle positions, N_sup=16,
  global batch 768, AdamATan2 lr 1e-4, warmup 2000, wd 1.0, EMA 0.999 without warm-up).
- ``sudoku-paper``: Sudoku-Extreme as the paper trains it (MLP-T, T=3, n=6). GPU work. Set
  ``task.data_path`` to Sudoku-Extreme's train.csv and ``task.test_path`` to its test.csv;
  without them it generates 9x9 puzzles with 55 blanks.
- ``sudoku4-cpu``: a CPU preset that learns: 4x4 Sudoku, 10 of 16 cells blank, unique
  solutions, generated on the fly and augmented; MLP-T D=64, T=2, n=2, N_sup=4, batch 64,
  lr 1e-3, EMA 0.99 with warm-up, 500 steps.
- ``sudoku6-cpu``: 6x6 Sudoku (2x3 boxes), 18 of 36 blank; MLP-T D=96, T=2, n=3, N_sup=6,
  batch 64, lr 1e-3, EMA 0.995 with warm-up, 1200 steps.
- ``tiny``: seconds; for tests and smoke runs only (it does not learn much).
- ``maze-paper``: Maze-Hard as TRM trains it: 30x30 mazes whose shortest path exceeds 110
  moves, 1000 train / 1000 test, attention with RoPE, T=3, n=4. GPU work (set
  ``task.data_dir`` to a folder from ``rimppl data maze`` or the published CSVs; otherwise the
  data is generated once and cached).
- ``maze-cpu``: an 8x8 proxy whose shortest paths exceed 18 moves (rare among random 8x8
  mazes), 30,000 train (generated once and cached) / 500 test; MLP-T D=64, T=2, n=2, N_sup=4,
  batch 64, lr 2e-3, warm-up 200, 3000 steps.
- ``arc1-paper`` / ``arc2-paper``: ARC-AGI-1 / ARC-AGI-2 as TRM trains them (attention with
  RoPE, T=3, n=4, 1000 augmentations per puzzle, one puzzle identifier per augmented puzzle
  trained by sparse SignSGD at lr 1e-2, wd 0.1). GPU work.
- ``arc-cpu``: the ARC-AGI-1 pipeline end to end on a CPU: the tasks whose grids fit 10x10
  on a 10x10 canvas, 16 augmentations per puzzle; attention D=64, T=2, n=2, N_sup=4.

>>> [n for n in PRESETS.names() if n.startswith("sudoku")]
['sudoku-paper', 'sudoku4-cpu', 'sudoku6-cpu']
>>> cfg = PRESETS.build("sudoku4-cpu")
>>> cfg.task, cfg.task_options["grid"], cfg.dim, preset_task("sudoku4-cpu")
('sudoku', '4x4', 64, 'sudoku')
>>> default_preset("sudoku")
'sudoku6-cpu'
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from rimppl.registry import Registry
from rimppl.training.config import ConfigError, TrainConfig

PRESETS = Registry("preset")
_BASES: dict[str, str | None] = {}
_DEFAULT_FOR_TASK: dict[str, str] = {}


def preset(name: str, base: str | None, help: str, *, default_for: str = "", **diff: Any) -> None:
    """Register ``name`` = preset ``base`` (or ``TrainConfig()``) with ``diff`` applied.

    ``task_options`` in ``diff`` are merged into the base's (a dict is replaced only where a
    key is named); ``default_for``: the task this preset is the default of.
    """

    def build() -> TrainConfig:
        config = PRESETS.build(base) if base else TrainConfig()
        changes = dict(diff)
        if "task_options" in changes:
            same_task = changes.get("task", config.task) == config.task
            inherited = config.task_options if same_task else {}
            changes["task_options"] = {**inherited, **changes["task_options"]}
        return replace(config, **changes)

    PRESETS.register(name, build, help=help)
    _BASES[name] = base
    if default_for:
        _DEFAULT_FOR_TASK[default_for] = name


def preset_task(name: str) -> str:
    return PRESETS.build(name).task


def default_preset(task: str) -> str:
    if task not in _DEFAULT_FOR_TASK:
        raise ConfigError(
            f"task {task!r} has no default preset; pass --preset (presets: {PRESETS.names()})"
        )
    return _DEFAULT_FOR_TASK[task]


preset("paper", None, "the TRM paper's shared settings", ema_warmup=False)
preset(
    "sudoku-paper",
    "paper",
    "Sudoku-Extreme as in the TRM paper (MLP-T, T=3, n=6)",
    task="sudoku",
    task_options={"grid": "9x9", "num_blanks": 55},
)
_CPU = dict(
    heads=4,
    puzzle_emb_len=1,
    batch_size=64,
    lr=1e-3,
    weight_decay=0.1,
    emb_lr=1e-3,
    emb_weight_decay=0.1,
    ema_warmup=True,
    # One thread: with other work on the cores, torch's spinning worker threads can make a
    # step 20x slower (measured: 0.2 s with 1 thread, 4.4 s with 2, on a loaded 2-core CPU);
    # on an idle machine pass --threads 2.
    threads=1,
)
preset(
    "sudoku4-cpu",
    "sudoku-paper",
    "4x4 Sudoku, 10 of 16 blank, for a CPU",
    **_CPU,
    dim=64,
    cycles=2,
    latent_steps=2,
    task_options={"grid": "4x4", "num_blanks": 10, "test_size": 512},
    max_sup_steps=4,
    warmup=100,
    ema_rate=0.99,
    train_steps=500,
    eval_every=250,
    eval_batch_size=512,
    checkpoint_every=250,
)
preset(
    "sudoku6-cpu",
    "sudoku-paper",
    "6x6 Sudoku, 18 of 36 blank, for a CPU",
    default_for="sudoku",
    **_CPU,
    dim=96,
    cycles=2,
    latent_steps=3,
    task_options={"grid": "6x6", "num_blanks": 18, "test_size": 512},
    max_sup_steps=6,
    warmup=200,
    ema_rate=0.995,
    train_steps=1200,
    eval_every=300,
    eval_batch_size=512,
    checkpoint_every=300,
)
preset(
    "tiny",
    "sudoku4-cpu",
    "seconds; tests and smoke runs",
    dim=16,
    layers=1,
    heads=2,
    expansion=2.0,
    latent_steps=1,
    task_options={"num_blanks": 4, "test_size": 16},
    max_sup_steps=3,
    batch_size=8,
    lr=3e-3,
    warmup=2,
    ema_rate=0.9,
    train_steps=6,
    eval_every=3,
    eval_batch_size=16,
    checkpoint_every=3,
    log_every=1,
    threads=1,
    progress=False,
)
preset(
    "arc1-paper",
    "paper",
    "ARC-AGI-1 as in the TRM paper (attention, T=3, n=4, 1000 augmentations)",
    task="arc",
    task_options={"version": "arc1", "num_aug": 1000},
    mixer="attention",
    pos_encoding="rope",
    cycles=3,
    latent_steps=4,
    emb_lr=1e-2,
    weight_decay=0.1,
    emb_weight_decay=0.1,
    sparse_puzzle_emb=True,
)
preset(
    "arc2-paper",
    "arc1-paper",
    "ARC-AGI-2 as in the TRM paper",
    task_options={"version": "arc2"},
)
preset(
    "arc-cpu",
    "arc1-paper",
    "ARC-AGI-1, tasks that fit 10x10, 16 augmentations, for a CPU",
    default_for="arc",
    **{**_CPU, "emb_lr": 1e-2, "puzzle_emb_len": 4},
    dim=64,
    cycles=2,
    latent_steps=2,
    task_options={"canvas": 10, "num_aug": 16},
    max_sup_steps=4,
    warmup=100,
    ema_rate=0.99,
    train_steps=600,
    eval_every=200,
    eval_batch_size=256,
    checkpoint_every=200,
)
preset(
    "maze-paper",
    "paper",
    "Maze-Hard 30x30 as in the TRM paper (attention, T=3, n=4)",
    task="maze",
    task_options={"size": 30, "min_path": 110, "train_size": 1000, "test_size": 1000},
    mixer="attention",
    pos_encoding="rope",
    cycles=3,
    latent_steps=4,
)
# maze-cpu until issue 16 was attention with RoPE on 2000 training mazes, lr 1e-3, 1500 steps:
# TRM reached 2.5 +- 1.6% exact after 900 steps and 11.4% after 1200, too little to compare
# variants. Changed, by measurement (README, Benchmarks): MLP-T instead of attention (a fixed
# 8x8 board of 64 tokens; at step 500, 2.4% exact and 0.898 cell accuracy where attention had
# 0% and 0.840, at about the same CPU time per step); 30,000 training mazes instead of 2000
# (3000 steps of batch 64 see each about 6 times; 1500 steps saw each of the 2000 48 times);
# lr 2e-3 with warm-up 200; 3000 steps, where TRM is near 90% exact and still short of its
# plateau, so variants can differ both ways. The hardness filter (paths > 18) and the 500 test
# mazes stay.
preset(
    "maze-cpu",
    "maze-paper",
    "8x8 Maze proxy (paths > 18 moves), MLP-T, 30,000 training mazes, for a CPU",
    default_for="maze",
    **{**_CPU, "lr": 2e-3, "emb_lr": 2e-3},
    dim=64,
    mixer="mlp_t",
    pos_encoding="none",
    cycles=2,
    latent_steps=2,
    task_options={"size": 8, "min_path": 18, "train_size": 30000, "test_size": 500},
    max_sup_steps=4,
    warmup=200,
    ema_rate=0.99,
    train_steps=3000,
    eval_every=500,
    eval_batch_size=250,
    checkpoint_every=500,
)
