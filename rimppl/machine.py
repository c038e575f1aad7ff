"""A Machine binds handlers to a program's sites and runs it under an interpreter.

For each primitive kind the Machine takes one handler (used at every site of that kind) or a
mapping from site name to handler. Handlers are ``nn.Module``s or plain callables; the Machine
is an ``nn.Module`` itself, so the handlers' parameters train, move with ``.to(device)`` and
save with ``state_dict``. A reweight site with no handler is the identity Reweighter.

>>> import torch, rimppl as rim
>>> @rim.program
... def step(x, z):
...     return rim.reweight("z", rim.solve("z", x, z), z)
>>> machine = rim.Machine(step, solve=torch.nn.Bilinear(2, 2, 2))   # solve(x, z)
>>> out = machine(torch.ones(3, 2), torch.zeros(3, 2))          # Unroll by default
>>> out.shape
torch.Size([3, 2])
>>> res = machine.run(rim.SMC(particles=4), torch.ones(3, 2), torch.zeros(3, 2))
>>> res.values.shape                                            # (batch, particles, ...)
torch.Size([3, 4, 2])

Runs are thread-safe and may nest: a machine called from another machine's handler is run
by its own interpreter alone (see :mod:`rimppl._runtime`); runs from different threads are
serialised by one process-wide lock, because Pyro's handler stack is shared by all threads.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable, Mapping
from typing import Any

from torch import nn

from rimppl import _runtime
from rimppl.errors import MissingHandlerError
from rimppl.program import Program, program


class UnusedHandlerWarning(UserWarning):
    """A handler bound to a site name that no site of its kind used in a whole run."""


def _identity(candidate: Any, previous: Any, *context: Any) -> Any:
    return candidate


class Machine(nn.Module):
    """A program with handlers bound to its ``solve``, ``generate`` and ``reweight`` sites.

    Args:
        program: a ``@rim.program`` (a plain function is wrapped).
        solve, generate, reweight: a handler, or a mapping ``{site name: handler}``.
        interpreter: what ``machine(...)`` runs under: a name or an Interpreter object.
    """

    def __init__(
        self,
        program_: Callable[..., Any],
        *,
        solve: Callable | Mapping[str, Callable] | None = None,
        generate: Callable | Mapping[str, Callable] | None = None,
        reweight: Callable | Mapping[str, Callable] | None = None,
        interpreter: Any = "unroll",
    ):
        super().__init__()
        self.program: Program = program(program_)
        self._plain: dict[str, Any] = {}  # non-Module handlers, per kind
        for kind, spec in (("solve", solve), ("generate", generate), ("reweight", reweight)):
            self._bind_kind(kind, spec)
        from rimppl.interpreters import as_interpreter  # machine sits above interpreters

        self.interpreter = as_interpreter(interpreter)
        self._cache: dict[tuple[str, str], Callable] = {}
        self._unused_said = False

    def _bind_kind(self, kind: str, spec: Any) -> None:
        if spec is None:
            self._plain[kind] = None
        elif isinstance(spec, Mapping):
            modules, plain = nn.ModuleDict(), {}
            for name, handler in spec.items():
                if not isinstance(name, str):
                    raise TypeError(f"{kind} handler names must be str, got {name!r}")
                if not callable(handler):
                    raise TypeError(f"{kind} handler for {name!r} is not callable: {handler!r}")
                if isinstance(handler, nn.Module):
                    modules[name] = handler
                else:
                    plain[name] = handler
            setattr(self, f"{kind}_handlers", modules)
            self._plain[kind] = plain
        elif callable(spec):
            if isinstance(spec, nn.Module):
                setattr(self, f"{kind}_handler", spec)
                self._plain[kind] = spec
            else:
                self._plain[kind] = spec
        else:
            raise TypeError(f"{kind}= must be a callable or a mapping of callables, got {spec!r}")

    def handler(self, type_: str, name: str) -> Callable:
        """The handler bound to site ``name`` of kind ``type_`` (identity for reweight)."""
        key = (type_, name)
        found = self._cache.get(key)
        if found is not None:
            return found
        spec = self._plain.get(type_)
        if isinstance(spec, dict):
            modules = getattr(self, f"{type_}_handlers")
            found = modules[name] if name in modules else spec.get(name)
        else:
            found = spec
        if found is None:
            if type_ == "reweight":
                found = _identity
            else:
                hint = ""
                if isinstance(spec, dict):
                    known = sorted(set(spec) | set(getattr(self, f"{type_}_handlers")))
                    hint = f" (bound {type_} sites: {known})"
                raise MissingHandlerError(
                    f"{type_} site {name!r} has no handler{hint}: pass "
                    f"rim.Machine(program, {type_}=handler) or {type_}={{{name!r}: handler}}"
                )
        self._cache[key] = found
        return found

    def execute(self, *args: Any, **kwargs: Any) -> Any:
        """Run the program once with this machine's handlers bound (no interpreter pushed).

        Each execution numbers its sites from 0, also when it runs inside another machine.
        """
        local = _runtime.LOCAL
        local.bindings.append(self.handler)
        local.counters.append({})
        local.floor = _runtime.pyro_depth()
        try:
            out = self.program(*args, **kwargs)
        finally:
            local.counters.pop()
            local.bindings.pop()
        if not self._unused_said:
            self._say_unused()
        return out

    def _say_unused(self) -> None:
        """Warn (once per machine) about handlers bound by name that no site of their kind
        has used after a whole execution: a misspelt name would otherwise leave its site on
        the default (a reweight site on the identity) without a word."""
        self._unused_said = True
        lines = []
        for kind in ("solve", "generate", "reweight"):
            spec = self._plain.get(kind)
            if not isinstance(spec, dict):
                continue
            bound = set(spec) | set(getattr(self, f"{kind}_handlers"))
            ran = {name for k, name in self._cache if k == kind}
            unused = sorted(bound - ran)
            if unused:
                lines.append(f"{kind} handler(s) {unused} (the {kind} sites that ran: "
                             f"{sorted(ran)})")  # fmt: skip
        if lines:
            warnings.warn(
                f"rim.Machine({self.program!r}): no site used the {'; '.join(lines)}: a "
                "misspelt site name leaves its site on the default",
                UnusedHandlerWarning,
                stacklevel=_caller_level(),
            )

    def run(self, interpreter: Any, *args: Any, **kwargs: Any) -> Any:
        """Run the program under ``interpreter`` (a name such as ``"smc"`` or an object)."""
        from rimppl.interpreters import as_interpreter

        interp = as_interpreter(interpreter)
        with _runtime.run_scope():
            return interp.run(self.execute, *args, **kwargs)

    def forward(self, *args: Any, **kwargs: Any) -> Any:
        with _runtime.run_scope():
            return self.interpreter.run(self.execute, *args, **kwargs)

    def extra_repr(self) -> str:
        return f"program={self.program!r}, interpreter={self.interpreter!r}"


def _caller_level() -> int:
    """The ``stacklevel`` (seen from a function of this module calling ``warnings.warn``)
    of the first frame outside rimppl, torch and pyro: the user's line, whatever the
    interpreter's depth."""
    import pyro
    import torch

    roots = tuple(os.path.dirname(m.__file__) for m in (pyro, torch)) + (
        os.path.dirname(os.path.abspath(__file__)),
    )
    frame, level = sys._getframe(2), 2  # level 1: the function that warns
    while frame is not None and frame.f_code.co_filename.startswith(roots):
        frame, level = frame.f_back, level + 1
    return level
