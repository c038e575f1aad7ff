"""Training configurations: one flat ``TrainConfig`` and named presets.

Every field may be overridden from the command line (``--set key=value``); ``apply_overrides``
parses the value with the field's type.

Presets:

- ``sudoku-paper``: the TRM paper's Sudoku-Extreme run (MLP-T, D=512, T=3, n=6, N_sup=16,
  global batch 768, lr 1e-4, warmup 2000, wd 1.0, emb lr 1e-4, EMA 0.999). GPU work: about
  50 s per optimizer step at batch 64 fp32 on a 2-core CPU. Set ``data_path`` to Sudoku-Extreme's
  train.csv and ``test_path`` to its test.csv; without them it generates 9x9 puzzles.
- ``sudoku4-cpu``: the CPU preset that learns in minutes on 2 cores. Difficulty: 4x4 Sudoku
  (2x2 boxes), 10 of 16 cells blank, every puzzle with a unique solution, generated on the
  fly and augmented; 512 held-out puzzles (test seed 1234, disjoint from training). Net:
  MLP-T, D=64, 2 layers, 1 puzzle position, T=2, n=2, N_sup=4, batch 64, AdamATan2 lr 1e-3
  (warmup 100), EMA 0.99, fp32, 500 steps. Measured (1 torch thread, a loaded 2-core CPU):
  step 500 after 411 s of training, held-out EMA exact match 99.4% after 4 supervision steps
  (98.8% after 1), blank-cell accuracy 99.6%, all-cell accuracy 99.7%.
- ``sudoku6-cpu``: the harder CPU preset. Difficulty: 6x6 Sudoku (2x3 boxes), 18 of 36
  cells blank, unique solutions, generated on the fly and augmented (no transpose: 2x3 boxes
  are not square); 512 held-out puzzles (test seed 1234, disjoint from training). Net: MLP-T,
  D=96, 2 layers, 1 puzzle position, T=2, n=3, N_sup=6, batch 64, lr 1e-3 (warmup 200),
  EMA 0.995, fp32, 1200 steps. Measured (1 torch thread, a loaded 2-core CPU): step 600
  after 601 s of training (676 s wall with two evaluations), held-out EMA exact match 88.9%
  after 6 supervision steps (74.8% after 1), blank-cell accuracy 96.9%; step 900 after
  1067 s (about 20 minutes wall with three evaluations): 99.4% exact (94.1% after 1 step),
  blank-cell 99.8%. At step 300 the EMA copy still scored 0% (it lags: 0.995^300 = 22%
  weight on the initial weights).
- ``tiny``: seconds; for tests and smoke runs only (it does not learn much).

>>> cfg = apply_overrides(PRESETS["tiny"], ["lr=3e-3", "program=hrm", "compile=true"])
>>> cfg.lr, cfg.program, cfg.compile
(0.003, 'hrm', True)
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, replace

import torch

from rimppl.models.trm import TRMConfig
from rimppl.programs import PROGRAMS
from rimppl.tasks import sudoku as sd

GRIDS = {"4x4": sd.SUDOKU_4, "6x6": sd.SUDOKU_6, "9x9": sd.SUDOKU_9}
HALTING = ("auto", "threshold", "q_learning")


@dataclass(frozen=True)
class TrainConfig:
    # the RIM
    program: str = "trm"  # trm | hrm | rima | rimformer
    reweighter: str | None = None  # None: the program's own (see reasoner.REWEIGHTERS)
    alpha: float = 0.5  # EMA rate (fixed) or initial rate (learnable / gated)
    k: int = 4  # rimformer lookback
    interpreter: str = "unroll"
    # the network (models.trm.TRMConfig)
    dim: int = 512
    layers: int = 2
    heads: int = 8
    expansion: float = 4.0
    mixer: str = "mlp_t"
    pos_encoding: str = "none"
    puzzle_emb_len: int = 16
    cycles: int = 3  # T, the RIM's N recursions
    steps: int = 6  # n, the RIM's T latent updates per recursion
    # the task
    task: str = "sudoku"
    grid: str = "9x9"  # 4x4 | 6x6 | 9x9
    num_blanks: int = 55
    pool: int = 0  # 0: generate every training puzzle; N: sample from N made once
    augment: bool = True
    data_path: str = ""  # Sudoku-Extreme CSV as the training pool
    data_limit: int = 0  # rows to read from data_path (0 = all)
    test_path: str = ""  # Sudoku-Extreme CSV as the test set
    test_size: int = 512
    test_seed: int = 1234
    # deep supervision and ACT
    max_sup_steps: int = 16  # N_sup
    exploration_prob: float = 0.1
    eval_sup_steps: int = 0  # 0: N_sup
    # halting: "threshold" (TRM: halt when q_halt > 0), "q_learning" (HRM: halt when
    # q_halt > q_continue, whose target takes one more no-grad step), "auto" (HRM's for hrm)
    halting: str = "auto"
    # optimisation
    batch_size: int = 768  # global
    optimizer: str = "adam_atan2"  # adam_atan2 | adamw
    lr: float = 1e-4
    warmup: int = 2000
    weight_decay: float = 1.0
    beta1: float = 0.9
    beta2: float = 0.95
    emb_lr: float = 1e-4
    emb_weight_decay: float = 1.0
    ema_rate: float = 0.999  # 0 disables the EMA copy
    # the run
    train_steps: int = 100_000
    seed: int = 0
    eval_every: int = 2000
    eval_batch_size: int = 256
    checkpoint_every: int = 2000
    log_every: int = 50
    device: str = ""  # "" = cuda if available, else cpu
    bf16: str = "auto"  # autocast: auto (on for CUDA with bf16, off on CPU; see trainer.py)
    compile: bool = False  # torch.compile the ReasoningNet(s)
    threads: int = 0  # torch.set_num_threads; 0 leaves torch's default
    progress: bool = True

    @property
    def spec(self) -> sd.SudokuSpec:
        if self.grid not in GRIDS:
            raise ValueError(f"grid must be one of {sorted(GRIDS)}, got {self.grid!r}")
        return GRIDS[self.grid]

    @property
    def q_learning(self) -> bool:
        """Whether halting is HRM's Q-learning (``halting``, resolved for ``program``)."""
        if self.halting not in HALTING:
            raise ValueError(f"halting must be one of {HALTING}, got {self.halting!r}")
        if self.halting == "auto":
            return PROGRAMS.build(self.program).halting == "q_learning"
        return self.halting == "q_learning"

    def net(self) -> TRMConfig:
        spec = self.spec
        return TRMConfig(
            vocab_size=spec.vocab_size,
            seq_len=spec.cells,
            dim=self.dim,
            layers=self.layers,
            expansion=self.expansion,
            heads=self.heads,
            mixer=self.mixer,
            pos_encoding=self.pos_encoding,
            puzzle_emb_len=self.puzzle_emb_len,
        )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


