"""The training configuration: one flat ``TrainConfig`` that names the task and its options.

Every field may be set from the command line (``--set key=value``); task options are set as
``--set task.<option>=value`` and typed by the task's own options dataclass. ``help_text``
lists every key with its type and default (what ``rimppl train --help`` prints). A run's
``config.json`` is ``to_dict()``; ``from_dict`` reads it back (``--config FILE``), refusing
unknown keys.

>>> cfg = apply_overrides(TrainConfig(), ["lr=3e-3", "program=hrm", "task.grid=4x4"])
>>> cfg.lr, cfg.program, cfg.task_options["grid"]
(0.003, 'hrm', '4x4')
>>> apply_overrides(TrainConfig(), ["lr=fast"])
Traceback (most recent call last):
...
rimppl.training.config.ConfigError: --set lr=fast: lr must be a number, got 'fast'
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field, replace
from typing import Any

import torch

from rimppl.errors import RimError
from rimppl.models.reweighters import REWEIGHTERS
from rimppl.models.trm import TRMConfig
from rimppl.programs import PROGRAMS
from rimppl.tasks import TASKS, TaskMeta
from rimppl.tasks.base import TaskError, coerce

HALTING = ("auto", "threshold", "q_learning")
OPTIMIZERS = ("adam_atan2", "adamw")


class ConfigError(RimError, ValueError):
    """A configuration value that cannot be used (the message names the key)."""


@dataclass(frozen=True)
class TrainConfig:
    # the RIM
    program: str = "trm"  # a name from programs.PROGRAMS
    reweighter: str | None = None  # None: the program's own (models.reweighters.REWEIGHTERS)
    alpha: float = 0.5  # EMA rate (fixed) or initial rate (learnable / gated)
    k: int = 4  # lookback window (rimformer)
    interpreter: str = "unroll"
    # the network (models.trm.TRMConfig; vocabulary and length come from the task)
    dim: int = 512
    layers: int = 2
    heads: int = 8
    expansion: float = 4.0
    mixer: str = "mlp_t"  # mlp_t | attention
    pos_encoding: str = "none"  # none | rope
    puzzle_emb_len: int = 16
    sparse_puzzle_emb: bool = False  # sparse SignSGD rows (worth it with many identifiers)
    cycles: int = 3  # T, the RIM's N recursions
    steps: int = 6  # n, the RIM's T latent updates per recursion
    # the task: a name from rimppl.tasks.TASKS and its options (``--set task.<key>=...``)
    task: str = "sudoku"
    task_options: dict = field(default_factory=dict)
    # deep supervision and ACT
    max_sup_steps: int = 16  # N_sup
    exploration_prob: float = 0.1
    eval_sup_steps: int = 0  # 0: N_sup
    # halting: "threshold" (TRM: halt when q_halt > 0), "q_learning" (HRM: halt when
    # q_halt > q_continue, whose target takes one more no-grad step), "auto" (the program's)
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
    ema_warmup: bool = True  # rate min(ema_rate, 1 - (1 + step)^-2/3): no cold start
    # the run
    train_steps: int = 100_000
    seed: int = 0
    eval_every: int = 2000
    eval_batch_size: int = 256
    checkpoint_every: int = 2000
    log_every: int = 50
    device: str = ""  # "" = cuda if available, else cpu
    bf16: str = "auto"  # autocast: auto (measured: rimppl.training.precision) | on | off
    compile: str = "auto"  # torch.compile the networks: auto (long runs) | on | off
    threads: int = 0  # torch.set_num_threads; 0 leaves torch's default
    progress: bool = True
    tensorboard: bool = False  # also write TensorBoard events (the 'tensorboard' extra)

    # -- derived ---------------------------------------------------------------------------
    @property
    def q_learning(self) -> bool:
        """Whether halting is HRM's Q-learning (``halting``, resolved for ``program``)."""
        if self.halting == "auto":
            return PROGRAMS.build(self.program).halting == "q_learning"
        return self.halting == "q_learning"

    def build_task(self):
        """The task this run trains on, rebuilt from its name and options."""
        return TASKS.build(self.task, **self.task_options)

    def net(self, meta: TaskMeta) -> TRMConfig:
        """The network's shape: this config's sizes and the task's vocabulary and length."""
        return TRMConfig(
            vocab_size=meta.vocab_size,
            seq_len=meta.seq_len,
            num_puzzle_identifiers=meta.num_puzzle_identifiers,
            dim=self.dim,
            layers=self.layers,
            expansion=self.expansion,
            heads=self.heads,
            mixer=self.mixer,
            pos_encoding=self.pos_encoding,
            puzzle_emb_len=self.puzzle_emb_len,
            sparse_puzzle_emb=self.sparse_puzzle_emb,
        )

    def validate(self) -> TrainConfig:
        """Fail early, naming the key, on values no run can use; returns self."""
        PROGRAMS.get(self.program)
        if self.reweighter is not None:
            REWEIGHTERS.get(self.reweighter)
        TASKS.get(self.task)
        checks = [
            ("halting", self.halting in HALTING, f"one of {HALTING}"),
            ("optimizer", self.optimizer in OPTIMIZERS, f"one of {OPTIMIZERS}"),
            ("bf16", str(self.bf16).lower() in ("auto", "on", "off", "true", "false", "1", "0"),
             "auto, on or off"),
            ("compile", _is_choice(self.compile), "auto, on or off"),
        ]  # fmt: skip
        for key in ("lr", "emb_lr", "weight_decay", "emb_weight_decay", "alpha", "ema_rate",
                    "beta1", "beta2", "exploration_prob", "expansion"):  # fmt: skip
            v = getattr(self, key)
            checks.append((key, math.isfinite(v), "a finite number"))
        checks += [
            ("lr", self.lr >= 0, ">= 0 (a negative learning rate ascends the loss)"),
            ("emb_lr", self.emb_lr >= 0, ">= 0"),
            ("weight_decay", self.weight_decay >= 0, ">= 0"),
            ("emb_weight_decay", self.emb_weight_decay >= 0, ">= 0"),
            ("ema_rate", 0 <= self.ema_rate < 1, "in [0, 1)"),
            ("alpha", 0 < self.alpha < 1, "in (0, 1)"),
            ("beta1", 0 <= self.beta1 < 1, "in [0, 1)"),
            ("beta2", 0 <= self.beta2 < 1, "in [0, 1)"),
            ("exploration_prob", 0 <= self.exploration_prob <= 1, "in [0, 1]"),
        ]
        for key in ("dim", "layers", "heads", "cycles", "steps", "max_sup_steps", "batch_size",
                    "train_steps", "eval_batch_size", "k", "puzzle_emb_len"):  # fmt: skip
            checks.append((key, getattr(self, key) >= 1, ">= 1"))
        for key in ("warmup", "eval_every", "checkpoint_every", "log_every", "eval_sup_steps",
                    "threads", "seed"):  # fmt: skip
            checks.append((key, getattr(self, key) >= 0, ">= 0"))
        for key, ok, want in checks:
            if not ok:
                raise ConfigError(f"{key}={getattr(self, key)!r}: must be {want}")
        return self

    # -- (de)serialisation ---------------------------------------------------------------
    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict, where: str = "config") -> TrainConfig:
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: a config is a JSON object of fields, got {type(d)}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown config key(s) {unknown}; see rimppl train --help")
        hints = typing.get_type_hints(cls)
        values = {}
        for key, value in d.items():
            if key == "task_options":
                if not isinstance(value, dict):
                    raise ConfigError(f"{where}: task_options must be an object")
                values[key] = dict(value)
            elif key == "compile" and isinstance(value, bool):
                values[key] = "on" if value else "off"  # configs before compile=auto|on|off
            else:
                values[key] = _typed(key, value, hints[key], where)
        return cls(**values)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=False)


