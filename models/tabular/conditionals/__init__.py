"""Conditional models for TabRIM: one backend per model family, resolved by name.

Each backend module exposes ``make_backend(**options) -> ConditionalBackend``; the registry
(:data:`BACKENDS`, a :class:`rimppl.registry.Registry`) maps a name to that function, imported
only when asked for, so the optional ``tabpfn`` extra and the in-project PFN load lazily and a
missing one fails with its own message.

>>> from rimppl.models.tabular.conditionals import BACKENDS, backend_names, get_backend
>>> {'pfn', 'sklearn', 'tabpfn'} <= set(backend_names())
True
>>> get_backend("sklearn").name
'sklearn'
>>> get_backend("catboost")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
rimppl.registry.UnknownNameError: unknown conditional backend 'catboost'; choose one of [...]
"""

from __future__ import annotations

from collections.abc import Callable

from rimppl.registry import Registry

from .base import ConditionalBackend, FittedConditionals

BACKENDS = Registry("conditional backend")
BACKENDS.register(
    "sklearn",
    "rimppl.models.tabular.conditionals.sklearn:make_backend",
    help="logistic / ridge (or boosting) per feature",
)
BACKENDS.register(
    "tabpfn",
    "rimppl.models.tabular.conditionals.tabpfn:make_backend",
    help="TabPFN from local checkpoints",
)
BACKENDS.register(
    "pfn",
    "rimppl.models.tabular.conditionals.pfn:make_backend",
    help="the in-project prior-fitted network",
)


def register_backend(name: str, factory: Callable[..., ConditionalBackend]) -> None:
    """Make ``get_backend(name, **options)`` call ``factory(**options)``."""
    if not callable(factory):
        raise TypeError(f"register_backend({name!r}, ...): the factory must be callable")
    BACKENDS.register(name, factory)


def backend_names() -> list[str]:
    return BACKENDS.names()


def get_backend(name: str, **options) -> ConditionalBackend:
    """The backend called ``name``, built with ``options``."""
    return BACKENDS.build(name, **options)


__all__ = [
    "BACKENDS",
    "ConditionalBackend",
    "FittedConditionals",
    "backend_names",
    "get_backend",
    "register_backend",
]