PRESETS: dict[str, TrainConfig] = {
    "sudoku-paper": TrainConfig(),
    "sudoku4-cpu": TrainConfig(
        dim=64,
        heads=4,
        puzzle_emb_len=1,
        cycles=2,
        steps=2,
        grid="4x4",
        num_blanks=10,
        test_size=512,
        max_sup_steps=4,
        batch_size=64,
        lr=1e-3,
        warmup=100,
        weight_decay=0.1,
        emb_lr=1e-3,
        emb_weight_decay=0.1,
        ema_rate=0.99,
        train_steps=500,
        eval_every=250,
        eval_batch_size=512,
        checkpoint_every=250,
        threads=2,
    ),
    "sudoku6-cpu": TrainConfig(
        dim=96,
        heads=4,
        puzzle_emb_len=1,
        cycles=2,
        steps=3,
        grid="6x6",
        num_blanks=18,
        test_size=512,
        max_sup_steps=6,
        batch_size=64,
        lr=1e-3,
        warmup=200,
        weight_decay=0.1,
        emb_lr=1e-3,
        emb_weight_decay=0.1,
        ema_rate=0.995,
        train_steps=1200,
        eval_every=300,
        eval_batch_size=512,
        checkpoint_every=300,
        threads=2,
    ),
    "tiny": TrainConfig(
        dim=16,
        layers=1,
        heads=2,
        expansion=2.0,
        puzzle_emb_len=1,
        cycles=2,
        steps=1,
        grid="4x4",
        num_blanks=4,
        test_size=16,
        max_sup_steps=3,
        batch_size=8,
        lr=3e-3,
        warmup=2,
        weight_decay=0.1,
        emb_lr=1e-3,
        emb_weight_decay=0.1,
        ema_rate=0.9,
        train_steps=6,
        eval_every=3,
        eval_batch_size=16,
        checkpoint_every=3,
        log_every=1,
        threads=1,
        progress=False,
    ),
}


def _parse(value: str, kind):
    """A command-line string as a value of the field's type (bool, int, float or str)."""
    if kind is bool:
        low = value.lower()
        if low not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
            raise ValueError(f"not a boolean: {value!r}")
        return low in ("1", "true", "yes", "on")
    if kind is int:
        return int(float(value)) if "e" in value.lower() else int(value)
    if kind is float:
        return float(value)
    return value


def apply_overrides(config: TrainConfig, overrides: list[str]) -> TrainConfig:
    """``["key=value", ...]`` -> a new config; unknown keys fail with the list of known ones."""
    hints = typing.get_type_hints(TrainConfig)
    changes = {}
    for item in overrides or []:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in hints:
            raise ValueError(
                f"bad override {item!r}: use key=value with a key from "
                f"{sorted(f.name for f in dataclasses.fields(TrainConfig))}"
            )
        kind = hints[key]
        if key == "reweighter":
            changes[key] = None if value.lower() in ("", "none", "default") else value
        else:
            changes[key] = _parse(value, kind)
    return replace(config, **changes)


def resolve_device(config: TrainConfig) -> torch.device:
    if config.device:
        return torch.device(config.device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")