def _is_choice(value: Any) -> bool:
    from rimppl.training.compiling import parse_choice

    try:
        parse_choice(value)
    except ConfigError:
        return False
    return True


def _typed(key: str, value: Any, kind: Any, where: str) -> Any:
    try:
        return coerce(value, kind, key)
    except TaskError as err:
        raise ConfigError(f"{where}: {err}") from None


def apply_overrides(config: TrainConfig, overrides: list[str] | None) -> TrainConfig:
    """``["key=value", "task.key=value", ...]`` -> a new config, every value parsed with its
    field's type; unknown keys fail with the list of known ones."""
    hints = typing.get_type_hints(TrainConfig)
    changes: dict[str, Any] = {}
    task_changes: dict[str, Any] = {}
    for item in overrides or []:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: use key=value (rimppl train --help lists keys)")
        if key.startswith("task."):
            task_changes[key[5:]] = value
            continue
        if key not in hints or key == "task_options":
            keys = sorted(set(hints) - {"task_options"})
            raise ConfigError(f"--set {item}: unknown key {key!r}; keys: {keys} and task.<option>")
        if key == "reweighter" and value.lower() in ("", "none", "default"):
            changes[key] = None
            continue
        changes[key] = _typed(key, value, hints[key], f"--set {item}")
    if "task" in changes and changes["task"] != config.task:
        changes["task_options"] = {}  # another task: the old task's options do not apply
    config = replace(config, **changes)
    if task_changes:
        options_cls = TASKS.get(config.task).Options
        field_hints = typing.get_type_hints(options_cls)
        merged = dict(config.task_options)
        for key, value in task_changes.items():
            if key not in field_hints:
                raise ConfigError(
                    f"--set task.{key}: task {config.task!r} has no option {key!r}; its options: "
                    f"{sorted(field_hints)}"
                )
            merged[key] = _typed(f"task.{key}", value, field_hints[key], f"--set task.{key}")
        config = replace(config, task_options=merged)
    return config


