"""Gibbs: a program is one sweep of a Markov chain; the interpreter runs many chains of it.

A Gibbs program takes the chain state as its first argument and returns the new state (any
pytree of tensors of one structure). Each tensor input is repeated ``chains`` times along dim 0
(problem-major: row b*C + c). In a sweep, solve sites *sample* the full conditionals their
handlers return; reweight sites give importance log-weights of the sweep's state (summed within
a sweep, not accumulated across sweeps); generate sites give the estimand, a distribution
contributing its mean (e.g. the predictive probabilities of a Bernoulli or OneHotCategorical).

This is TabRIM's semantics: chains over P(X), each kept state reweighted by P(e | x), and the
self-normalised estimate sum_s w_s g(x_s) / sum_s w_s of E[g(X) | e]. Folding the emission into
the conditionals instead (see :func:`rimppl.fold`) targets the same posterior without weights.

>>> import torch, rimppl as rim
>>> from torch.distributions import Normal
>>> @rim.program
... def sweep(x):                  # a standard normal, one coordinate at a time
...     x = rim.solve("x", x)
...     rim.generate("x", x)
...     return x
>>> m = rim.Machine(sweep, solve=lambda x: Normal(torch.zeros_like(x), 1.0),
...                 generate=lambda x: x ** 2)
>>> res = m.run(rim.Gibbs(chains=500, burn_in=1, samples=4), torch.zeros(3))
>>> res.samples["x"].shape          # (samples, batch, chains)
torch.Size([4, 3, 500])
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch.distributions import Distribution
from torch.utils._pytree import tree_flatten, tree_map

from rimppl.errors import RimError, SiteShapeError
from rimppl.interpreters.base import (
    Interpreter,
    InterpreterMessenger,
    batch_size,
    expand_inputs,
    unflatten,
)
from rimppl.primitives import point_value


@dataclass
class GibbsResult:
    """Kept Gibbs samples, per problem in the batch.

    samples: {generate site name: (S, B, C, ...)} the last value of each generate site in each
        kept sweep.
    log_weights: (S, B, C) log-weight of each kept state (0 without reweight sites).
    state: the final chain state, tensors reshaped to (B, C, ...).
    """

    samples: dict[str, torch.Tensor]
    log_weights: torch.Tensor
    state: Any

    def normalized_weights(self) -> torch.Tensor:
        """(S, B, C) self-normalised weights: they sum to 1 over samples and chains."""
        s, b, c = self.log_weights.shape
        lw = self.log_weights.permute(1, 0, 2).reshape(b, s * c)
        return torch.softmax(lw, -1).reshape(b, s, c).permute(1, 0, 2)

    @property
    def ess(self) -> torch.Tensor:
        """(B,) effective sample size of the kept weighted samples."""
        w = self.normalized_weights()
        return 1.0 / (w**2).sum((0, 2))

    def estimate(self, name: str | None = None) -> torch.Tensor:
        """Self-normalised weighted mean of a generate site's values, (B, ...)."""
        if name is None:
            if len(self.samples) != 1:
                raise RimError(f"GibbsResult.estimate: pass name=, one of {sorted(self.samples)}")
            (name,) = self.samples
        if name not in self.samples:
            raise RimError(f"no generate site {name!r} was kept; sites: {sorted(self.samples)}")
        v = self.samples[name]
        w = self.normalized_weights()
        w = w.reshape(w.shape + (1,) * (v.dim() - 3)).to(v.dtype)
        return (w * v).sum((0, 2))


