"""Run directories: one run per folder, locked while it runs, never silently overwritten.

A folder *holds a run* when it has any of the files a run writes (``RUN_FILES``). A new run
into such a folder is refused unless ``overwrite=True`` (which removes exactly those files and
nothing else); a resumed run continues the run it finds. A folder holding another command's
output (maze data, evaluation results, a tabular run: :mod:`rimppl.folderkind`) is refused
even with ``overwrite=True``; the run marks its folder as a training run. While a run
writes, it holds an exclusive ``flock`` on ``<dir>/.rimppl.lock``, so a second run into the
same folder is refused at once; the lock dies with the process, so a killed run never leaves
a stale lock behind. The folder is checked writable before any work.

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

from pathlib import Path

from rimppl.files import FolderError, OwnedFolder

RUN_FILES = (
    "config.json", "run.json", "metrics.jsonl", "train.csv", "eval.csv", "summary.json",
    "checkpoint.safetensors", "accuracy_per_step.png", "accuracy_over_training.png",
    "loss_over_training.png",
)  # fmt: skip
RUN_DIRS = ("tensorboard",)


class RunDirError(FolderError):
    """A run folder that cannot be used as asked (held by another run, not writable...)."""


def held_files(path: Path) -> list[str]:
    """The run files present in ``path``."""
    return [n for n in RUN_FILES + RUN_DIRS if (path / n).exists()]


class RunDir(OwnedFolder):
    """Context manager owning a run folder for the duration of a run (see module doc): the
    :class:`~rimppl.files.OwnedFolder` guard, whose claim is the run files found there.

    Args:
        path: the folder.
        overwrite: replace a run found there (its files only).
        resume: continue a run found there (its files are kept).
        enabled: False on ranks other than 0 of a distributed run (no lock, no checks).
    """

    kind = "train run"  # maze data's train.csv is not a run's (rimppl.folderkind)

    def __init__(self, path, *, overwrite: bool = False, resume: bool = False, enabled=True):
        super().__init__(path)
        self.overwrite, self.resume, self.enabled = overwrite, resume, enabled

    def open(self) -> RunDir:
        return super().open() if self.enabled else self

    def check(self) -> None:
        """The refusals of :meth:`open` (another command's folder, a run that is not ours),
        without the lock and without changing anything: a run calls it before it builds its
        data, so pointing ``--out`` at the wrong folder fails at once, not after minutes of
        data generation. ``open`` checks again, under the lock."""
        from rimppl import folderkind

        if self.enabled and self.path.is_dir():
            folderkind.refuse_foreign(self.path, self.kind)
            self._refuse_held()

    def claim(self) -> None:
        held = self._refuse_held()
        if held and not self.resume:
            self._remove(held)

    def _refuse_held(self) -> list[str]:
        """The run files found; raises when they are another run's and may not be replaced."""
        held = held_files(self.path)
        if held and not self.resume and not self.overwrite:
            raise RunDirError(
                f"{self.path} already holds a run ({', '.join(held)}); pass --overwrite "
                "to replace it, --resume to continue it, or choose another --out"
            )
        return held

    def _remove(self, held: list[str]) -> None:
        import shutil

        for name in held:
            target = self.path / name
            if target.is_dir():
                shutil.rmtree(target)
            else:
                target.unlink()
