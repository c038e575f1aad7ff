"""What every interpreter shares: a Pyro messenger that gives the primitives a meaning, the
weighing of sites (one implementation for SMC and Gibbs), the result protocol, option checks
and helpers for batched inputs.

An interpreter is chosen at run time. ``run(execute, *args, **kwargs)`` receives ``execute``,
a callable that runs the program once with its handlers bound (a Machine's ``execute``), so an
interpreter knows nothing of programs, machines or models.

Weights. A reweight handler's :class:`~rimppl.Weighted` log-weight and an observed
``pyro.sample`` site's ``log_prob`` are a site's log-weight increment: one entry per batch row
(extra dims of an observed site are summed), masked by ``poutine.mask`` (a masked entry adds 0,
whatever its value) and multiplied by ``poutine.scale``. Increments are normalised per problem
by their maximum before they meet the running weights, so a constant added to every row of a
problem changes the log-evidence by that constant and nothing else, whatever its size.

Failure. A problem whose rows all have log-weight -inf is impossible: its log-evidence is -inf,
its estimate NaN and ``failed`` marks it; a NaN or +inf log-weight fails its problem the same
way (log-evidence NaN) or, with ``on_nan="raise"``, raises :class:`~rimppl.errors.
InvalidWeightError` naming the site and the problems. The other problems of a batch are
computed as if the failed one were not there.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import torch
from pyro.poutine.messenger import Messenger
from torch.utils._pytree import tree_flatten, tree_map

from rimppl.errors import (
    InterpreterOptionError,
    InvalidWeightError,
    SiteShapeError,
    UnknownInterpreterError,
)
from rimppl.registry import Registry, UnknownNameError
from rimppl.weighted import Weighted

ON_NAN = ("fail", "raise")
_SCALARS = (int, float, complex, str, bool, type(None))


class Interpreter:
    """Base class: subclasses set ``name`` and implement ``run``."""

    name = "interpreter"

    def run(self, execute: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        raise NotImplementedError

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({opts})"


@runtime_checkable
class WeightedResult(Protocol):
    """What an SMC or Gibbs result answers, per problem of the batch (B problems).

    - ``estimate(fn=None)``: (B, ...) the self-normalised estimate of ``fn(values)``:
      SMC weighs its particles, Gibbs its kept (sweep, chain) states. ``fn`` maps what the
      interpreter keeps (SMC: the program's return value, (B, K, ...) tensors; Gibbs: the
      dict of kept generate values, (S, B, C, ...) tensors) to one tensor of that layout.
      NaN for a failed problem, never a silent finite number.
    - ``log_weights``: the log-weights behind the estimate (SMC (B, K), Gibbs (S, B, C)).
    - ``ess``: effective sample sizes, last dim B (SMC: (S, B) after each weighted step;
      Gibbs: (B,) of all kept states); 0 for a failed problem.
    - ``failed``: (B,) bool, problems whose weights died (all -inf) or turned NaN/+inf.
    """

    log_weights: torch.Tensor
    failed: torch.Tensor

    @property
    def ess(self) -> torch.Tensor: ...

    def estimate(self, fn: Any = None) -> torch.Tensor: ...


def weighted_mean(weights: torch.Tensor, values: torch.Tensor, dims: tuple[int, ...]):
    """sum over ``dims`` of weights * values, weights (..) broadcast over the values' event
    dims; integer values are averaged in the weights' dtype."""
    if not values.is_floating_point() and not values.is_complex():
        values = values.to(weights.dtype)
    w = weights.reshape(weights.shape + (1,) * (values.dim() - weights.dim())).to(values.dtype)
    return (w * values).sum(dims)


# -- the messenger ------------------------------------------------------------------------
class InterpreterMessenger(Messenger):
    """Computes a site's value in the pre-step (so outer traces see it) and marks it done.

    The pre-step never sets ``msg["stop"]``: sites stay visible to every handler outside. A
    message that arrives done was given its value by another interpreter (an inner one):
    this one neither computes, tracks nor weighs it. Dispatch goes through a table of bound
    methods built once, rather than Pyro's per-message ``getattr``: interpreters sit on the
    hot path of every site.
    """

    def __init__(self) -> None:
        super().__init__()
        self._pre = {}
        self._post = {}
        for kind in ("solve", "generate", "reweight", "sample"):
            if (method := getattr(self, f"_pyro_{kind}", None)) is not None:
                self._pre[kind] = method
            if (method := getattr(self, f"_pyro_post_{kind}", None)) is not None:
                self._post[kind] = method

    def _process_message(self, msg: dict) -> None:
        if msg["done"]:
            return
        method = self._pre.get(msg["type"])
        if method is not None:
            method(msg)
            msg["interpreter"] = self

    def _postprocess_message(self, msg: dict) -> None:
        if msg.get("interpreter") is not self:
            return
        method = self._post.get(msg["type"])
        if method is not None:
            method(msg)

    def _call(self, msg: dict) -> Any:
        return msg["fn"](*msg["args"], **msg["kwargs"])

    def _split(self, msg: dict, out: Any) -> Any:
        """Store a Weighted result's log-weight in the message; return the value."""
        if isinstance(out, Weighted):
            msg["log_weight"] = out.log_weight
            return out.value
        return out