class GibbsMessenger(InterpreterMessenger):
    def __init__(self, n_rows: int):
        super().__init__()
        self.n_rows = n_rows
        self.log_weight: torch.Tensor | float = 0.0
        self.generated: dict[str, torch.Tensor] = {}

    def _pyro_solve(self, msg: dict) -> None:
        value = self._call(msg)
        if not isinstance(value, torch.Tensor) and isinstance(value, Distribution):
            value = value.sample()
        msg["value"] = value
        msg["done"] = True

    def _pyro_generate(self, msg: dict) -> None:
        value = self._call(msg)
        if not isinstance(value, torch.Tensor) and isinstance(value, Distribution):
            value = point_value(value, "generate", msg["name"])
        msg["value"] = value
        msg["done"] = True

    def _pyro_post_generate(self, msg: dict) -> None:
        self.generated[msg["name"]] = msg["value"]

    def _pyro_reweight(self, msg: dict) -> None:
        msg["value"] = self._split(msg, self._call(msg))
        msg["done"] = True

    def _pyro_sample(self, msg: dict) -> None:
        if msg["done"]:
            return
        if msg["is_observed"]:
            msg["log_weight"] = msg["fn"].log_prob(msg["value"])
        else:
            msg["value"] = msg["fn"](*msg["args"], **msg["kwargs"])
        msg["done"] = True

    def _pyro_post_reweight(self, msg: dict) -> None:
        lw = msg.get("log_weight")
        if lw is None:
            return
        if not isinstance(lw, torch.Tensor) or lw.dim() == 0 or lw.shape[0] != self.n_rows:
            got = tuple(lw.shape) if isinstance(lw, torch.Tensor) else type(lw).__name__
            raise SiteShapeError(
                f"{msg['type']} site {msg['name']!r}: Gibbs needs one log-weight per chain "
                f"row, shape ({self.n_rows},); got {got}"
            )
        if lw.dim() > 1:
            lw = lw.reshape(self.n_rows, -1).sum(-1)
        if msg["mask"] is not None:
            lw = torch.where(torch.as_tensor(msg["mask"], device=lw.device), lw, 0.0)
        self.log_weight = self.log_weight + lw * msg["scale"]

    _pyro_post_sample = _pyro_post_reweight


class Gibbs(Interpreter):
    """Run ``chains`` chains per problem of a sweep program.

    Args:
        chains: C, chains per problem in the batch.
        burn_in: sweeps discarded before the first kept sample.
        samples: number of kept samples per chain.
        thin: keep every ``thin``-th sweep after burn-in.
        grad: run with autograd on (off by default).
    """

    name = "gibbs"

    def __init__(
        self,
        chains: int = 1,
        burn_in: int = 5,
        samples: int = 10,
        thin: int = 1,
        grad: bool = False,
    ):
        for key, val, low in (
            ("chains", chains, 1),
            ("burn_in", burn_in, 0),
            ("samples", samples, 1),
            ("thin", thin, 1),
        ):
            if not isinstance(val, int) or val < low:
                raise RimError(f"Gibbs({key}=...) must be an int >= {low}, got {val!r}")
        self.chains, self.burn_in, self.samples, self.thin = chains, burn_in, samples, thin
        self.grad = grad

    def run(self, execute: Callable[..., Any], state: Any, *args: Any, **kwargs: Any):
        batch, device = batch_size((state,) + args, kwargs, "Gibbs")
        c = self.chains
        n = batch * c
        state, args, kwargs = expand_inputs((state, args, kwargs), c)
        # The chain state is the program's to update: give it memory of its own.
        state = tree_map(lambda t: t.clone() if isinstance(t, torch.Tensor) else t, state)
        spec = [
            tuple(t.shape) if isinstance(t, torch.Tensor) else t for t in tree_flatten(state)[0]
        ]
        kept_w: list[torch.Tensor] = []
        kept: dict[str, list[torch.Tensor]] = {}
        sweeps = self.burn_in + self.samples * self.thin
        zeros = torch.zeros(n, device=device)
        with torch.set_grad_enabled(self.grad):
            for sweep in range(sweeps):
                messenger = GibbsMessenger(n)
                with messenger:
                    state = execute(state, *args, **kwargs)
                got = [
                    tuple(t.shape) if isinstance(t, torch.Tensor) else t
                    for t in tree_flatten(state)[0]
                ]
                if got != spec:
                    raise SiteShapeError(
                        "a Gibbs program is one sweep: it takes the chain state as its first "
                        "argument and returns the new state of the same structure and shapes; "
                        f"got {got} for a state of {spec}"
                    )
                after = sweep - self.burn_in
                if after >= 0 and after % self.thin == self.thin - 1:
                    lw = messenger.log_weight
                    kept_w.append(zeros + lw if isinstance(lw, float) else lw.to(zeros.dtype))
                    for name, value in messenger.generated.items():
                        kept.setdefault(name, []).append(value)
        samples = {
            name: torch.stack([unflatten(v, batch, c) for v in vals]) for name, vals in kept.items()
        }
        log_weights = torch.stack(kept_w).reshape(len(kept_w), batch, c)
        return GibbsResult(
            samples=samples, log_weights=log_weights, state=unflatten(state, batch, c)
        )
