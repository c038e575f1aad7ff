"""Files a run writes: atomic replacement, a writable-folder check, an exclusive folder lock,
and the guard of a folder one run owns.

Every writer in rimppl (checkpoints, metrics, results, generated data) goes through these, so
a crash leaves the old file or the new one, never a torn one; a folder is proven writable
before any work; and two processes never write one folder at once (an ``flock`` on
``<folder>/.rimppl.lock``, released when the process ends, however it ends, so a killed run
leaves no stale lock). :class:`OwnedFolder` is that sequence (writable, locked, then what the
folder must hold checked under the lock); :class:`RunFolder` adds a recorded configuration
(the TabRIM protocol and PFN pretraining), ``rimppl.training.rundir.RunDir`` the training
stack's run files.

>>> import os, tempfile
>>> d = tempfile.mkdtemp()
>>> atomic_write(os.path.join(d, "a.txt"), b"hello")
>>> with FolderLock(d):
...     FolderLock(d).acquire()  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
rimppl.files.FolderError: ... is in use by a run that is still going (pid ...); wait for it, ...
"""

from __future__ import annotations

import errno
import json
import os
import socket
import tempfile
from pathlib import Path

from rimppl.errors import RimError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no flock, the lock is advisory only
    fcntl = None

_CHUNK = 64 << 20  # bytes per write call: large writes in pieces, so no giant syscall
LOCK = ".rimppl.lock"  # the one lock file of every folder a run owns
MARKER = "rimppl-folder.json"  # what wrote a folder (rimppl.folderkind)


class FolderError(RimError):
    """A folder that cannot be used as asked (not writable, in use by another run...)."""


class DiskFullError(FolderError):
    """A write failed for want of space (or quota); the message says what was kept."""


def is_disk_full(err: BaseException) -> bool:
    """True for the errors of a full disk or an exhausted quota."""
    return isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT)


def _write_all(f, data: bytes) -> None:
    """Write ``data`` to the open file ``f`` in chunks (a function so tests can crash it)."""
    view = memoryview(data)
    for start in range(0, len(view), _CHUNK):
        f.write(view[start : start + _CHUNK])


def _fsync_dir(directory: str) -> None:
    # The rename lives in the directory entry: without this a power cut may forget it.
    if not hasattr(os, "O_DIRECTORY"):
        return  # Windows: directories cannot be opened for fsync
    fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _umask_permissions(tmp: str) -> None:
    # mkstemp creates 0600; give the file the mode a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)