class WeighingMessenger(InterpreterMessenger):
    """An interpreter that weighs rows: SMC (rows = particles) and Gibbs (rows = chains).

    Latent ``pyro.sample`` sites are sampled, observed ones scored; every weighted site's
    increment reaches :meth:`weigh` as one (rows,) tensor, checked, masked and scaled.
    """

    who = "interpreter"
    row_kind = "row"

    def __init__(self, n_rows: int, on_nan: str) -> None:
        super().__init__()
        self.n_rows = n_rows
        self.on_nan = on_nan

    def _own(self, msg: dict, value: Any) -> Any:
        """Hook: what the interpreter does with a computed value (SMC tracks it)."""
        return value

    def _pyro_sample(self, msg: dict) -> None:
        if msg["is_observed"]:
            msg["log_weight"] = msg["fn"].log_prob(msg["value"])
        else:
            msg["value"] = self._own(msg, msg["fn"](*msg["args"], **msg["kwargs"]))
        msg["done"] = True

    # Post-step: every handler's scale and mask has been applied to the message by now.
    def _pyro_post_reweight(self, msg: dict) -> None:
        lw = msg["log_weight"] if "log_weight" in msg else None
        if lw is not None:
            lw = site_log_weight(msg, lw, self.n_rows, self.who, self.row_kind)
            if self.on_nan == "raise":
                raise_on_invalid(msg, lw, self.problems)
            self.weigh(msg, lw)

    _pyro_post_sample = _pyro_post_reweight

    @property
    def problems(self) -> int:
        raise NotImplementedError

    def weigh(self, msg: dict, lw: torch.Tensor) -> None:
        raise NotImplementedError


def site_log_weight(msg: dict, lw: Any, n_rows: int, who: str, row_kind: str) -> torch.Tensor:
    """A site's log-weight increment as one (n_rows,) tensor: checked, masked, scaled, summed."""
    if not isinstance(lw, torch.Tensor) or lw.dim() == 0 or lw.shape[0] != n_rows:
        got = tuple(lw.shape) if isinstance(lw, torch.Tensor) else type(lw).__name__
        raise SiteShapeError(
            f"{msg['type']} site {msg['name']!r}: {who} needs one log-weight per {row_kind} "
            f"row, shape ({n_rows},); got {got}"
        )
    if not lw.is_floating_point():
        lw = lw.to(torch.get_default_dtype())
    mask = msg["mask"]
    if mask is not None:
        lw = torch.where(_align(mask, lw, msg, "mask"), lw, 0.0)
    scale = msg["scale"]
    if not (type(scale) is float and scale == 1.0):
        lw = lw * _align(scale, lw, msg, "scale")
    if lw.dim() > 1:
        lw = lw.reshape(n_rows, -1).sum(-1)  # event dims of an observed sample site
    return lw


def _align(factor: Any, lw: torch.Tensor, msg: dict, what: str) -> Any:
    """A mask or scale against a (rows, ...) log-weight: scalars as they are, tensors whose
    dim 0 is the rows aligned on the left, anything else broadcast from the right."""
    if not isinstance(factor, torch.Tensor):
        return factor
    factor = factor.to(lw.device)
    if factor.dim() > 0 and factor.shape[0] == lw.shape[0] and factor.dim() <= lw.dim():
        factor = factor.reshape(factor.shape + (1,) * (lw.dim() - factor.dim()))
    try:
        ok = torch.broadcast_shapes(factor.shape, lw.shape) == lw.shape
    except RuntimeError:
        ok = False
    if not ok:
        raise SiteShapeError(
            f"{msg['type']} site {msg['name']!r}: a poutine.{what} of shape "
            f"{tuple(factor.shape)} does not fit the log-weight of shape {tuple(lw.shape)}; "
            "give one entry per row (or a scalar)"
        )
    return factor


def raise_on_invalid(msg: dict, lw: torch.Tensor, problems: int) -> None:
    """on_nan="raise": name the site and the problems with a NaN or +inf log-weight."""
    bad = lw.isnan() | (lw == math.inf)
    if bool(bad.any()):
        which = bad.view(problems, -1).any(-1).nonzero().flatten().tolist()
        raise InvalidWeightError(
            f"{msg['type']} site {msg['name']!r}: NaN or +inf log-weight in problem(s) "
            f"{which}; a log-weight must be a number or -inf (an impossible row). Fix the "
            "weight function, or run with on_nan='fail' to mark such problems failed"
        )


