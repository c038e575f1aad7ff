"""Unroll: deterministic execution of a program; gradients flow through every site.

Distributions (and ``rim.Gaussian``) returned by solve/generate handlers contribute their mean;
reweight log-weights are recorded on the message (traces show them) but change nothing.

>>> import torch, rimppl as rim
>>> @rim.program
... def step(x, z):
...     return rim.reweight("z", rim.solve("z", x, z), z)
>>> m = rim.Machine(step, solve=lambda x, z: torch.distributions.Normal(x + z, 1.0))
>>> m.run("unroll", torch.ones(2), torch.ones(2))
tensor([2., 2.])
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch.distributions import Distribution

from rimppl.gaussian import Gaussian
from rimppl.interpreters.messenger import Interpreter, InterpreterMessenger
from rimppl.primitives import point_value


class UnrollMessenger(InterpreterMessenger):
    def _pyro_solve(self, msg: dict) -> None:
        value = self._call(msg)
        if type(value) is Gaussian:
            value = value.mean
        elif not isinstance(value, torch.Tensor) and isinstance(value, Distribution):
            value = point_value(value, msg["type"], msg["name"])
        msg["value"] = value
        msg["done"] = True

    _pyro_generate = _pyro_solve

    def _pyro_reweight(self, msg: dict) -> None:
        msg["value"] = self._split(msg, self._call(msg))
        msg["done"] = True


class Unroll(Interpreter):
    """Deterministic unrolled execution: returns the program's own return value."""

    name = "unroll"

    def run(self, execute: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        with UnrollMessenger():
            return execute(*args, **kwargs)
