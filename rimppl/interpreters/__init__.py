"""Interpreters give the effects their meaning; choose one at run time by object or name.

>>> import rimppl as rim
>>> smc = rim.interpreter("smc", particles=64, resampler="residual")
>>> smc.particles, smc.resampler
(64, 'residual')
"""

from __future__ import annotations

from typing import Any

from rimppl.errors import UnknownInterpreterError
from rimppl.interpreters.base import Interpreter
from rimppl.interpreters.gibbs import Gibbs, GibbsResult
from rimppl.interpreters.smc import SMC, SMCResult
from rimppl.interpreters.unroll import Unroll

INTERPRETERS: dict[str, type[Interpreter]] = {"unroll": Unroll, "smc": SMC, "gibbs": Gibbs}


def interpreter(name: str, **options: Any) -> Interpreter:
    """Build a registered interpreter by name with its options."""
    cls = INTERPRETERS.get(name.lower()) if isinstance(name, str) else None
    if cls is None:
        raise UnknownInterpreterError(
            f"unknown interpreter {name!r}; choose one of {sorted(INTERPRETERS)} or pass an "
            "Interpreter object"
        )
    try:
        return cls(**options)
    except TypeError as err:
        raise UnknownInterpreterError(
            f"interpreter {name!r}: bad options {options}: {err}"
        ) from None


def as_interpreter(spec: Any) -> Interpreter:
    """An Interpreter from an object, a name, or a (name, options) pair."""
    if isinstance(spec, Interpreter):
        return spec
    if isinstance(spec, str):
        return interpreter(spec)
    if isinstance(spec, tuple) and len(spec) == 2 and isinstance(spec[1], dict):
        return interpreter(spec[0], **spec[1])
    raise UnknownInterpreterError(
        f"not an interpreter: {spec!r}; pass a name ({sorted(INTERPRETERS)}), a "
        "(name, options) pair, or an Interpreter object"
    )


__all__ = [
    "INTERPRETERS",
    "Gibbs",
    "GibbsResult",
    "Interpreter",
    "SMC",
    "SMCResult",
    "Unroll",
    "as_interpreter",
    "interpreter",
]
