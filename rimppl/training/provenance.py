"""What produced a run (its run.json sessions): versions, git revision, command line, host.

>>> info = run_info()
>>> sorted(info)[:3], info["resumed_from"]
(['command', 'git_revision', 'host'], None)
"""

from __future__ import annotations

import platform
import subprocess
import sys
import time
from pathlib import Path

import torch


def run_info(resumed_from: str | None = None) -> dict:
    """What produced a run: package and torch versions, git revision, command line, host."""
    import rimppl

    return {
        "rimppl_version": rimppl.__version__,
        "git_revision": git_revision(),
        "torch_version": torch.__version__,
        "python": platform.python_version(),
        "command": sys.argv,
        "host": platform.node(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "resumed_from": resumed_from,
    }


def git_revision() -> str | None:
    """The git commit of the source tree rimppl runs from (with "+dirty"), or None."""
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        )
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


__all__ = ["git_revision", "run_info"]
