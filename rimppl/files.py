"""Files a run writes: atomic replacement, a writable-folder check, and an exclusive folder lock.

Every writer in rimppl (checkpoints, metrics, results, generated data) goes through these, so
a crash leaves the old file or the new one, never a torn one; a folder is proven writable
before any work; and two processes never write one folder at once (an ``flock``, released
when the process ends, however it ends, so a killed run leaves no stale lock).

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

    def __init__(self, folder, name: str = ".rimppl.lock"):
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


__all__ = [
    "DiskFullError",
    "FolderError",
    "FolderLock",
    "atomic_write",
    "atomic_write_many",
    "atomic_write_text",
    "check_writable",
    "is_disk_full",
]
