"""Interpreters give the effects their meaning; choose one at run time by object or name.

``INTERPRETERS`` is a :class:`rimppl.registry.Registry` (``INTERPRETERS.names()`` lists them);
an unknown name or a bad option raises :class:`~rimppl.errors.UnknownInterpreterError` with a
message naming it. SMC and Gibbs results answer one protocol,
:class:`~rimppl.interpreters.result.WeightedResult`: ``estimate(fn)``, ``log_weights``, ``ess``,
``failed``.

>>> import rimppl as rim
>>> smc = rim.interpreter("smc", particles=64, resampler="residual")
>>> smc.particles, smc.resampler
(64, 'residual')
>>> rim.interpreter("smc", particles="8")
Traceback (most recent call last):
...
rimppl.errors.InterpreterOptionError: SMC(particles=...) must be an int >= 1, got '8' (str)

Writing an interpreter
----------------------
An interpreter is two objects, one file each here (``unroll.py`` is the smallest):

1. An :class:`~rimppl.interpreters.messenger.Interpreter` subclass: its options are checked in
   ``__init__`` (:mod:`~rimppl.interpreters.options`) and kept as attributes, and
   ``run(execute, *args, **kwargs)`` enters the messenger around ``execute(*args, **kwargs)``,
   which runs the program once with the Machine's handlers bound, and returns the result. A
   batched interpreter repeats the inputs for its rows first (:mod:`~rimppl.interpreters.
   batching`: B problems, R rows each, row b*R + r).
2. An :class:`~rimppl.interpreters.messenger.InterpreterMessenger` subclass with a method
   ``_pyro_<type>(msg)`` for each site type it handles ("solve", "generate", "reweight",
   Pyro's "sample"), run on the way in, and optionally ``_pyro_post_<type>(msg)``, run on the
   way out, after outer ``poutine.scale``/``mask`` have set ``msg["scale"]``/``msg["mask"]``.

The message. It reads ``msg["type"]``, ``msg["name"]``, ``msg["occurrence"]`` (the how-manieth
site of that type and name in this run), ``msg["fn"]`` (the bound handler; ``self._call(msg)``
is its output for the site's ``msg["args"]``) and, at ``pyro.sample`` sites,
``msg["is_observed"]``. The pre-step must set ``msg["value"]`` (what the program receives) and
``msg["done"] = True``; it may set ``msg["log_weight"]`` (``self._split(msg, out)`` unpacks a
:class:`~rimppl.Weighted` output into the value and the log-weight). It never sets
``msg["stop"]``: outer traces see every site. A message that arrives done was handled by an
inner interpreter and is left alone (the base class sees to that).

Weights. To weigh rows, extend :class:`~rimppl.interpreters.weighing.WeighingMessenger`
instead: it samples latent and scores observed ``pyro.sample`` sites, and hands every site's
log-weight to ``weigh(msg, lw)`` as one (rows,) tensor, shape-checked, masked and scaled, with
``on_nan="raise"`` handled; the subclass sets ``who`` and ``row_kind`` (for messages) and
defines ``problems`` (B) and ``weigh``. :class:`~rimppl.interpreters.resampling.ResampleRule`
decides when to resample, ``RESAMPLERS`` how.

The result. A weighing interpreter's result answers ``WeightedResult``: ``estimate(fn=None)``
(B, ...), ``log_weights``, ``ess`` (last dim B) and ``failed`` (B,), with NaN estimates for
failed problems (see :mod:`~rimppl.interpreters.result`). ``INTERPRETERS.register(name, cls)``
makes it available by name.

A complete example, importance sampling with the handlers' distributions as proposals, checked
against the exact log-evidence and posterior mean of z ~ N(0, 1), obs ~ N(z, 1):

>>> import math, torch
>>> from dataclasses import dataclass
>>> from torch.distributions import Normal
>>> from rimppl.interpreters.batching import batch_size, expand_inputs, unflatten
>>> from rimppl.interpreters.result import weighted_mean
>>> class ISMessenger(WeighingMessenger):
...     who, row_kind = "IS", "particle"
...     def __init__(self, batch, particles):
...         super().__init__(batch * particles, on_nan="fail")
...         self.batch, self.log_w = batch, torch.zeros(batch, particles)
...     @property
...     def problems(self):
...         return self.batch
...     def _pyro_solve(self, msg):                   # the handler gives a proposal: draw
...         msg["value"] = self._call(msg).sample()
...         msg["done"] = True
...     def _pyro_reweight(self, msg):                # Weighted -> value, msg["log_weight"]
...         msg["value"] = self._split(msg, self._call(msg))
...         msg["done"] = True
...     def weigh(self, msg, lw):                     # (B*K,), checked, masked and scaled
...         self.log_w += lw.view_as(self.log_w)
>>> @dataclass
... class ISResult:                                   # answers WeightedResult
...     values: torch.Tensor                          # (B, K) the program's return value
...     log_w: torch.Tensor                           # (B, K) unnormalised
...     @property
...     def log_weights(self):
...         return self.log_w.log_softmax(-1)
...     @property
...     def log_evidence(self):
...         return self.log_w.logsumexp(-1) - math.log(self.log_w.shape[-1])
...     @property
...     def failed(self):
...         return ~self.log_evidence.isfinite()
...     @property
...     def ess(self):
...         return torch.where(self.failed, 0.0, 1 / self.log_weights.exp().square().sum(-1))
...     def estimate(self, fn=None):
...         v = self.values if fn is None else fn(self.values)
...         return weighted_mean(self.log_weights.exp(), v, (1,))   # NaN if failed
>>> class IS(Interpreter):
...     name = "is"
...     def __init__(self, particles):
...         self.particles = particles
...     def run(self, execute, *args, **kwargs):
...         batch, _ = batch_size(args, kwargs, "IS")
...         args, kwargs = expand_inputs((args, kwargs), self.particles)
...         with ISMessenger(batch, self.particles) as messenger:
...             out = execute(*args, **kwargs)
...         return ISResult(unflatten(out, batch, self.particles), messenger.log_w)
>>> @rim.program
... def model(obs):
...     z = rim.solve("z", obs)
...     return rim.reweight("obs", z, z, obs)
>>> m = rim.Machine(model, solve=lambda obs: Normal(torch.zeros_like(obs), 1.0),
...                 reweight=lambda z, _, obs: rim.Weighted(z, Normal(z, 1.0).log_prob(obs)))
>>> _ = torch.manual_seed(0)
>>> obs = torch.tensor([-1.0, 0.0, 2.0])
>>> res = m.run(IS(particles=100_000), obs)
>>> isinstance(res, rim.WeightedResult)
True
>>> exact = Normal(0.0, math.sqrt(2.0)).log_prob(obs)          # log p(obs), analytically
>>> bool((res.log_evidence - exact).abs().max() < 0.02)
True
>>> bool((res.estimate() - obs / 2).abs().max() < 0.02)       # E[z | obs] = obs / 2
True
"""

from __future__ import annotations

from typing import Any

from rimppl.errors import UnknownInterpreterError
from rimppl.interpreters.gibbs import Gibbs, GibbsResult
from rimppl.interpreters.messenger import Interpreter, InterpreterMessenger
from rimppl.interpreters.options import UnknownInterpreterNameError
from rimppl.interpreters.result import WeightedResult
from rimppl.interpreters.smc import SMC, SMCResult
from rimppl.interpreters.unroll import Unroll
from rimppl.interpreters.weighing import WeighingMessenger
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
    "InterpreterMessenger",
    "SMC",
    "SMCResult",
    "Unroll",
    "WeighingMessenger",
    "WeightedResult",
    "as_interpreter",
    "interpreter",
]