# -- per-problem normalisation ---------------------------------------------------------------
def shift_by_max(inc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(inc - m, m) with m (B, 1) the per-problem maximum, 0 where it is not finite.

    Adding the shifted increments to normalised log-weights keeps their precision whatever
    the increments' size; m goes to the log-evidence.
    """
    m = torch.nan_to_num(inc.amax(-1, keepdim=True), nan=0.0, posinf=0.0, neginf=0.0)
    return inc - m, m


def failure_value(lse: torch.Tensor) -> torch.Tensor:
    """The log-evidence of a failed problem: -inf when every row was -inf, NaN otherwise."""
    return torch.where(lse == -math.inf, -math.inf, math.nan)


# -- options ------------------------------------------------------------------------------
def int_option(who: str, key: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise InterpreterOptionError(
            f"{who}({key}=...) must be an int >= {low}, got {value!r} ({type(value).__name__})"
        )
    return int(value)


def float_option(who: str, key: str, value: Any, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not low <= value <= high:
        raise InterpreterOptionError(
            f"{who}({key}=...) must be a number in [{low}, {high}], got {value!r} "
            f"({type(value).__name__})"
        )
    return float(value)


def choice_option(who: str, key: str, value: Any, choices: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise InterpreterOptionError(f"{who}({key}={value!r}): choose one of {tuple(choices)}")
    return value


class UnknownInterpreterNameError(UnknownInterpreterError, UnknownNameError):
    """An unknown interpreter or scheme name: the registry's error and the interpreters' one."""


def registry_option(who: str, key: str, value: Any, registry: Registry) -> str:
    """A name from ``registry``; an unknown one raises the registry's message."""
    if not isinstance(value, str):
        raise InterpreterOptionError(
            f"{who}({key}=...) must be a name, one of {registry.names()}, got {value!r} "
            f"({type(value).__name__})"
        )
    try:
        registry.get(value)
    except UnknownNameError as err:
        raise UnknownInterpreterNameError(f"{who}({key}=...): {err}") from None
    return value


def bool_option(who: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise InterpreterOptionError(
            f"{who}({key}=...) must be True or False, got {value!r} ({type(value).__name__})"
        )
    return value


# -- batched inputs -----------------------------------------------------------------------
def tensor_leaves(obj: Any) -> list[torch.Tensor]:
    """The tensors in a value: itself, or the leaves of a tuple/list/dict (any pytree)."""
    if isinstance(obj, torch.Tensor):
        return [obj]
    if isinstance(obj, _SCALARS):
        return []
    return [t for t in tree_flatten(obj)[0] if isinstance(t, torch.Tensor)]


def batch_size(args: tuple, kwargs: dict, who: str) -> tuple[int, torch.device]:
    """The batch size B (dim 0 shared by every tensor input) and the inputs' device."""
    leaves = [t for t in tree_flatten((args, kwargs))[0] if isinstance(t, torch.Tensor)]
    batched = [t for t in leaves if t.dim() > 0]
    if not batched:
        raise SiteShapeError(
            f"{who} needs at least one tensor input with a batch dimension (dim 0 = problems)"
        )
    sizes = {t.shape[0] for t in batched}
    if len(sizes) != 1:
        shapes = [tuple(t.shape) for t in batched]
        raise SiteShapeError(
            f"{who} expands every tensor input along dim 0 (the batch of problems), but the "
            f"inputs disagree on it: shapes {shapes}; give every input the same leading size"
        )
    return sizes.pop(), batched[0].device


def weight_dtype(args: Any) -> torch.dtype:
    """The dtype of log-weights: the floating inputs' promoted dtype, else the default."""
    dtype = None
    for t in tree_flatten(args)[0]:
        if isinstance(t, torch.Tensor) and t.is_floating_point():
            dtype = t.dtype if dtype is None else torch.promote_types(dtype, t.dtype)
    return dtype or torch.get_default_dtype()


def expand_inputs(args: Any, copies: int) -> Any:
    """Repeat every batched tensor ``copies`` times along dim 0, problem-major (b*copies + k).

    With one problem the repeat is a stride-0 view (no copy); treat inputs as read-only.
    """

    def rep(t: Any) -> Any:
        if isinstance(t, torch.Tensor) and t.dim() > 0:
            b, rest = t.shape[0], t.shape[1:]
            return t.unsqueeze(1).expand(b, copies, *rest).reshape(b * copies, *rest)
        return t

    return tree_map(rep, args)


def unflatten(value: Any, batch: int, copies: int) -> Any:
    """Reshape every tensor with leading size batch*copies to (batch, copies, ...)."""

    def split(t: Any) -> Any:
        if isinstance(t, torch.Tensor) and t.dim() > 0 and t.shape[0] == batch * copies:
            return t.reshape(batch, copies, *t.shape[1:])
        return t

    return tree_map(split, value)
