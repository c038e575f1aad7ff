"""Interpreters give the effects their meaning; choose one at run time by object or name.

``INTERPRETERS`` is a :class:`rimppl.registry.Registry` (``INTERPRETERS.names()`` lists them);
an unknown name or a bad option raises :class:`~rimppl.errors.UnknownInterpreterError` with a
message naming it. SMC and Gibbs results answer one protocol,
:class:`~rimppl.interpreters.base.WeightedResult`: ``estimate(fn)``, ``log_weights``, ``ess``,
``failed``.

>>> import rimppl as rim
>>> smc = rim.interpreter("smc", particles=64, resampler="residual")
>>> smc.particles, smc.resampler
(64, 'residual')
>>> rim.interpreter("smc", particles="8")
Traceback (most recent call last):
...
rimppl.errors.InterpreterOptionError: SMC(particles=...) must be an int >= 1, got '8' (str)
"""

from __future__ import annotations

from typing import Any

from rimppl.errors import UnknownInterpreterError
from rimppl.interpreters.base import (
    Interpreter,
    UnknownInterpreterNameError,
    WeightedResult,
)
from rimppl.interpreters.gibbs import Gibbs, GibbsResult
from rimppl.interpreters.smc import SMC, SMCResult
from rimppl.interpreters.unroll import Unroll
from rimppl.registry import Registry, UnknownNameError

INTERPRETERS = Registry("interpreter")
INTERPRETERS.register("unroll", Unroll, help="deterministic execution, gradients flow")
INTERPRETERS.register("smc", SMC, help="sequential Monte Carlo: particles, weights, resampling")
INTERPRETERS.register("gibbs", Gibbs, help="the program is one sweep of many chains")


def interpreter(name: str, **options: Any) -> Interpreter:
    """Build a registered interpreter by name with its options."""
    try:
        cls = INTERPRETERS.get(name.lower() if isinstance(name, str) else name)
    except UnknownNameError as err:
        raise UnknownInterpreterNameError(f"{err}, or pass an Interpreter object") from None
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
        f"not an interpreter: {spec!r}; pass a name ({INTERPRETERS.names()}), a "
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
    "WeightedResult",
    "as_interpreter",
    "interpreter",
]
