"""A run folder one run owns: an exclusive lock, the run's configuration, atomic text files.

Long jobs (the noisy-table protocol, PFN pretraining) write into a folder and resume from what
is there. Two things must never happen: two processes writing the same folder at once, and a
run resuming (or mixing its results into) a folder written by a *different* configuration.
:class:`RunFolder` guards both: ``open()`` takes an exclusive ``flock`` on ``<folder>/.lock``
(released when the process ends, however it ends) and compares the configuration recorded in
``<folder>/config.json`` with the run's: the same one resumes, another is refused.
``overwrite=True`` clears the folder's files first and starts afresh.

>>> import tempfile
>>> root = tempfile.mkdtemp()
>>> with RunFolder(root, {"seeds": 3}) as run:
...     run.write_text("a.txt", "done")
>>> RunFolder(root, {"seeds": 4}).open()  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
rimppl.tabrim.runfolder.RunFolderError: ... holds a run with another configuration (seeds: 3 ...
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from rimppl.files import FolderError, FolderLock, atomic_write_text, check_writable
from rimppl.folderkind import MARKER, claim

CONFIG = "config.json"
LOCK = ".lock"
KIND = "tabular"  # the folder's mark (rimppl.folderkind): never a training run or data set


class RunFolderError(FolderError):
    """An output folder that cannot be used: not writable, busy, or another run's."""


class RunFolder:
    """The folder of one run (see the module docstring).

    Args:
        path: the folder (created if absent).
        config: the run's configuration, JSON-able; compared key by key with a recorded one.
        overwrite: replace a folder holding another configuration (its files are removed).
        ignore: config keys that may differ on resume (e.g. a time budget or thread count).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        config: dict,
        *,
        overwrite: bool = False,
        ignore: tuple[str, ...] = (),
    ):
        self.path, self.config = Path(path), json.loads(json.dumps(config))
        self.overwrite, self.ignore = overwrite, tuple(ignore)
        self._lock = FolderLock(self.path, LOCK)
        self.resumed = False

    def open(self) -> RunFolder:
        """Create, check writable, lock, compare configurations; returns self."""
        check_writable(self.path)
        self._lock.acquire()
        try:
            claim(self.path, KIND)
            self._check_config()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        self._lock.release()

    def __enter__(self) -> RunFolder:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def file(self, name: str) -> Path:
        return self.path / name

    def write_text(self, name: str, text: str) -> None:
        """Replace ``<folder>/name`` atomically (readers see the old or the new file)."""
        atomic_write_text(self.path / name, text)

    def _check_config(self) -> None:
        recorded_path = self.path / CONFIG
        if self.overwrite:  # start afresh, whatever the folder held
            self.clear()
        elif recorded_path.exists():
            try:
                recorded = json.loads(recorded_path.read_text())
            except ValueError:
                recorded = None
            diff = _differences(recorded, self.config, self.ignore)
            if not diff:
                self.resumed = True
                self.write_text(CONFIG, json.dumps(self.config, indent=2) + "\n")
                return
            raise RunFolderError(
                f"{self.path} holds a run with another configuration ({diff}); pass "
                "--overwrite to replace it, or choose another --out"
            )
        elif any(p.name not in (LOCK, MARKER) for p in self.path.iterdir()):
            raise RunFolderError(
                f"{self.path} is not empty and holds no {CONFIG} of a run; pass --overwrite to "
                "replace its files, or choose another --out"
            )
        self.write_text(CONFIG, json.dumps(self.config, indent=2) + "\n")

    def clear(self) -> None:
        """Remove the folder's files (not sub-folders, not the lock or the folder's mark)."""
        for p in self.path.iterdir():
            if p.is_file() and p.name not in (LOCK, MARKER):
                p.unlink()


def _differences(recorded: dict | None, config: dict, ignore: tuple[str, ...]) -> str:
    """'' when the configurations agree (ignoring ``ignore``), else a short description."""
    if not isinstance(recorded, dict):
        return f"an unreadable {CONFIG}"
    keys = sorted((set(recorded) | set(config)) - set(ignore))
    diff = [
        f"{k}: {_short(recorded.get(k))} there, {_short(config.get(k))} here"
        for k in keys
        if recorded.get(k) != config.get(k)
    ]
    return "; ".join(diff[:3]) + ("; ..." if len(diff) > 3 else "")


def _short(value) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."
