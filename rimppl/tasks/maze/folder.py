"""A maze data folder as one unit: ``train.csv``, ``test.csv`` and a manifest written last.

``rimppl data maze`` writes the two CSV files and, last, the folder's mark
(``rimppl-folder.json``, see :mod:`rimppl.folderkind`) as the data set's manifest: each file's
parameters (size, min_path, seed, generator version, rows) and sha256. All three are written
to temporaries first, so a full disk replaces nothing; before the first replace the mark says
the set is unfinished, so a kill between two replaces leaves a folder readers refuse, never a
new test split beside an old training split.

:func:`check_folder` is what readers call: a folder with a manifest must match it (every file
present with its checksum, both files made with the same parameters); an unfinished one is
refused; a folder without a manifest (a published copy) passes, as before manifests.

>>> import tempfile
>>> from rimppl.tasks.maze.generate import generate_dataset
>>> d = tempfile.mkdtemp()
>>> test, train = generate_dataset(5, 7, train=2, test=2, seed=0)
>>> write_folder(d, train, test, size=5, min_path=7, seed=0)
>>> sorted(check_folder(d)["files"])
['test.csv', 'train.csv']
>>> _ = open(f"{d}/test.csv", "a").write("x")
>>> check_folder(d)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
rimppl.tasks.maze.folder.MazeFolderError: .../test.csv does not belong to this data set: ...
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from rimppl.files import atomic_write, atomic_write_many
from rimppl.folderkind import MARKER, marker_text, read_marker
from rimppl.tasks.base import TaskError
from rimppl.tasks.maze.encoding import Mazes
from rimppl.tasks.maze.generate import GENERATOR_VERSION
from rimppl.tasks.maze.io import format_maze_csv

KIND = "maze data"
FILES = ("test.csv", "train.csv")  # the order they are replaced in
_SAME = ("size", "min_path", "seed", "generator")  # must agree between the two files


class MazeFolderError(TaskError):
    """A data folder whose files do not belong together (names the file and the fix)."""


def write_folder(folder, train: Mazes, test: Mazes, *, size: int, min_path: int, seed: int):
    """Write ``train.csv``, ``test.csv`` and the manifest into ``folder`` (see module doc)."""
    folder = Path(folder)
    data = {
        "test.csv": format_maze_csv(test).encode("ascii"),
        "train.csv": format_maze_csv(train).encode("ascii"),
    }
    rows = {"test.csv": len(test), "train.csv": len(train)}
    files = {
        name: {"size": size, "min_path": min_path, "seed": seed, "generator": GENERATOR_VERSION,
               "rows": rows[name], "bytes": len(data[name]), "sha256": _sha256(data[name])}
        for name in FILES
    }  # fmt: skip
    manifest = marker_text(KIND, complete=True, files=files).encode()

    def unfinished():  # every temporary is on disk; the replaces follow
        atomic_write(folder / MARKER, marker_text(KIND, complete=False).encode())

    items = [(folder / name, data[name]) for name in FILES] + [(folder / MARKER, manifest)]
    atomic_write_many(items, before_replace=unfinished)


def check_folder(folder) -> dict | None:
    """The folder's manifest after checking the files against it; None without a manifest."""
    folder = Path(folder)
    marker = read_marker(folder)
    if marker is None or marker["kind"] != KIND:
        return None
    fix = f"regenerate it with rimppl data maze --out {folder} --overwrite"
    if not marker.get("complete") or not isinstance(marker.get("files"), dict):
        raise MazeFolderError(
            f"{folder} holds an unfinished data set ({MARKER}: rimppl data maze stopped while "
            f"replacing its files, so they may come from two runs): {fix}"
        )
    files = marker["files"]
    for name in FILES:
        entry, path = files.get(name), folder / name
        if not isinstance(entry, dict):
            raise MazeFolderError(f"{folder / MARKER} lists no {name}: {fix}")
        if not path.exists():
            raise MazeFolderError(f"{path} is missing ({folder / MARKER} lists it): {fix}")
        if _sha256(path.read_bytes()) != entry.get("sha256"):
            raise MazeFolderError(
                f"{path} does not belong to this data set: its sha256 differs from the one in "
                f"{folder / MARKER} (a file from another data set, or changed since): {fix}"
            )
    train, test = files["train.csv"], files["test.csv"]
    for key in _SAME:
        if train.get(key) != test.get(key):
            raise MazeFolderError(
                f"{folder / 'test.csv'} was made with {key} {test.get(key)!r}, "
                f"{folder / 'train.csv'} with {train.get(key)!r} ({folder / MARKER}): the "
                f"splits do not belong together: {fix}"
            )
    return marker


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
