"""Optional dependencies of the tabular stack, imported on demand with a one-line fix.

scikit-learn (the ``sklearn`` backend, the metrics and baselines of ``rimppl tabular``),
matplotlib (its plot) and tabpfn (the ``tabpfn`` backend) are extras, not requirements. A
missing one raises :class:`MissingExtraError`, a RimError, so the command line prints one
line naming the package, what needs it and the pip command.

>>> require("math", "tabular", "the demo").__name__
'math'
>>> try:
...     require("no_such_package_xyz", "tabular", "the plot")
... except MissingExtraError as e:
...     print(e)
the plot needs no_such_package_xyz, which is not installed: pip install 'rimppl[tabular]'
"""

from __future__ import annotations

import importlib
from types import ModuleType

from rimppl.errors import RimError

# The PyPI name of a module where it differs from the import name.
PACKAGES = {"sklearn": "scikit-learn"}


class MissingExtraError(RimError, ImportError):
    """An optional dependency that is not installed (names the pip command)."""


def require(module: str, extra: str, purpose: str) -> ModuleType:
    """Import ``module``, or raise :class:`MissingExtraError` naming ``rimppl[extra]``."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        top = module.split(".")[0]
        if e.name is not None and e.name.split(".")[0] != top:
            raise  # the module is there but one of *its* imports failed: show that
        package = PACKAGES.get(top, top)
        raise MissingExtraError(
            f"{purpose} needs {package}, which is not installed: pip install 'rimppl[{extra}]'"
        ) from None
