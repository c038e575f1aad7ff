"""Module-level state of one execution: the bound handlers and the site occurrence counts.

Like Pyro's handler stack these are globals; a Machine pushes its handler table while it runs
and the outermost Program call owns the occurrence counter, so nested helper programs share it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

# Stack of handler resolvers, innermost last: resolve(type, name) -> callable.
BINDINGS: list[Callable[[str, str], Callable[..., Any]]] = []
# Stack of occurrence counters keyed by (type, name); only the outermost program pushes one.
COUNTERS: list[dict[tuple[str, str], int]] = []
