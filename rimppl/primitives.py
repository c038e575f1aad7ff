"""The three effect primitives of a Recursive Inference Machine: solve, generate, reweight.

Each primitive sends a Pyro message of its own type ("solve", "generate", "reweight") through
``pyro.poutine.runtime.apply_stack``, so Pyro handlers (``block``, ``scale``, ``mask``) and
rimppl's interpreters see them like any Pyro site. The message carries the handler that the
active Machine binds to the site's name in ``msg["fn"]``; an interpreter decides what the
handler's output *means* (a mean, a proposal sample, a log-weight).

A site that no interpreter handles (for example one hidden by ``poutine.block``) is evaluated
by its handler alone: a distribution (or :class:`~rimppl.Gaussian`) gives its mean and a
reweight's log-weight is dropped.

>>> import torch, rimppl as rim
>>> @rim.program
... def halve(x):
...     return rim.reweight("x", rim.solve("x", x), x)
>>> machine = rim.Machine(halve, solve=lambda x: x / 2)
>>> machine(torch.ones(2))
tensor([0.5000, 0.5000])
"""

from __future__ import annotations

from typing import Any

import torch
from torch.distributions import Distribution

from rimppl import _runtime
from rimppl.errors import RimError, SiteShapeError, UnsupportedSiteError
from rimppl.gaussian import Gaussian
from rimppl.weighted import Weighted

SITE_TYPES = ("solve", "generate", "reweight")


def solve(name: str, *args: Any) -> Any:
    """Propose an update of the state ``name`` (the paper's Solver S).

    The bound solve handler is called with ``args`` and returns a tensor or a
    ``torch.distributions.Distribution``; the interpreter takes its mean (Unroll) or samples it
    (SMC proposals, Gibbs full conditionals).
    """
    return _effect("solve", name, args)


def generate(name: str, *args: Any) -> Any:
    """Propose an update of the solution ``name`` (the paper's Generator G).

    Same contract as :func:`solve`; under Gibbs the generate values are the estimand.
    """
    return _effect("generate", name, args)


def reweight(name: str, candidate: Any, previous: Any, *context: Any) -> Any:
    """Weigh a ``candidate`` update against the ``previous`` value (the paper's Reweighter R).

    The bound reweight handler is called as ``handler(candidate, previous, *context)`` and
    returns the reweighted value, or a :class:`~rimppl.Weighted` value with a log-weight
    increment per batch row. With no handler bound the Reweighter is the identity.
    """
    if isinstance(candidate, torch.Tensor) or isinstance(previous, torch.Tensor):
        c_shape = getattr(candidate, "shape", type(candidate).__name__)
        p_shape = getattr(previous, "shape", type(previous).__name__)
        if c_shape != p_shape:
            raise SiteShapeError(
                f"reweight site {name!r}: candidate {tuple_or(c_shape)} and previous "
                f"{tuple_or(p_shape)} disagree in shape; a Reweighter weighs a candidate against "
                "the value it replaces, so pass tensors of one shape (context goes after them)"
            )
    return _effect("reweight", name, (candidate, previous) + context)


def tuple_or(shape: Any) -> str:
    return str(tuple(shape)) if isinstance(shape, torch.Size) else str(shape)


def point_value(
    value: Distribution | Gaussian, type_: str, name: str, *, sampled_elsewhere: bool = True
) -> torch.Tensor:
    """The deterministic reading of a distribution a handler returned: its mean.

    Categorical has no mean (torch fills it with NaN): return a tensor, a OneHotCategorical or
    probabilities instead. ``sampled_elsewhere=False`` where no interpreter samples the site
    (Gibbs averages its generate sites), so the error does not suggest one.
    """
    if type(value) is Gaussian:
        return value.mean
    if isinstance(value, torch.distributions.Categorical):
        hint = (" (or run a sampling interpreter such as 'smc' or 'gibbs')" if sampled_elsewhere
                else "")  # fmt: skip
        raise UnsupportedSiteError(
            f"{type_} site {name!r} returned a Categorical, whose mean is undefined, to an "
            "interpreter that needs a point value; return its probs, a OneHotCategorical, or a "
            f"tensor{hint}"
        )
    try:
        return value.mean
    except NotImplementedError:
        raise UnsupportedSiteError(
            f"{type_} site {name!r} returned {type(value).__name__}, which has no mean, to an "
            "interpreter that needs a point value; return a tensor instead"
        ) from None


def _unbound(type_: str, name: str) -> RimError:
    return RimError(
        f"rim.{type_}({name!r}) ran outside a Machine, so no handler is bound to it: run the "
        f"program through rim.Machine(program, {type_}=...)"
    )


def _effect(type_: str, name: str, args: tuple) -> Any:
    if not isinstance(name, str):
        raise TypeError(f"rim.{type_}: the site name must be a str, got {type(name).__name__}")
    local = _runtime.LOCAL
    if not local.bindings:
        raise _unbound(type_, name)
    fn = local.bindings[-1](type_, name)
    occurrence = 0
    if local.counters:
        counts = local.counters[-1]
        key = (type_, name)
        occurrence = counts.get(key, 0)
        counts[key] = occurrence + 1
    depth = _runtime.pyro_depth()
    if depth:
        local.floor = depth  # a machine run inside the handler hides these
        msg = {
            "type": type_,
            "name": name,
            "fn": fn,
            "is_observed": False,
            "args": args,
            "kwargs": {},
            "value": None,
            "scale": 1.0,
            "mask": None,
            "cond_indep_stack": (),
            "done": False,
            "stop": False,
            "continuation": None,
            "infer": {},
            # rimppl's own fields: which occurrence of (type, name) this is, the log-weight
            # increment an interpreter read off a reweight handler, and the interpreter
            # messenger that gave the site its value (outer interpreters leave it alone).
            "occurrence": occurrence,
            "log_weight": None,
            "interpreter": None,
        }
        _runtime.apply_stack(msg)  # type: ignore[arg-type]
        value = msg["value"]
    else:
        value = fn(*args)
    if isinstance(value, torch.Tensor):
        return value
    # Nobody interpreted the site: settle the handler's output deterministically.
    if isinstance(value, Weighted):
        return value.value
    if isinstance(value, (Distribution, Gaussian)):
        return point_value(value, type_, name)
    return value