def help_text() -> str:
    """Every ``--set`` key with its type and default, and each task's options."""
    hints = typing.get_type_hints(TrainConfig)
    lines = ["configuration keys (--set key=value):"]
    for f in dataclasses.fields(TrainConfig):
        if f.name == "task_options":
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        lines.append(f"  {f.name} ({_type_name(hints[f.name])}, default {default!r})")
    lines.append("task options (--set task.<key>=value), per task:")
    for name in TASKS.names():
        try:
            options = TASKS.get(name).Options
        except ImportError as err:  # an optional task module that cannot import
            lines.append(f"  {name}: unavailable ({err})")
            continue
        opt_hints = typing.get_type_hints(options)
        parts = [
            f"{f.name} ({_type_name(opt_hints[f.name])}, {f.default!r})"
            for f in dataclasses.fields(options)
        ]
        lines.append(f"  {name}: " + ", ".join(parts))
    return "\n".join(lines)


def _type_name(kind: Any) -> str:
    if isinstance(kind, type):
        return kind.__name__
    return str(kind).replace("typing.", "")


# Settings a resumed run may change: how long it runs and how it is observed. Everything else
# (model, task, optimiser, seed) defines what is trained and is refused if it differs.
RESUMABLE_KEYS = (
    "train_steps", "eval_every", "checkpoint_every", "log_every", "progress", "threads",
    "device", "eval_batch_size", "tensorboard", "compile",
)  # fmt: skip


def resume_changes(saved: TrainConfig, asked: TrainConfig) -> dict[str, tuple[Any, Any]]:
    """{key: (saved, asked)} for every key a resume may not change but ``asked`` changes."""
    a, b = saved.to_dict(), asked.to_dict()
    return {k: (a[k], b[k]) for k in a if k not in RESUMABLE_KEYS and a[k] != b[k]}


def resolve_device(config: TrainConfig) -> torch.device:
    if config.device:
        return torch.device(config.device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")
