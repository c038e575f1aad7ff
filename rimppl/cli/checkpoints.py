"""Reading a training checkpoint named on the command line, with one-line errors.

>>> read_training_checkpoint("no/such/file.safetensors")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
rimppl.cli.app.UsageError: checkpoint no/such/file.safetensors does not exist: pass ...
"""

from __future__ import annotations

from pathlib import Path


def read_training_checkpoint(path, map_location="cpu"):
    """(config, state) of a rimppl training checkpoint; every mistake a one-line UsageError."""
    from rimppl.checkpoint import CheckpointError, load_checkpoint
    from rimppl.cli.app import UsageError
    from rimppl.training.trainer import CHECKPOINT_NAME, config_from_checkpoint

    p = Path(path)
    if p.is_dir():
        hint = p / CHECKPOINT_NAME
        fix = f"pass {hint}" if hint.exists() else "pass the checkpoint file inside it"
        raise UsageError(f"{p} is a run folder, not a checkpoint: {fix}")
    if not p.exists():
        raise UsageError(
            f"checkpoint {p} does not exist: pass the checkpoint.safetensors a training run wrote"
        )
    try:
        state, meta = load_checkpoint(p, map_location=map_location)
    except CheckpointError as err:
        raise UsageError(f"{err}: pass a checkpoint that rimppl train wrote") from None
    if not isinstance(state, dict) or "format" not in state or "config" not in state:
        raise UsageError(
            f"{p} is a safetensors file without rimppl's training metadata: pass a "
            "checkpoint that rimppl train wrote"
        )
    return config_from_checkpoint(state, str(p)), state
