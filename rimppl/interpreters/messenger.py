"""The two base classes an interpreter extends: :class:`Interpreter` (what a user picks at run
time) and :class:`InterpreterMessenger` (the Pyro messenger that gives each site its value).

An interpreter's ``run(execute, *args, **kwargs)`` receives ``execute``, a callable that runs
the program once with its handlers bound (a Machine's ``execute``), so an interpreter knows
nothing of programs, machines or models; it enters its messenger around ``execute``. The
messenger answers a site of type ``T`` ("solve", "generate", "reweight", Pyro's "sample") with
its method ``_pyro_T(msg)``, run before any handler outside it sees the message (so outer
traces see the value), and ``_pyro_post_T(msg)``, run on the way back out, after every outer
``poutine.scale``/``mask`` has been applied to the message. The whole contract, with a worked
interpreter, is in :mod:`rimppl.interpreters`.

>>> import torch, rimppl as rim
>>> class Doubling(InterpreterMessenger):      # every solve site gives twice its handler's
...     def _pyro_solve(self, msg):
...         msg["value"] = 2 * self._call(msg)
...         msg["done"] = True
>>> m = rim.Machine(rim.program(lambda x: rim.solve("x", x)), solve=lambda x: x + 1)
>>> with Doubling():
...     m.execute(torch.zeros(2))
tensor([2., 2.])
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pyro.poutine.messenger import Messenger

from rimppl.weighted import Weighted

SITE_KINDS = ("solve", "generate", "reweight", "sample")


class Interpreter:
    """Base class: subclasses set ``name`` and implement ``run``; options are attributes."""

    name = "interpreter"

    def run(self, execute: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        raise NotImplementedError

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({opts})"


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
        for kind in SITE_KINDS:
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
        """The bound handler's output for this site: ``msg["fn"](*args, **kwargs)``."""
        return msg["fn"](*msg["args"], **msg["kwargs"])

    def _split(self, msg: dict, out: Any) -> Any:
        """Store a Weighted result's log-weight in the message; return the value."""
        if isinstance(out, Weighted):
            msg["log_weight"] = out.log_weight
            return out.value
        return out
