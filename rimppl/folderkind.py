"""What wrote a folder: each rimppl command marks its output folder, and no command writes
into (or ``--overwrite``-s) a folder that holds another command's output.

The mark is ``rimppl-folder.json`` (``{"kind": ..., "command": ...}``; a maze data set keeps its
manifest there too, see :mod:`rimppl.tasks.maze.folder`). Folders from before the mark are
recognised by their files: ``train.csv``/``test.csv`` with a ``source,...`` data header are a
data set (``source,q,a,rating``: maze data), a tabular run has ``results.csv``,
``seed-NNN.csv``, ``summary.md``, its PFN files or a ``config.json`` that is not a training
config, a training run has ``run.json``, ``eval.csv``, ``checkpoint.safetensors``, a training
``config.json`` or ``metrics.jsonl``, an evaluation ``results.json``. A folder holding
nothing but the mark and lock files holds nothing to lose: any command may take it.

>>> import tempfile
>>> d = tempfile.mkdtemp()
>>> _ = open(f"{d}/train.csv", "w").write("source,q,a,rating\\n")
>>> kind_of(d)
'maze data'
>>> claim(d, "train run")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
rimppl.files.FolderError: ... holds maze data (written by rimppl data maze); rimppl train ...
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from rimppl.files import LOCK, MARKER, FolderError, atomic_write_text

# kind -> (what a folder of that kind holds, the command that writes it)
KINDS = {
    "train run": ("a training run", "rimppl train"),
    "maze data": ("maze data", "rimppl data maze"),
    "eval": ("evaluation results", "rimppl eval"),
    "tabular": ("a tabular run", "rimppl tabular or rimppl pretrain"),
    "data set": ("a data set", "a download or copy, not rimppl"),
}

_NOTHING = {MARKER, LOCK, ".lock"}  # a folder with only these holds nothing
_MAZE_HEADER = "source,q,a,rating"
_TABULAR = {"results.csv", "summary.md", "state.safetensors", "pfn.safetensors"}
_RUN = {"run.json", "eval.csv", "checkpoint.safetensors"}


def read_marker(folder) -> dict | None:
    """The folder's mark (a dict with a known ``kind``), None when it has none."""
    path = Path(folder) / MARKER
    if not path.exists():
        return None
    try:
        marker = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError) as err:
        raise FolderError(
            f"{path} is unreadable ({err}); it says which command wrote {folder}: restore it, "
            "or choose another --out"
        ) from None
    if not isinstance(marker, dict) or marker.get("kind") not in KINDS:
        raise FolderError(
            f"{path} names no kind of folder rimppl knows ({', '.join(KINDS)}); choose another "
            "--out"
        )
    return marker


def kind_of(folder) -> str | None:
    """What ``folder`` holds (a key of ``KINDS``), or None: absent, empty, or files of no
    known origin."""
    path = Path(folder)
    if not path.is_dir():
        return None
    names = {
        n for n in os.listdir(path) if n not in _NOTHING and not _temporary(n)
    }  # a killed writer's temporaries are not contents
    if not names:
        return None
    marker = read_marker(path)
    if marker is not None:
        return marker["kind"]
    for name in ("train.csv", "test.csv"):
        header = _first_line(path / name) if name in names else ""
        if header == _MAZE_HEADER:
            return "maze data"
        if header.startswith("source,"):
            return "data set"
    if names & _TABULAR or any(n.startswith("seed-") for n in names):
        return "tabular"
    if names & _RUN:
        return "train run"
    if "config.json" in names:  # both a training run and a tabular run record one
        return "train run" if _is_training_config(path / "config.json") else "tabular"
    if "metrics.jsonl" in names:
        return "train run"
    if "results.json" in names:
        return "eval"
    return None


def refuse_foreign(folder, kind: str) -> None:
    """Raise :class:`FolderError` (one line: what the folder holds, and the fix) when
    ``folder`` holds the output of something else than ``kind``'s command."""
    found = kind_of(folder)
    if found is not None and found != kind:
        what, command = KINDS[found]
        raise FolderError(
            f"{folder} holds {what} (written by {command}); {KINDS[kind][1]} does not write "
            "into it, even with --overwrite: choose another --out"
        )


def mark(folder, kind: str, **extra) -> None:
    """Record (atomically) that ``folder`` holds ``kind``'s output."""
    atomic_write_text(Path(folder) / MARKER, marker_text(kind, **extra))


def marker_text(kind: str, **extra) -> str:
    """The mark's JSON text (for writers that put it in one unit with other files)."""
    return json.dumps({"kind": kind, "command": KINDS[kind][1], **extra}, indent=2) + "\n"


def claim(folder, kind: str) -> None:
    """:func:`refuse_foreign`, then :func:`mark` (unless the folder is marked ``kind`` already,
    so a data set's manifest is kept)."""
    refuse_foreign(folder, kind)
    marker = read_marker(folder)
    if marker is None or marker["kind"] != kind:
        mark(folder, kind)


def _temporary(name: str) -> bool:
    return name.startswith(".") and (name.endswith(".tmp") or name.startswith(".rimppl-write"))


def _is_training_config(path: Path) -> bool:
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    return isinstance(config, dict) and {"program", "task", "task_options"} <= config.keys()


def _first_line(path: Path) -> str:
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as f:
            return f.readline(200).strip()
    except OSError:
        return ""


__all__ = [
    "KINDS",
    "MARKER",
    "claim",
    "kind_of",
    "mark",
    "marker_text",
    "read_marker",
    "refuse_foreign",
]
