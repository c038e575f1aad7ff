"""Conditional models for TabRIM: one backend per model family, resolved by name.

Each backend module exposes ``make_backend(**options) -> ConditionalBackend``; the registry
maps a name to that module, imported only when asked for (so the optional ``tabpfn`` extra and
the in-project PFN are loaded lazily and a missing one fails with its own message).

>>> from rimppl.models.tabular.conditionals import backend_names, get_backend
>>> {'pfn', 'sklearn', 'tabpfn'} <= set(backend_names())
True
>>> get_backend("sklearn").name
'sklearn'
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from .base import ConditionalBackend, FittedConditionals

# name -> module path (with make_backend) or a factory registered at run time
_REGISTRY: dict[str, str | Callable[..., ConditionalBackend]] = {
    "sklearn": "rimppl.models.tabular.conditionals.sklearn",
    "tabpfn": "rimppl.models.tabular.conditionals.tabpfn",
    "pfn": "rimppl.models.tabular.conditionals.pfn",
}


def register_backend(name: str, factory: Callable[..., ConditionalBackend]) -> None:
    """Make ``get_backend(name, **options)`` call ``factory(**options)``."""
    if not callable(factory):
        raise TypeError(f"register_backend({name!r}, ...): the factory must be callable")
    _REGISTRY[name] = factory


def backend_names() -> list[str]:
    return sorted(_REGISTRY)


def get_backend(name: str, **options) -> ConditionalBackend:
    """The backend called ``name``, built with ``options``."""
    if name not in _REGISTRY:
        raise KeyError(f"unknown conditional backend {name!r}; known: {backend_names()}")
    entry = _REGISTRY[name]
    if callable(entry):
        return entry(**options)
    module = importlib.import_module(entry)
    make = getattr(module, "make_backend", None)
    if make is None:
        raise ImportError(f"{entry} defines no make_backend(**options) for backend {name!r}")
    return make(**options)


__all__ = [
    "ConditionalBackend",
    "FittedConditionals",
    "backend_names",
    "get_backend",
    "register_backend",
]
