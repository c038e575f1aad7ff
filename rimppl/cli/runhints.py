"""What an interrupted ``rimppl train`` leaves behind, and the exact command that goes on.

Checkpoints are written atomically, so after Ctrl-C (SIGINT) the run folder's last checkpoint
is whole; the message names its step and the ``--resume`` command that continues from it.

>>> import tempfile, pathlib
>>> resume_hint(pathlib.Path(tempfile.mkdtemp()), None)
'no checkpoint was saved yet: run the same command again'
"""

from __future__ import annotations

import shlex
from pathlib import Path

from rimppl.checkpoint import CheckpointError, read_meta

CHECKPOINT_NAME = "checkpoint.safetensors"  # the name rimppl.training.trainer writes


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a command; the message says what was kept and how to continue."""


def last_checkpoint(out: Path, resume: str | None) -> tuple[Path, object] | None:
    """The newest checkpoint of the run writing into ``out`` (``resume``'s checkpoint when
    this session has saved none of its own yet) and its step; None if there is none."""
    ckpt = Path(out) / CHECKPOINT_NAME
    if not ckpt.exists() and resume:
        ckpt = Path(resume)
    if not ckpt.exists():
        return None
    try:
        return ckpt, read_meta(ckpt).get("step", "?")
    except (OSError, CheckpointError):
        return None


def resume_hint(out: Path, resume: str | None, train_steps: int | None = None) -> str:
    """The last saved step and the command that resumes from it (one line); ``train_steps``:
    the session's target, named in the command (see :func:`resume_command`)."""
    found = last_checkpoint(out, resume)
    if found is None:
        if (Path(out) / "config.json").exists():  # the run had begun writing its files
            return (
                f"no checkpoint was saved yet ({out} holds this run's first files only): run "
                "the same command again with --overwrite"
            )
        return "no checkpoint was saved yet: run the same command again"
    ckpt, step = found
    command = resume_command(ckpt, out, train_steps)
    return f"the last checkpoint, step {step}, is saved in {ckpt}; continue with: {command}"


def resume_command(ckpt: Path, out: Path, train_steps: int | None = None) -> str:
    """``rimppl train --resume CKPT`` (with ``--out`` when the run writes elsewhere, and
    ``--set train_steps=N`` when given: a session that resumed a run to train it longer may
    stop before saving a checkpoint of its own, and the one on disk still holds the shorter
    target).

    >>> resume_command(Path("runs/a/checkpoint.safetensors"), Path("runs/b"))
    'rimppl train --resume runs/a/checkpoint.safetensors --out runs/b'
    >>> resume_command(Path("runs/a/checkpoint.safetensors"), Path("runs/a"), 900)
    'rimppl train --resume runs/a/checkpoint.safetensors --set train_steps=900'
    """
    command = f"rimppl train --resume {shlex.quote(str(ckpt))}"
    if Path(ckpt).resolve().parent != Path(out).resolve():
        command += f" --out {shlex.quote(str(out))}"
    if train_steps is not None:
        command += f" --set train_steps={train_steps}"
    return command
