"""``rimppl.models`` and ``rimppl.programs`` when ``rimppl`` is imported from a source checkout.

The repository keeps ``models/`` and ``programs/`` at its top level; an install maps them into
the package (pyproject.toml's ``package-dir``), and so does an editable install's finder. But
from the repository root, ``python -m rimppl`` (or any script there) imports ``./rimppl/``,
the source folder, ahead of an installed copy, and that folder has no ``models`` or
``programs``. :class:`SourceTreeFinder`, last on ``sys.meta_path``, closes the gap: asked
for ``rimppl.models`` / ``rimppl.programs`` (or a submodule) that no other finder found, it
loads them from the checkout's top level beside the ``rimppl/`` that was imported, so the
source package runs with its own models and programs, never a mix with an installed
copy's. A ``rimppl/`` folder with no such siblings fails with one line saying why and how to
fix it, not a bare ModuleNotFoundError.
"""

from __future__ import annotations

import importlib.machinery
import sys
from pathlib import Path

MAPPED = ("models", "programs")  # rimppl.<name> lives at <checkout>/<name>/


class SourceTreeFinder:
    """A meta path finder for ``rimppl.models`` / ``rimppl.programs`` of a source checkout."""

    def __init__(self, package_dir: Path):
        self.package_dir = package_dir
        self.root = package_dir.parent

    def find_spec(self, fullname: str, path=None, target=None):
        parts = fullname.split(".")
        if len(parts) < 2 or parts[0] != "rimppl" or parts[1] not in MAPPED:
            return None
        if len(parts) > 2:  # a submodule: its parent's __path__ (our folder) finds it
            return None
        folder = self.root / parts[1]
        if not (folder / "__init__.py").is_file():
            raise ModuleNotFoundError(
                f"No module named {fullname!r}: rimppl was imported from {self.package_dir}, a "
                f"source folder without {parts[1]}/ (an install maps it in from the "
                f"repository's top level); run from another folder to use the installed "
                f"rimppl, or pip install -e . in the checkout",
                name=fullname,
            )
        return importlib.machinery.PathFinder.find_spec(fullname, [str(self.root)])


def install(package_dir: str | Path) -> None:
    """Put a :class:`SourceTreeFinder` last on ``sys.meta_path`` when ``package_dir`` (the
    imported ``rimppl/``) lacks the mapped folders, i.e. it is a source folder, not an
    install (once per process)."""
    package_dir = Path(package_dir)
    if all((package_dir / name).is_dir() for name in MAPPED):
        return  # an installed package: everything is inside it
    if any(isinstance(f, SourceTreeFinder) for f in sys.meta_path):
        return
    sys.meta_path.append(SourceTreeFinder(package_dir))
