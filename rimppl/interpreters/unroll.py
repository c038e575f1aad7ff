"""Unroll: deterministic execution of a program; gradients flow through every site.

Distributions (and ``rim.Gaussian``) returned by solve/generate handlers contribute their mean;
reweight log-weights are recorded on the message (traces show them) but change nothing.

``Unroll(draw=True)`` is the same execution with every stochastic proposal *drawn* instead:
a ``rim.Gaussian`` (or any reparameterisable distribution) gives one reparameterised draw
``loc + scale * eps``, so gradients reach both the mean and the scale. This is how a reasoner
is trained as a stochastic program (``rimppl train --set noise=...``): the same proposals SMC
samples at test time, with gradients through the draw. Handlers that return tensors are
untouched, so a program without noisy handlers computes exactly what ``Unroll()`` computes.

>>> import torch, rimppl as rim
>>> @rim.program
... def step(x, z):
...     return rim.reweight("z", rim.solve("z", x, z), z)
>>> m = rim.Machine(step, solve=lambda x, z: torch.distributions.Normal(x + z, 1.0))
>>> m.run("unroll", torch.ones(2), torch.ones(2))
tensor([2., 2.])
>>> sigma = torch.tensor(0.5, requires_grad=True)
>>> noisy = rim.Machine(step, solve=lambda x, z: rim.Gaussian(x + z, sigma))
>>> noisy.run(rim.interpreter("unroll", draw=True), torch.ones(2), torch.ones(2)).sum().backward()
>>> sigma.grad is not None                        # the gradient reached the scale
True
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch.distributions import Distribution

from rimppl.errors import UnsupportedSiteError
from rimppl.gaussian import Gaussian
from rimppl.interpreters.messenger import Interpreter, InterpreterMessenger
from rimppl.interpreters.options import bool_option
from rimppl.primitives import point_value


class UnrollMessenger(InterpreterMessenger):
    def __init__(self, draw: bool = False) -> None:
        super().__init__()
        self.draw = draw

    def _pyro_solve(self, msg: dict) -> None:
        value = self._call(msg)
        if type(value) is Gaussian:
            value = value.rsample() if self.draw else value.mean
        elif not isinstance(value, torch.Tensor) and isinstance(value, Distribution):
            value = (
                _drawn(value, msg) if self.draw else point_value(value, msg["type"], msg["name"])
            )
        msg["value"] = value
        msg["done"] = True

    _pyro_generate = _pyro_solve

    def _pyro_reweight(self, msg: dict) -> None:
        msg["value"] = self._split(msg, self._call(msg))
        msg["done"] = True


def _drawn(value: Distribution, msg: dict) -> torch.Tensor:
    if not value.has_rsample:
        raise UnsupportedSiteError(
            f"{msg['type']} site {msg['name']!r} returned {type(value).__name__}, which has no "
            "reparameterised draw, to Unroll(draw=True): return a rim.Gaussian (or another "
            "reparameterisable distribution), or run Unroll() for its mean"
        )
    return value.rsample()


class Unroll(Interpreter):
    """Unrolled execution: returns the program's own return value. ``draw``: stochastic
    proposals give a reparameterised draw instead of their mean (see the module doc)."""

    name = "unroll"

    def __init__(self, draw: bool = False) -> None:
        self.draw = bool_option("Unroll", "draw", draw)

    def run(self, execute: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        with UnrollMessenger(self.draw):
            return execute(*args, **kwargs)
