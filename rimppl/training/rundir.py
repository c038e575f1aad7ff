"""Run directories: one run per folder, locked while it runs, never silently overwritten.

A folder *holds a run* when it has any of the files a run writes (``RUN_FILES``). A new run
into such a folder is refused unless ``overwrite=True`` (which removes exactly those files and
nothing else); a resumed run continues the run it finds. While a run writes, it holds an
exclusive ``flock`` on ``<dir>/.rimppl.lock``, so a second run into the same folder is refused
at once; the lock dies with the process, so a killed run never leaves a stale lock behind.
The folder is checked writable before any work.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp()) / "run"
>>> with RunDir(d) as run:
...     _ = (run.path / "config.json").write_text("{}")
>>> RunDir(d).__enter__()  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
rimppl.training.rundir.RunDirError: ... already holds a run (config.json); pass --overwrite ...
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

from rimppl.errors import RimError

RUN_FILES = (
    "config.json", "run.json", "metrics.jsonl", "train.csv", "eval.csv", "summary.json",
    "checkpoint.safetensors", "accuracy_per_step.png", "accuracy_over_training.png",
)  # fmt: skip
RUN_DIRS = ("tensorboard",)
LOCK_NAME = ".rimppl.lock"


class RunDirError(RimError):
    """A run folder that cannot be used as asked (held by another run, not writable...)."""


def held_files(path: Path) -> list[str]:
    """The run files present in ``path``."""
    return [n for n in RUN_FILES + RUN_DIRS if (path / n).exists()]


def check_writable(path: Path, what: str = "output folder") -> None:
    """Create ``path`` if needed and prove it writable now (before any work is done)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise RunDirError(f"{what} {path} exists and is not a folder") from None
    except OSError as err:
        raise RunDirError(f"cannot create {what} {path}: {err.strerror}") from None
    probe = path / f".rimppl-write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise RunDirError(f"{what} {path} is not writable: {err.strerror}") from None


class RunDir:
    """Context manager owning a run folder for the duration of a run (see module doc).

    Args:
        path: the folder.
        overwrite: replace a run found there (its files only).
        resume: continue a run found there (its files are kept).
        enabled: False on ranks other than 0 of a distributed run (no lock, no checks).
    """

    def __init__(self, path, *, overwrite: bool = False, resume: bool = False, enabled=True):
        self.path = Path(path)
        self.overwrite, self.resume, self.enabled = overwrite, resume, enabled
        self._fd: int | None = None

    def __enter__(self) -> RunDir:
        if not self.enabled:
            return self
        check_writable(self.path)
        self._lock()
        try:
            held = held_files(self.path)
            if held and not self.resume:
                if not self.overwrite:
                    raise RunDirError(
                        f"{self.path} already holds a run ({', '.join(held)}); pass --overwrite "
                        "to replace it, --resume to continue it, or choose another --out"
                    )
                self._remove(held)
        except BaseException:
            self._unlock()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._unlock()

    def _lock(self) -> None:
        import fcntl

        fd = os.open(self.path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 200).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise RunDirError(
                f"{self.path} is in use by a run that is still going ({holder}); wait for it, "
                "or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}".encode())
        self._fd = fd

    def _unlock(self) -> None:
        if self._fd is not None:
            import fcntl

            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def _remove(self, held: list[str]) -> None:
        import shutil

        for name in held:
            target = self.path / name
            if target.is_dir():
                shutil.rmtree(target)
            else:
                target.unlink()
