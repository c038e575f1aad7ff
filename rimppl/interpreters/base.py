"""What every interpreter shares: a Pyro messenger that gives the primitives a meaning, and
helpers for batched inputs.

An interpreter is chosen at run time. ``run(execute, *args, **kwargs)`` receives ``execute``,
a callable that runs the program once with its handlers bound (a Machine's ``execute``), so an
interpreter knows nothing of programs, machines or models.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from pyro.poutine.messenger import Messenger
from torch.utils._pytree import tree_flatten, tree_map

from rimppl.errors import SiteShapeError
from rimppl.weighted import Weighted


class Interpreter:
    """Base class: subclasses set ``name`` and implement ``run``."""

    name = "interpreter"

    def run(self, execute: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        raise NotImplementedError

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({opts})"


class InterpreterMessenger(Messenger):
    """Computes a site's value in the pre-step (so outer traces see it) and marks it done.

    The pre-step never sets ``msg["stop"]``: sites stay visible to every handler outside.
    Dispatch goes through a table of bound methods built once, rather than Pyro's per-message
    ``getattr``: interpreters sit on the hot path of every site.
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
        method = self._pre.get(msg["type"])
        if method is not None:
            method(msg)

    def _postprocess_message(self, msg: dict) -> None:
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
