"""``@rim.program``: any Python function that uses the primitives becomes a RIM program.

A program is plain control flow (loops, conditionals, helper functions); the same site name may
occur many times, and every occurrence is numbered, per (type, name), from 0 in each execution.
Helper programs called inside a program share its numbering; a Machine run inside a handler
numbers its own sites from 0 (each Machine execution starts a fresh count).

>>> import torch, rimppl as rim
>>> @rim.program
... def rim_loop(x, y, z, *, cycles=2, steps=3):
...     for _ in range(cycles):
...         for _ in range(steps):
...             z = rim.reweight("z", rim.solve("z", x, y, z), z)
...         y = rim.reweight("y", rim.generate("y", y, z), y)
...     return y
>>> machine = rim.Machine(rim_loop, solve=lambda x, y, z: (x + y + z) / 3,
...                       generate=lambda y, z: (y + z) / 2)
>>> machine(torch.ones(1), torch.zeros(1), torch.zeros(1))
tensor([0.4280])
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from rimppl import _runtime


class Program:
    """A RIM program: a callable whose ``solve``/``generate``/``reweight`` sites are numbered."""

    def __init__(self, fn: Callable[..., Any]):
        if not callable(fn):
            raise TypeError(f"rim.program needs a function, got {type(fn).__name__}")
        self.fn = fn
        functools.update_wrapper(self, fn)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        counters = _runtime.LOCAL.counters
        if counters:
            return self.fn(*args, **kwargs)  # a helper program: share the caller's numbering
        counters.append({})
        try:
            return self.fn(*args, **kwargs)
        finally:
            counters.pop()

    def __repr__(self) -> str:
        return f"rim.program({getattr(self.fn, '__qualname__', self.fn)!r})"


def program(fn: Callable[..., Any]) -> Program:
    """Decorate a function as a RIM program (see the module docstring)."""
    if isinstance(fn, Program):
        return fn
    return Program(fn)
