"""A trained reasoner: the checkpoint format, the Reasoner a config describes, and loading it.

``rimppl train`` writes one ``checkpoint.safetensors`` (:mod:`rimppl.checkpoint`). Its state
holds ``format`` (:data:`FORMAT`), the run's ``config`` as JSON, ``step``, the ``model`` and
``ema`` weights and the rest of the training state (optimizers, schedule, ACT carry, RNG
states); its metadata repeats ``format``, ``step``, ``program`` and ``task``, readable
without the tensors. Older formats (``rimppl-train-1``: the Sudoku options at the top level
of the config) are migrated on reading.

Everything that uses a trained run reads it here, once: training's ``--resume``
(:func:`read_checkpoint`), ``rimppl eval`` and its particles, and the benchmarks
(:func:`load_trained`). Every way a file can fail to be a checkpoint of this rimppl is one
:class:`~rimppl.checkpoint.CheckpointError` naming the file, the problem and the fix.

>>> import tempfile
>>> from dataclasses import replace
>>> from rimppl.training.presets import PRESETS
>>> from rimppl.training.trainer import Trainer
>>> out = tempfile.mkdtemp()
>>> cfg = replace(PRESETS.build("tiny"), train_steps=1, eval_every=0, progress=False)
>>> _ = Trainer(cfg, out).fit()
>>> trained = load_trained(f"{out}/checkpoint.safetensors", ["task.test_size=3"])
>>> trained.step, trained.config.program, len(trained.task.test_split())
(1, 'trm', 3)
>>> type(trained.reasoner("ema")).__name__
'Reasoner'
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

from rimppl.checkpoint import CheckpointError, CorruptCheckpointError
from rimppl.tasks import TASKS, Task, TaskMeta
from rimppl.training.config import ConfigError, TrainConfig, apply_overrides
from rimppl.training.reasoner import Reasoner

CHECKPOINT_NAME = "checkpoint.safetensors"
FORMAT = "rimppl-train-4"
_OLD_FORMATS = ("rimppl-train-1", "rimppl-train-2", "rimppl-train-3")
_BEFORE_HOLDOUT = ("rimppl-train-1", "rimppl-train-2")
# rimppl-train-1 configs held the Sudoku options at the top level; rimppl-train-2 and older
# predate the held-out rules of generated tasks (their task options gain the task's
# options_before_holdout, so they keep the stream and split they had); rimppl-train-3 and
# older predate training under noise and the value head (they trained deterministically,
# without one: noise 0, value false).
_BEFORE_NOISE = {"noise": 0.0, "init_noise": 0.0, "noise_schedule": "fixed", "value": False}
_V1_TASK_KEYS = (
    "grid",
    "num_blanks",
    "pool",
    "augment",
    "data_path",
    "data_limit",
    "test_path",
    "test_size",
    "test_seed",
)
_FIX = "pass a checkpoint that rimppl train wrote"


def build_reasoner(config: TrainConfig, meta: TaskMeta | None = None) -> Reasoner:
    """The Reasoner a config describes, shaped for its task (``meta``, or the task's own)."""
    meta = meta or config.build_task().meta
    return Reasoner(
        config.program,
        config.net(meta),
        cycles=config.cycles,
        steps=config.latent_steps,
        reweighter=config.reweighter,
        alpha=config.alpha,
        k=config.k,
        noise=config.noise,
        noise_on=config.noise_on,
        init_noise=config.init_noise,
        init_on=config.init_on,
        learned_scale=config.noise_schedule == "learned",
    )


def config_from_checkpoint(state: dict, where: str) -> TrainConfig:
    """The TrainConfig a training checkpoint's state records (older formats migrated)."""
    fmt = state.get("format")
    if fmt not in (FORMAT, *_OLD_FORMATS):
        raise ConfigError(
            f"{where} is not a rimppl training checkpoint (format {fmt!r}, expected {FORMAT!r})"
        )
    try:
        d = json.loads(state["config"])
    except (KeyError, TypeError, ValueError):
        raise ConfigError(f"{where}: the checkpoint holds no readable config") from None
    if fmt == "rimppl-train-1" and isinstance(d, dict):
        d = dict(d)
        d["task_options"] = {k: d.pop(k) for k in _V1_TASK_KEYS if k in d}
    if fmt in _OLD_FORMATS and isinstance(d, dict):
        d = {**_BEFORE_NOISE, **d}
    if (
        fmt in _BEFORE_HOLDOUT
        and isinstance(d, dict)
        and isinstance(d.get("task_options", {}), dict)
    ):
        name = d.get("task", TrainConfig.task)
        before = TASKS.get(name).options_before_holdout if name in TASKS else {}
        d = {**d, "task_options": {**before, **d.get("task_options", {})}}
    return TrainConfig.from_dict(d, where)


def check_meta(meta: dict, state: dict, config: TrainConfig, where: str) -> None:
    """The metadata agrees with the state: a known format, the config's task and program.

    A file whose header was edited (or spliced from two runs) would otherwise run one task's
    network on another task with the same vocabulary and length.
    """
    fmt = meta.get("format")
    if fmt is not None and fmt not in (FORMAT, *_OLD_FORMATS):
        raise CheckpointError(
            f"{where}: checkpoint metadata format {fmt!r} is not one this rimppl reads "
            f"({', '.join((FORMAT, *_OLD_FORMATS))}): evaluate it with the rimppl that wrote it"
        )
    if fmt is not None and fmt != state.get("format"):
        raise CheckpointError(
            f"{where}: the metadata says format {fmt!r} but the state says "
            f"{state.get('format')!r}: the file was altered; {_FIX}"
        )
    for key in ("task", "program"):
        said = meta.get(key)
        if said is not None and said != getattr(config, key):
            raise CheckpointError(
                f"{where}: the metadata says {key} {said!r} but the config says "
                f"{getattr(config, key)!r}: the file was altered; {_FIX}"
            )


@dataclass(frozen=True)
class TrainingCheckpoint:
    """One training checkpoint, read once: its path, config, state and metadata."""

    path: Path
    config: TrainConfig
    state: dict
    meta: dict

    @property
    def step(self) -> int:
        return int(self.state["step"])


def resolve_checkpoint(path) -> Path:
    """``path``, or the checkpoint inside it when ``path`` is a run folder that holds one."""
    p = Path(path)
    return p / CHECKPOINT_NAME if p.is_dir() and (p / CHECKPOINT_NAME).is_file() else p


def read_checkpoint(path, map_location="cpu") -> TrainingCheckpoint:
    """Read a training checkpoint once; every way it can be wrong is one CheckpointError."""
    from rimppl.checkpoint import load_checkpoint

    p = resolve_checkpoint(path)  # a run folder stands for its checkpoint
    if p.is_dir():
        raise CheckpointError(
            f"{p} is a folder without a {CHECKPOINT_NAME}: pass the checkpoint a training run "
            "wrote (or the run folder that holds it)"
        )
    if not p.exists():
        raise CheckpointError(
            f"checkpoint {p} does not exist: pass the {CHECKPOINT_NAME} a training run wrote"
        )
    try:
        state, meta = load_checkpoint(p, map_location=map_location)
    except CorruptCheckpointError:
        raise  # its own fix (retrain or restore), not "pass another file"
    except CheckpointError as err:
        raise CheckpointError(f"{err}: {_FIX}") from None
    if not isinstance(state, dict) or "format" not in state or "config" not in state:
        raise CheckpointError(
            f"{p} is a safetensors file without rimppl's training metadata: {_FIX}"
        )
    config = config_from_checkpoint(state, str(p))
    check_meta(meta if isinstance(meta, dict) else {}, state, config, str(p))
    return TrainingCheckpoint(p, config, state, meta)


@dataclass(frozen=True)
class TrainedReasoner:
    """A checkpoint with its task rebuilt (evaluation-side options applied): build its
    Reasoner with the EMA or the raw weights."""

    checkpoint: TrainingCheckpoint
    config: TrainConfig  # the run's config, with the evaluation-side task options
    task: Task

    @property
    def step(self) -> int:
        return self.checkpoint.step

    @property
    def has_ema(self) -> bool:
        return bool(self.checkpoint.state.get("ema"))

    def with_task_overrides(self, overrides: list[str] | None) -> TrainedReasoner:
        """The same weights on other held-out rows: ``["task.KEY=VALUE", ...]``. Options that
        would change the network's shape (vocabulary, length, identifiers) are refused."""
        overrides = list(overrides or [])
        if not overrides:
            return self
        bad = [s for s in overrides if not s.strip().startswith("task.")]
        if bad:
            raise ConfigError(
                f"{bad[0]}: a trained reasoner takes only task.<key>=value "
                "overrides (the model is the checkpoint's)"
            )
        config = apply_overrides(self.config, overrides)
        task = config.build_task()
        if task.meta != self.task.meta:
            raise ConfigError(
                f"those task options change the network's shape ({self.task.meta} -> "
                f"{task.meta}): evaluation can only change the held-out rows"
            )
        return replace(self, config=config, task=task)

    def reasoner(self, weights: str = "ema", device=None) -> Reasoner:
        """The Reasoner with the ``"ema"`` or ``"raw"`` weights, on ``device``."""
        if weights not in ("ema", "raw"):
            raise ValueError(f"weights must be 'ema' or 'raw', got {weights!r}")
        if weights == "ema" and not self.has_ema:
            raise CheckpointError(
                f"{self.checkpoint.path}: this run kept no EMA copy "
                "(ema_rate=0): use the raw weights"
            )
        model = build_reasoner(self.config, self.task.meta)
        state = self.checkpoint.state
        try:
            model.load_state_dict(state["ema"] if weights == "ema" else state["model"])
        except (KeyError, RuntimeError, TypeError) as err:
            raise CheckpointError(
                f"{self.checkpoint.path}: the {weights} weights do not fit the checkpoint's "
                f"config ({' '.join(str(err).split())[:160]}); the file is damaged or not "
                "from this rimppl"
            ) from None
        return model.to(device) if device is not None else model


def load_trained(path, task_overrides: list[str] | None = None) -> TrainedReasoner:
    """The trained reasoner in checkpoint ``path`` (a file, or a run folder holding one),
    its task rebuilt with ``task_overrides`` (``["task.test_size=2000", ...]``)."""
    ckpt = read_checkpoint(resolve_checkpoint(path))
    trained = TrainedReasoner(ckpt, ckpt.config, ckpt.config.build_task())
    return trained.with_task_overrides(task_overrides)


__all__ = [
    "CHECKPOINT_NAME",
    "FORMAT",
    "TrainedReasoner",
    "TrainingCheckpoint",
    "build_reasoner",
    "check_meta",
    "config_from_checkpoint",
    "load_trained",
    "read_checkpoint",
    "resolve_checkpoint",
]
