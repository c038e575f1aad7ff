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
import typing
from dataclasses import dataclass, field, replace
from typing import Any

import torch

from rimppl import settings
from rimppl.errors import RimError
from rimppl.models.proposals import NOISE_PLACES
from rimppl.models.reweighters import REWEIGHTERS, needs_history
from rimppl.models.trm import TRMConfig
from rimppl.programs import PROGRAMS
from rimppl.settings import setting
from rimppl.tasks import TASKS, TaskMeta
from rimppl.tasks.base import TaskError, coerce

HALTING = ("auto", "threshold", "q_learning")
NOISE_SCHEDULES = ("fixed", "anneal", "learned")
OPTIMIZERS = ("adam_atan2", "adamw")
COMPILE = ("auto", "on", "off")


class ConfigError(RimError, ValueError):
    """A configuration value that cannot be used (the message names the key)."""


def _int(default: int, low: int, help: str) -> Any:
    return setting(default, low=low, help=help)


def _unit(default: float, help: str, *, low_open: bool = False, high_open: bool = True) -> Any:
    return setting(default, low=0.0, high=1.0, low_open=low_open, high_open=high_open, help=help)


@dataclass(frozen=True)
class TrainConfig:
    """A training run. Each field's type, bounds and help are written once, here
    (:mod:`rimppl.settings`); :meth:`validate` checks them and what spans fields.

    The compute of one episode, in the paper's and the reference code's names: ``cycles`` is
    T (the reference's H_cycles), the recursions per supervision step; ``latent_steps`` is n
    (L_cycles), the latent updates per recursion; ``max_sup_steps`` is N_sup, the supervision
    steps. (``train_steps`` counts optimizer steps.)
    """

    # the RIM
    program: str = setting("trm", help="a name from programs.PROGRAMS")
    reweighter: str | None = setting(
        None, help="None: the program's own (models.reweighters.REWEIGHTERS)"
    )
    alpha: float = _unit(0.5, "EMA rate (fixed) or initial rate (learnable / gated)",
                         low_open=True)  # fmt: skip
    k: int = _int(4, 1, "lookback window (rimformer)")
    # the network (models.trm.TRMConfig; vocabulary and length come from the task)
    dim: int = _int(512, 1, "width")
    layers: int = _int(2, 1, "blocks of the reasoning net")
    heads: int = _int(8, 1, "attention heads")
    expansion: float = setting(4.0, low=0.0, low_open=True, help="MLP expansion factor")
    mixer: str = setting("mlp_t", help="mlp_t | attention")
    pos_encoding: str = setting("none", help="none | rope")
    puzzle_emb_len: int = _int(16, 1, "puzzle-embedding positions")
    sparse_puzzle_emb: bool = setting(
        False, help="sparse SignSGD rows (worth it with many identifiers)"
    )
    cycles: int = _int(3, 1, "T (the reference's H_cycles): recursions per supervision step")
    latent_steps: int = _int(6, 1, "n (the reference's L_cycles): latent updates per recursion")
    # the task: a name from rimppl.tasks.TASKS and its options (``--set task.<key>=...``)
    task: str = setting("sudoku", help="a name from rimppl.tasks.TASKS")
    task_options: dict = field(default_factory=dict)
    # deep supervision and ACT
    max_sup_steps: int = _int(16, 1, "N_sup: supervision steps")
    exploration_prob: float = _unit(0.1, "ACT exploration probability", high_open=False)
    eval_sup_steps: int = _int(0, 0, "supervision steps at evaluation (0: N_sup)")
    # halting: "threshold" (TRM: halt when q_halt > 0), "q_learning" (HRM: halt when
    # q_halt > q_continue, whose target takes one more no-grad step), "auto" (the program's)
    halting: str = setting("auto", choices=HALTING, help="threshold (TRM), q_learning (HRM), "
                                                         "auto (the program's)")  # fmt: skip
    # training as a stochastic program: the updates are SMC's Gaussian proposals, drawn with
    # reparameterised noise (Unroll(draw=True)); noise 0 and init_noise 0: the deterministic
    # reasoner, computed exactly as without these fields
    noise: float = setting(0.0, low=0.0, help="sigma of the Gaussian proposals around f's "
                           "outputs during training (0: deterministic)")  # fmt: skip
    noise_on: str = setting("both", choices=NOISE_PLACES, help="which updates get the training "
                            "noise: latent (z), solution (y), or both")  # fmt: skip
    init_noise: float = setting(0.0, low=0.0, help="sigma around the initial states of each "
                                "new row during training (0: none)")  # fmt: skip
    init_on: str = setting("latent", choices=NOISE_PLACES, help="which initial state gets "
                           "init_noise: latent (z0), solution (y0), or both")  # fmt: skip
    noise_schedule: str = setting("fixed", choices=NOISE_SCHEDULES, help="fixed; anneal "
                                  "(linearly from noise at the first step to noise_end at the "
                                  "last); learned (a per-row head multiplies sigma: "
                                  "models.proposals.LearnedScale)")  # fmt: skip
    noise_end: float = setting(0.0, low=0.0, help="sigma at the last step (noise_schedule "
                               "anneal; init_noise scales alike)")  # fmt: skip
    value: bool = setting(False, help="learn a value head: whether the trajectory's final "
                          "answer will be exactly right (SMC's --weight value)")  # fmt: skip
    # optimisation
    batch_size: int = _int(768, 1, "global batch size")
    optimizer: str = setting("adam_atan2", choices=OPTIMIZERS, help="the optimizer")
    lr: float = setting(1e-4, low=0.0, help="learning rate (< 0 would ascend the loss)")
    warmup: int = _int(2000, 0, "learning-rate warmup steps")
    weight_decay: float = setting(1.0, low=0.0, help="weight decay")
    beta1: float = _unit(0.9, "Adam beta1")
    beta2: float = _unit(0.95, "Adam beta2")
    emb_lr: float = setting(1e-4, low=0.0, help="puzzle-embedding learning rate")
    emb_weight_decay: float = setting(1.0, low=0.0, help="puzzle-embedding weight decay")
    ema_rate: float = _unit(0.999, "EMA rate of the weights (0 disables the EMA copy)")
    ema_warmup: bool = setting(True, help="rate min(ema_rate, 1 - (1 + step)^-2/3): no cold start")
    # the run
    train_steps: int = _int(100_000, 1, "optimizer steps")
    seed: int = _int(0, 0, "the run's seed")
    eval_every: int = _int(2000, 0, "optimizer steps between evaluations (0: at the end)")
    eval_batch_size: int = _int(256, 1, "rows per evaluation forward pass")
    checkpoint_every: int = _int(2000, 0, "optimizer steps between checkpoints")
    log_every: int = _int(50, 0, "optimizer steps between log lines")
    device: str = setting("", help="cpu, cuda, cuda:1, ... ('': cuda if available, else cpu)")
    bf16: str = setting("auto", help="autocast: auto (bf16 only where the hardware computes it "
                                     "fast: rimppl.training.precision) | on | off")  # fmt: skip
    compile: str = setting("auto", choices=COMPILE, help="torch.compile the networks: auto "
                           "(when the run is long enough to repay it) | on | off")  # fmt: skip
    threads: int = _int(0, 0, "torch threads (0: torch's default)")
    progress: bool = setting(True, help="a progress bar")
    tensorboard: bool = setting(
        False, help="also write TensorBoard events (the 'tensorboard' extra)"
    )

    # -- derived ---------------------------------------------------------------------------
    @property
    def q_learning(self) -> bool:
        """Whether halting is HRM's Q-learning (``halting``, resolved for ``program``)."""
        if self.halting == "auto":
            return PROGRAMS.build(self.program).halting == "q_learning"
        return self.halting == "q_learning"

    def test_time(self, sup_steps: int | None = None, cycles: int | None = None,
                  latent_steps: int | None = None) -> tuple[int, int, int]:  # fmt: skip
        """(N_sup, T, n) of an evaluation: the given ones, None meaning this run's own
        (``eval_sup_steps``, 0 meaning ``max_sup_steps``): the one place these defaults are
        resolved."""
        if sup_steps is None:
            sup_steps = self.eval_sup_steps or self.max_sup_steps
        return (sup_steps, self.cycles if cycles is None else cycles,
                self.latent_steps if latent_steps is None else latent_steps)  # fmt: skip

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
            value_head=self.value,
        )

    def validate(self) -> TrainConfig:
        """Fail early, naming the key, on values no run can use; returns self."""
        PROGRAMS.get(self.program)
        if self.reweighter is not None:
            REWEIGHTERS.get(self.reweighter)
            self._check_pairing()
        TASKS.get(self.task)
        settings.validate(self, error=lambda key, problem: ConfigError(f"{key}: {problem}"))
        if str(self.bf16).lower() not in ("auto", "on", "off", "true", "false", "1", "0"):
            raise ConfigError(f"bf16: {self.bf16!r} is not one of auto, on, off")
        self._check_network()
        self._check_noise()
        return self

    @property
    def trained_with_noise(self) -> bool:
        """Whether training drew noise (the updates or the initial states)."""
        return self.noise > 0 or self.init_noise > 0

    @property
    def final_noise(self) -> float:
        """The update sigma of the last training step (noise_end when annealed)."""
        return self.noise * self.noise_factor(self.train_steps) if self.noise > 0 else 0.0

    def noise_factor(self, step: int) -> float:
        """The factor on every training sigma at optimizer step ``step`` (1-based): 1, or
        under ``anneal`` linear from 1 at step 1 to noise_end / noise at train_steps (>= 2:
        validate refuses anneal over one step).

        >>> c = TrainConfig(noise=0.4, noise_schedule="anneal", noise_end=0.1, train_steps=2)
        >>> [round(c.noise * c.noise_factor(s), 6) for s in (1, 2)], c.final_noise
        ([0.4, 0.1], 0.1)
        """
        if self.noise_schedule != "anneal":
            return 1.0
        end = self.noise_end / self.noise
        frac = (step - 1) / max(self.train_steps - 1, 1)
        return 1.0 + (end - 1.0) * min(max(frac, 0.0), 1.0)

    def _check_noise(self) -> None:
        """Noise options that would do nothing (or cannot work) are refused by name."""
        if self.noise_schedule != "fixed" and not self.noise > 0:
            raise ConfigError(
                f"noise_schedule: {self.noise_schedule} acts on the update noise: set noise > 0 "
                "(e.g. noise=0.3)"
            )
        if self.noise_on != "both" and not self.noise > 0:
            raise ConfigError(f"noise_on: {self.noise_on} places the update noise, and noise is "
                              "0: set noise > 0 (e.g. noise=0.3), or drop noise_on")  # fmt: skip
        if self.init_on != "latent" and not self.init_noise > 0:
            raise ConfigError(f"init_on: {self.init_on} places init_noise, which is 0: set "
                              "init_noise > 0 (e.g. init_noise=0.3), or drop init_on")  # fmt: skip
        if self.noise_schedule == "anneal" and self.train_steps < 2:
            # one step cannot be both the first (noise) and the last (noise_end)
            raise ConfigError("noise_schedule: anneal goes from noise at the first step to "
                              "noise_end at the last, and train_steps=1 is one step: set "
                              "train_steps >= 2, or noise_schedule=fixed")  # fmt: skip
        if self.noise_schedule != "anneal" and self.noise_end != 0:
            raise ConfigError("noise_end: acts only with noise_schedule=anneal: set that, or "
                              "drop noise_end")  # fmt: skip

    def _check_network(self) -> None:
        """The network's own rules (RoPE needs attention, heads divide dim, ...), checked on
        this config's sizes before any data is built: a mistake is one line naming the keys."""
        try:
            self.net(TaskMeta(vocab_size=2, seq_len=1, num_puzzle_identifiers=1))
        except ValueError as err:
            raise ConfigError(
                f"mixer={self.mixer!r}, pos_encoding={self.pos_encoding!r}, dim={self.dim}, "
                f"heads={self.heads}: {err}"
            ) from None

    def _check_pairing(self) -> None:
        """A reweighter that weighs against a history needs a program that keeps one."""
        if not needs_history(self.reweighter) or PROGRAMS.build(self.program).history:
            return
        keep = [n for n in PROGRAMS.names() if PROGRAMS.build(n).history]
        plain = [n for n in REWEIGHTERS.names() if not needs_history(n)]
        raise ConfigError(
            f"reweighter={self.reweighter!r} weighs against a history that program "
            f"{self.program!r} does not keep: programs {keep} take every reweighter, the others "
            f"take {plain} (pick one, or --program {keep[0]})"
        )

    # -- (de)serialisation ---------------------------------------------------------------
    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict, where: str = "config") -> TrainConfig:
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: a config is a JSON object of fields, got {type(d)}")
        if d.get("interpreter") == "unroll":
            # Configs written before the key was dropped hold it; training only ever ran
            # under unroll (other interpreters are rimppl eval's), so it carries nothing.
            d = {k: v for k, v in d.items() if k != "interpreter"}
        if "steps" in d and "latent_steps" not in d:
            # Configs written before the rename call n (latent updates) "steps".
            d = {("latent_steps" if k == "steps" else k): v for k, v in d.items()}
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
    given: dict[str, str] = {}
    for item in overrides or []:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: use key=value (rimppl train --help lists keys)")
        if given.setdefault(key, value) != value:  # not silently the last of two values
            raise ConfigError(
                f"--set {key} is given twice ({given[key]}, then {value}): give each key once"
            )
        if key.startswith("task."):
            task_changes[key[5:]] = value
            continue
        if key == "steps":
            raise ConfigError(
                f"--set {item}: 'steps' is now latent_steps (n, latent updates per recursion): "
                f"--set latent_steps={value} (optimizer steps: train_steps)"
            )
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
    lines = [
        "configuration keys (--set key=value); one episode's compute, in the paper's (and the "
        "reference's) names: max_sup_steps = N_sup, cycles = T (H_cycles), latent_steps = n "
        "(L_cycles):"
    ]
    described = settings.specs(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        if f.name == "task_options":
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        spec = described[f.name][0]
        bounds = f", {spec.bounds()}" if spec.bounds() else ""
        choices = f", one of {', '.join(spec.options())}" if spec.choices is not None else ""
        lines.append(f"  {f.name} ({_type_name(hints[f.name])}, default {default!r}{bounds}"
                     f"{choices}): {spec.help}")  # fmt: skip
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
