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

import inspect
from collections.abc import Callable

from rimppl.errors import RimError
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


class BackendOptionError(RimError, ValueError, TypeError):
    """An option the backend does not take, or a value it rejects (a user's
    ``--backend-options``); a ValueError and a TypeError, as the backends' own errors were."""


def get_backend(name: str, **options) -> ConditionalBackend:
    """The backend called ``name``, built with ``options``; an option it does not take is a
    :class:`BackendOptionError` naming the ones it does."""
    factory = BACKENDS.get(name)
    allowed = _keyword_options(factory)
    unknown = sorted(set(options) - set(allowed or ()))
    if allowed is not None and unknown:
        raise BackendOptionError(
            f"backend {name!r} has no option(s) {unknown}; its options: {allowed} "
            "(--backend-options takes a JSON object of them)"
        )
    if not options:
        return factory()
    try:
        return factory(**options)
    except (TypeError, ValueError) as err:  # a value of the wrong type or out of range
        raise BackendOptionError(f"backend {name!r} rejects the options {options}: {err}") from err


def _keyword_options(factory: Callable) -> list[str] | None:
    """The keyword arguments ``factory`` takes: its own, or, for ``make_backend(**options) ->
    Backend``, those of the class it returns; None where they cannot be told."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return None
    params = sig.parameters.values()
    if not any(p.kind is p.VAR_KEYWORD for p in params):
        kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
        return [p.name for p in params if p.kind in kinds]
    target = sig.return_annotation
    if isinstance(target, str):
        target = getattr(factory, "__globals__", {}).get(target)
    if not isinstance(target, type) or target is inspect.Signature.empty:
        return None  # no annotation to follow: let the call decide
    return _keyword_options(target)


__all__ = [
    "BACKENDS",
    "BackendOptionError",
    "ConditionalBackend",
    "FittedConditionals",
    "backend_names",
    "get_backend",
    "register_backend",
]
