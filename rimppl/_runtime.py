"""The state of the machines running in a thread, and the guard every machine run goes through.
This is the one module that touches Pyro's internals (its handler stack): everything else asks
through :func:`pyro_depth` and :func:`apply_stack`.

rimppl keeps two stacks per thread: the handler tables of the Machines executing (innermost
last) and their site occurrence counters (each Machine execution numbers its sites from 0;
helper programs called inside share the numbering). Both are thread-local, so a thread never
sees another thread's handlers.

Pyro's handler stack (``pyro.poutine.runtime._PYRO_STACK``) is one list for the whole process,
so two threads running machines at once would call each other's interpreters. Every machine
run therefore holds ``RUN_LOCK``, a process-wide re-entrant lock: runs from different threads
are serialised (each is correct; they do not overlap in time), nested runs in one thread
proceed. Pyro handlers a thread enters *outside* any run (``with poutine.scale(...):
machine.run(...)``) are still on the shared list while another thread's run holds the lock:
with several threads, enter Pyro handlers inside programs.

A run started inside a running machine (from a handler, or from a program's body) is nested:
it starts from a clean Pyro stack. The messengers that were active at the site whose handler
started it (the outer interpreter, the outer program's scale or mask, outer traces) are hidden
for the inner run's duration, so its sites are the inner interpreter's alone; messengers the
handler itself enters around the inner run stay visible to it.

>>> import torch, rimppl as rim
>>> inner = rim.Machine(rim.program(lambda x: rim.solve("m", x)), solve=lambda x: 2 * x)
>>> outer = rim.Machine(rim.program(lambda x: rim.solve("x", x)), solve=inner)
>>> outer.run(rim.SMC(particles=2), torch.ones(1)).values
tensor([[2., 2.]])
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from pyro.poutine.runtime import _PYRO_STACK, apply_stack

__all__ = ["LOCAL", "RUN_LOCK", "apply_stack", "bindings", "counters", "pyro_depth", "run_scope"]

RUN_LOCK = threading.RLock()


class _ThreadState(threading.local):
    """One per thread (``threading.local`` calls ``__init__`` in each thread on first use)."""

    def __init__(self) -> None:
        # Handler resolvers, innermost last: resolve(type, name) -> callable.
        self.bindings: list[Callable[[str, str], Callable[..., Any]]] = []
        # Occurrence counters keyed by (type, name), one per executing Machine.
        self.counters: list[dict[tuple[str, str], int]] = []
        # len(_PYRO_STACK) at the latest site: what a run nested in its handler hides.
        self.floor = 0


LOCAL = _ThreadState()


def pyro_depth() -> int:
    """How many Pyro messengers are active in the process (0: a site would meet none)."""
    return len(_PYRO_STACK)


def bindings() -> list:
    """This thread's stack of handler resolvers (innermost last)."""
    return LOCAL.bindings


def counters() -> list:
    """This thread's stack of occurrence counters (innermost last)."""
    return LOCAL.counters


@contextmanager
def run_scope() -> Iterator[None]:
    """Hold the run lock; for a nested run, hide the outer messengers (see the module doc)."""
    with RUN_LOCK:
        local = LOCAL
        if not local.bindings:  # a top-level run: the caller's Pyro handlers apply to it
            yield
            return
        floor = local.floor
        hidden = _PYRO_STACK[:floor]
        del _PYRO_STACK[:floor]
        try:
            yield
        finally:
            # Messengers leave the stack on exit, errors included: what is left is the part
            # the handler entered around the inner run. Put the outer ones back beneath it.
            _PYRO_STACK[0:0] = hidden
            local.floor = floor
