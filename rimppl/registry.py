"""One registry idiom for everything chosen by name: programs, reweighters, interpreters,
resamplers, conditional backends, tasks, presets.

A :class:`Registry` maps a name to a factory. An entry is either the factory itself or a
``"module:attribute"`` string imported only when the name is asked for, so optional extras
(TabPFN, scikit-learn) and heavy modules load lazily, and a missing one fails with its own
message. ``names()`` lists the entries for ``--help`` and error messages; an unknown name
raises :class:`UnknownNameError` naming the kind, the name and the choices.

>>> from rimppl.registry import Registry
>>> shapes = Registry("shape")
>>> @shapes.register("square")
... def square(side=1.0):
...     return side * side
>>> _ = shapes.register("root", "math:sqrt")       # lazily imported on first use
>>> shapes.names()
['root', 'square']
>>> shapes.get("square")(3.0), shapes.build("root", 16.0)
(9.0, 4.0)
>>> shapes.get("circle")
Traceback (most recent call last):
...
rimppl.registry.UnknownNameError: unknown shape 'circle'; choose one of ['root', 'square']
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from typing import Any

from rimppl.errors import RimError


class UnknownNameError(RimError, KeyError):
    """A name that is not in a registry (the message lists the registered ones)."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0]) if self.args else ""


class Registry:
    """Name -> factory, with lazy ``"module:attribute"`` entries (see the module docstring).

    Args:
        kind: what the entries are ("program", "reweighter", ...), used in error messages.
    """

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, Callable[..., Any] | str] = {}
        self._help: dict[str, str] = {}

    def register(
        self, name: str, entry: Callable[..., Any] | str | None = None, *, help: str = ""
    ) -> Any:
        """Add ``name``; with no ``entry`` returns a decorator that registers the function."""
        if not isinstance(name, str) or not name:
            raise TypeError(f"a {self.kind} name must be a non-empty str, got {name!r}")
        if entry is None:

            def decorator(fn: Callable[..., Any]) -> Callable[..., Any]:
                self.register(name, fn, help=help)
                return fn

            return decorator
        if isinstance(entry, str):
            if ":" not in entry:
                raise ValueError(f"lazy {self.kind} entry {entry!r} must read 'module:attribute'")
        elif not callable(entry):
            raise TypeError(f"{self.kind} {name!r}: the entry must be callable, got {entry!r}")
        self._entries[name] = entry
        if help:
            self._help[name] = help
        return entry

    def names(self) -> list[str]:
        return sorted(self._entries)

    def help(self, name: str) -> str:
        """The one-line description ``name`` was registered with ("" if none)."""
        self.get(name)  # an unknown name fails as everywhere else
        return self._help.get(name, "")

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, name: str) -> Callable[..., Any]:
        """The factory registered as ``name`` (importing a lazy entry now)."""
        entry = self._entries.get(name) if isinstance(name, str) else None
        if entry is None:
            raise UnknownNameError(f"unknown {self.kind} {name!r}; choose one of {self.names()}")
        if isinstance(entry, str):
            module, _, attr = entry.partition(":")
            entry = getattr(importlib.import_module(module), attr)
            self._entries[name] = entry
        return entry

    def build(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """``get(name)(*args, **kwargs)``."""
        return self.get(name)(*args, **kwargs)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {self.names()})"
