"""Checking a ``--device`` before any work: one line naming the problem and the fix.

>>> check_device("cpu")
>>> check_device("gpu")
Traceback (most recent call last):
...
rimppl.cli.app.UsageError: --device gpu is not a device torch knows: use cpu, cuda, cuda:N or mps
"""

from __future__ import annotations

import torch

from rimppl.cli.app import UsageError


def check_device(device: str | None) -> None:
    if not device:
        return
    try:
        d = torch.device(device)
    except (RuntimeError, ValueError):
        raise UsageError(
            f"--device {device} is not a device torch knows: use cpu, cuda, cuda:N or mps"
        ) from None
    if d.type == "cuda":
        if not torch.cuda.is_available():
            raise UsageError(
                f"--device {device}: this machine has no CUDA device; use --device cpu"
            )
        if d.index is not None and d.index >= torch.cuda.device_count():
            raise UsageError(
                f"--device {device}: only {torch.cuda.device_count()} CUDA device(s) here"
            )
    elif d.type == "mps" and not torch.backends.mps.is_available():
        raise UsageError(f"--device {device}: MPS is not available here; use --device cpu")
    elif d.type not in ("cpu", "cuda", "mps"):
        raise UsageError(f"--device {device}: unsupported device type {d.type!r}; use cpu or cuda")