def _write_temp(path: str, data: bytes) -> str:
    """``data`` in a fsynced temporary file beside ``path``; its name. On any failure the
    temporary is removed and the error names ``path`` (a full disk says which file)."""
    directory, name = os.path.split(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            _write_all(f, data)
            f.flush()
            os.fsync(f.fileno())
        _umask_permissions(tmp)
    except BaseException as err:
        # Ctrl-C or a full disk: drop the partial temporary; the old file is untouched.
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(err, OSError) and err.errno is not None and err.filename is None:
            err.filename = path
        raise
    return tmp


def atomic_write(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, flushed and
    fsynced, then replaced onto ``path`` (and the folder fsynced)."""
    atomic_write_many([(path, data)])


def atomic_write_many(items, before_replace=None) -> None:
    """Write several files, each atomically, all temporaries first: a full disk (or any error
    while writing) replaces none of them. Then ``before_replace()`` runs (if given: e.g. mark
    the set unfinished; an error there still replaces nothing), and the replaces follow in the
    order given (renames only: no space needed), so a manifest given last is replaced last.

    >>> import os, tempfile
    >>> d = tempfile.mkdtemp()
    >>> atomic_write_many([(os.path.join(d, "a"), b"1"), (os.path.join(d, "b"), b"2")])
    >>> sorted(os.listdir(d))
    ['a', 'b']
    """
    items = [(os.fspath(path), data) for path, data in items]
    temps: list[tuple[str, str]] = []
    try:
        for path, data in items:
            temps.append((_write_temp(path, data), path))
        if before_replace is not None:
            before_replace()
        for tmp, path in temps:
            os.replace(tmp, path)
    except BaseException:
        for tmp, _ in temps:
            if os.path.exists(tmp):
                os.unlink(tmp)
        raise
    for directory in dict.fromkeys(os.path.dirname(os.path.abspath(p)) for _, p in temps):
        _fsync_dir(directory)


def atomic_write_text(path, text: str) -> None:
    """:func:`atomic_write` of ``text`` as UTF-8."""
    atomic_write(path, text.encode("utf-8"))


def check_writable(path, what: str = "output folder") -> None:
    """Create ``path`` if needed and prove a file can be written there now, before any work."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FolderError(f"{what} {path} is a file, not a folder; choose another --out")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".rimppl-write-test.", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise FolderError(
            f"{what} {path} is not writable ({err.strerror or err}); choose another --out"
        ) from None


class FolderLock:
    """An exclusive, non-blocking ``flock`` on ``<folder>/<name>`` (a context manager).

    ``acquire`` raises :class:`FolderError` naming the holder when another process has it.
    """

    def __init__(self, folder, name: str = LOCK):
        self.path = Path(folder) / name
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 200).decode(errors="replace").strip() or "another process"
                os.close(fd)
                raise FolderError(
                    f"{self.path.parent} is in use by a run that is still going ({holder}); "
                    "wait for it, or choose another --out"
                ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


class OwnedFolder:
    """A folder one run owns while it runs (a context manager): ``open()`` creates it, proves
    it writable, takes the :class:`FolderLock` and then calls :meth:`claim`, which checks what
    the folder holds (under the lock, so no other run changes it meanwhile); a failed claim
    releases the lock. Subclasses say what a claim checks."""

    kind: str | None = None  # what the folder holds (rimppl.folderkind), marked on open

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._lock = FolderLock(self.path)

    def claim(self) -> None:
        """Check (and prepare) what the folder holds; raise a :class:`FolderError` to refuse."""

    def open(self):
        # folderkind reads and writes marks with this module's atomic writes: imported here,
        # not at the top, so the two modules do not import each other at load time
        from rimppl import folderkind

        check_writable(self.path)
        self._lock.acquire()
        try:
            if self.kind:  # another command's folder is refused before anything is removed
                folderkind.refuse_foreign(self.path, self.kind)
            self.claim()
            if self.kind:
                folderkind.claim(self.path, self.kind)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        self._lock.release()

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


CONFIG = "config.json"


class RunFolderError(FolderError):
    """A run folder that holds another run: another configuration, or files of no run."""


class RunFolder(OwnedFolder):
    """A folder owned by one run *configuration*: the same one resumes, another is refused.

    Long jobs (the noisy-table protocol, PFN pretraining) write into a folder and resume from
    what is there; a run must never resume (or mix its results into) a folder written by a
    different configuration. The claim compares the configuration recorded in
    ``<folder>/config.json`` with the run's, key by key. ``overwrite=True`` clears the folder's
    files first and starts afresh.

    Args:
        path: the folder (created if absent).
        config: the run's configuration, JSON-able; compared key by key with a recorded one.
        overwrite: replace a folder holding another configuration (its files are removed).
        ignore: config keys that may differ on resume (e.g. a time budget or thread count).

    >>> import tempfile
    >>> root = tempfile.mkdtemp()
    >>> with RunFolder(root, {"seeds": 3}) as run:
    ...     run.write_text("a.txt", "done")
    >>> RunFolder(root, {"seeds": 4}).open()  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rimppl.files.RunFolderError: ... holds a run with another configuration (seeds: 3 there, ...
    """

    def __init__(
        self,
        path: str | os.PathLike,
        config: dict,
        *,
        overwrite: bool = False,
        ignore: tuple[str, ...] = (),
        kind: str = "tabular",
    ):
        super().__init__(path)
        self.kind = kind
        self.config = json.loads(json.dumps(config))
        self.overwrite, self.ignore = overwrite, tuple(ignore)
        self.resumed = False

    def file(self, name: str) -> Path:
        return self.path / name

    def write_text(self, name: str, text: str) -> None:
        """Replace ``<folder>/name`` atomically (readers see the old or the new file)."""
        atomic_write_text(self.path / name, text)

    def claim(self) -> None:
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
    diff = _differing(recorded, config, set(ignore), "")
    return "; ".join(diff[:3]) + ("; ..." if len(diff) > 3 else "")


def _differing(recorded: dict, config: dict, ignore: set, prefix: str) -> list[str]:
    """'key: A there, B here' per differing key; nested dicts by their dotted keys, so the
    message shows the value that differs rather than the start of the enclosing dict."""
    out = []
    for k in sorted((set(recorded) | set(config)) - ignore):
        a, b = recorded.get(k), config.get(k)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differing(a, b, set(), f"{prefix}{k}.")
        else:
            out.append(f"{prefix}{k}: {_short(a)} there, {_short(b)} here")
    return out


def _short(value) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


__all__ = [
    "DiskFullError",
    "LOCK",
    "FolderError",
    "FolderLock",
    "OwnedFolder",
    "RunFolder",
    "RunFolderError",
    "atomic_write",
    "atomic_write_many",
    "atomic_write_text",
    "check_writable",
    "is_disk_full",
]
