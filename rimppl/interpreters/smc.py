"""SMC: Sequential Monte Carlo over a program, with importance weights and resampling.

Every tensor input is repeated ``particles`` times along dim 0 (problem-major: row b*K + k), so
handlers see one ordinary batch of B*K rows. Distributions returned by solve/generate handlers
are proposals and get sampled; reweight handlers that return a :class:`~rimppl.Weighted` value
add log-weight increments (scaled by Pyro's ``scale`` and ``mask``), and so do observed
``pyro.sample`` sites. After each weighted site the per-problem ESS is checked and the
problems below the threshold are resampled (or all, every step).

Resampling reaches *all* particle state: every particle-batched tensor that has passed through
a site (as an output or an argument) is tracked by weak reference and re-indexed in place from
its ancestors, so state reweighted at an inner site, state reweighted at an outer site and any
history the program keeps all stay on one ancestry. Python values computed from sites and kept
across a resampling event without passing through a site again are not tracked: send state
through the primitives. The interpreter keeps no trace: memory is flat in the number of steps.

>>> import torch, rimppl as rim
>>> from torch.distributions import Normal
>>> @rim.program
... def walk(x, obs):
...     for t in range(obs.shape[1]):
...         x = rim.reweight("x", rim.solve("x", x), x, obs[:, t])
...     return x
>>> m = rim.Machine(walk, solve=lambda x: Normal(x, 1.0),
...                 reweight=lambda c, p, o: rim.Weighted(c, Normal(c, 1.0).log_prob(o)))
>>> res = m.run(rim.SMC(particles=256), torch.zeros(2), torch.zeros(2, 5))
>>> res.log_evidence.shape, res.values.shape
(torch.Size([2]), torch.Size([2, 256]))
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch.distributions import Distribution
from torch.utils._pytree import tree_flatten

from rimppl.errors import RimError, SiteShapeError
from rimppl.interpreters.base import (
    Interpreter,
    InterpreterMessenger,
    batch_size,
    expand_inputs,
    unflatten,
)
from rimppl.interpreters.resampling import get_resampler

RESAMPLE_MODES = ("adaptive", "always", "never")


@dataclass
class SMCResult:
    """What one SMC run returns, per problem in the batch.

    values: the program's return value, particle tensors reshaped to (B, K, ...).
    log_weights: (B, K) normalised final log-weights.
    log_evidence: (B,) estimate of log Z (log of an unbiased estimate of Z).
    ess: (S, B) effective sample size after each of the S weighted steps.
    resampled: (S, B) whether each problem was resampled after each step.
    ancestors: (B, K) the initial particle each final particle descends from.
    ancestry: per resampled step, the (B, K) ancestor indices (only if record_ancestry).
    """

    values: Any
    log_weights: torch.Tensor
    log_evidence: torch.Tensor
    ess: torch.Tensor
    resampled: torch.Tensor
    ancestors: torch.Tensor
    ancestry: list[torch.Tensor] | None = None

    @property
    def weights(self) -> torch.Tensor:
        return self.log_weights.exp()

    def estimate(self, fn: Callable[[Any], torch.Tensor] | None = None) -> torch.Tensor:
        """Self-normalised estimate E[fn(value)] per problem: sum_k W_k fn(value_k).

        ``fn`` maps the (B, K, ...) values to a (B, K, ...) tensor; identity by default.
        """
        v = self.values if fn is None else fn(self.values)
        if not isinstance(v, torch.Tensor) or v.shape[:2] != self.log_weights.shape:
            raise SiteShapeError(
                "SMCResult.estimate needs a (batch, particles, ...) tensor; pass fn= to pick "
                f"one out of the program's return value (got {type(v).__name__})"
            )
        w = self.weights.reshape(self.weights.shape + (1,) * (v.dim() - 2))
        return (w.to(v.dtype) * v).sum(1)


class _ParticleState:
    """Weights, evidence and the weakly tracked particle tensors of one SMC run."""

    def __init__(self, batch: int, particles: int, device: torch.device, dtype: torch.dtype):
        self.B, self.K, self.N = batch, particles, batch * particles
        self.log_w = torch.full(
            (batch, particles), -math.log(particles), device=device, dtype=dtype
        )
        self.log_z = torch.zeros(batch, 1, device=device, dtype=dtype)
        self.ancestors = torch.arange(particles, device=device).expand(batch, particles)
        self.offsets = (torch.arange(batch, device=device) * particles)[:, None]
        self.identity = torch.arange(particles, device=device).expand(batch, particles)
        # id -> weak reference of every tracked particle tensor; a tensor leaves when it dies.
        self.live: dict[int, weakref.ref] = {}
        self.seen: set[int] = set()  # ids that are tracked or constant: the fast path
        self.sum_sq: list[torch.Tensor] = []  # sum_k W_k^2 = 1 / ESS per weighted step, (B,)
        self.resampled: list[torch.Tensor] = []
        self.ancestry: list[torch.Tensor] = []

    def constant(self, t: torch.Tensor) -> None:
        """Mark an input: identical across a problem's particles, so never re-indexed."""
        self.seen.add(id(t))

    def track(self, t: Any) -> None:
        key = id(t)
        if key in self.seen or not isinstance(t, torch.Tensor):
            return
        # Views follow their base; tracking both would re-index the same memory twice.
        if t.dim() > 0 and t.shape[0] == self.N and t._base is None:
            self.seen.add(key)
            self.live[key] = weakref.ref(t, lambda _, key=key: self._forget(key))

    def _forget(self, key: int) -> None:
        self.live.pop(key, None)
        self.seen.discard(key)


class SMCMessenger(InterpreterMessenger):
    def __init__(self, interp: SMC, state: _ParticleState):
        super().__init__()
        self.interp = interp
        self.state = state
        self.resample_fn = get_resampler(interp.resampler)
        self.sync_free = state.log_w.device.type != "cpu"
        # Adaptive rule ESS < thr * K, written on sum_k W_k^2 = 1 / ESS.
        thr = interp.ess_threshold * state.K
        self.inv_threshold = 1.0 / thr if thr > 0 else math.inf
        self.log_uniform = -math.log(state.K)

    # -- values -------------------------------------------------------------------------
    def _own(self, msg: dict, value: Any) -> Any:
        """Make an output safe to resample in place, and track it with the site's arguments."""
        st = self.state
        if (
            isinstance(value, torch.Tensor)
            and value._base is not None
            and value.dim() > 0
            and value.shape[0] == st.N
        ):
            value = value.clone()  # a view would share storage with another tracked tensor
        seen = st.seen
        for a in msg["args"]:
            if id(a) not in seen:
                st.track(a)
        if id(value) not in seen:
            st.track(value)
        return value

    def _pyro_solve(self, msg: dict) -> None:
        value = self._call(msg)
        if not isinstance(value, torch.Tensor) and isinstance(value, Distribution):
            # Same law either way; rsample is cheaper and lets gradients reach the proposal
            # parameters when grad=True.
            value = value.rsample() if value.has_rsample else value.sample()
        msg["value"] = self._own(msg, value)
        msg["done"] = True

    _pyro_generate = _pyro_solve

    def _pyro_reweight(self, msg: dict) -> None:
        msg["value"] = self._own(msg, self._split(msg, self._call(msg)))
        msg["done"] = True

    def _pyro_sample(self, msg: dict) -> None:
        if msg["done"]:
            return
        if msg["is_observed"]:
            msg["log_weight"] = msg["fn"].log_prob(msg["value"])
        else:
            msg["value"] = self._own(msg, msg["fn"](*msg["args"], **msg["kwargs"]))
        msg["done"] = True

    # -- weights (post-step: every handler's scale/mask has been applied by now) ----------
    def _pyro_post_reweight(self, msg: dict) -> None:
        lw = msg.get("log_weight")
        if lw is not None:
            self._weigh(msg, lw)

    _pyro_post_sample = _pyro_post_reweight

    def _weigh(self, msg: dict, lw: torch.Tensor) -> None:
        st = self.state
        if not isinstance(lw, torch.Tensor) or lw.dim() == 0 or lw.shape[0] != st.N:
            got = tuple(lw.shape) if isinstance(lw, torch.Tensor) else type(lw).__name__
            raise SiteShapeError(
                f"{msg['type']} site {msg['name']!r}: SMC needs one log-weight per particle "
                f"row, shape ({st.N},) = batch {st.B} x particles {st.K}; got {got}"
            )
        if lw.dim() > 1:
            lw = lw.reshape(st.N, -1).sum(-1)  # event dims of an observed sample site
        if msg["mask"] is not None:
            lw = torch.where(torch.as_tensor(msg["mask"], device=lw.device), lw, 0.0)
        if not (isinstance(msg["scale"], float) and msg["scale"] == 1.0):
            lw = lw * msg["scale"]
        if lw.dtype != st.log_w.dtype:
            lw = lw.to(st.log_w.dtype)
        self.step(lw.view(st.B, st.K))

    def step(self, inc: torch.Tensor) -> None:
        """Add log-weight increments (B, K); update log Z; resample where the ESS is low."""
        st, mode = self.state, self.interp.resample
        w = st.log_w + inc
        lse = torch.logsumexp(w, -1, keepdim=True)  # log sum_k W_k exp(inc_k)
        st.log_z = st.log_z + lse
        log_w = w - lse
        weights = log_w.exp()  # (B, K), normalised: in [0, 1], so squaring cannot overflow
        sum_sq = torch.linalg.vecdot(weights, weights)  # (B,) ESS = 1 / sum_k W_k^2
        st.sum_sq.append(sum_sq)
        if mode == "never":  # the resampled history is filled in once, at the end
            st.log_w = log_w
            return
        if mode == "always":
            st.log_w = torch.full_like(log_w, self.log_uniform)
            self.reindex(self.resample_fn(weights))
            return
        need = sum_sq > self.inv_threshold  # ESS < ess_threshold * K
        st.resampled.append(need)
        if not self.sync_free:
            # On the CPU a tensor -> bool test costs nothing (there is no device queue to
            # drain), so skip the work no problem needs; on accelerators stay sync-free.
            if st.B == 1:
                every = bool(need)
                if not every:
                    st.log_w = log_w
                    return
            else:
                if not bool(need.any()):
                    st.log_w = log_w
                    return
                every = bool(need.all())
            if every:
                st.log_w = torch.full_like(log_w, self.log_uniform)
                self.reindex(self.resample_fn(weights))
                return
        anc = torch.where(need[:, None], self.resample_fn(weights), st.identity)
        st.log_w = torch.where(need[:, None], self.log_uniform, log_w)
        self.reindex(anc)

    def reindex(self, anc: torch.Tensor) -> None:
        st = self.state
        flat = (anc + st.offsets).view(-1) if st.B > 1 else anc.view(-1)
        for ref in list(st.live.values()):
            t = ref()
            if t is not None:
                t.copy_(t.index_select(0, flat))
        st.ancestors = st.ancestors.gather(1, anc)
        if self.interp.record_ancestry:
            st.ancestry.append(anc)


class SMC(Interpreter):
    """Sequential Monte Carlo with ``particles`` per problem.

    Args:
        particles: K, particles per problem in the batch.
        resampler: "multinomial", "stratified", "systematic" (default) or "residual".
        resample: "adaptive" (when ESS < ess_threshold * K), "always" (after every weighted
            step) or "never".
        ess_threshold: the adaptive threshold as a fraction of K.
        record_ancestry: keep the (B, K) ancestors of every resampling step (memory grows
            with the number of steps; off by default).
        grad: run with autograd on (needs resample="never": in-place resampling cannot be
            differentiated); proposals are reparameterised where the distribution allows.
    """

    name = "smc"

    def __init__(
        self,
        particles: int = 100,
        resampler: str = "systematic",
        resample: str = "adaptive",
        ess_threshold: float = 0.5,
        record_ancestry: bool = False,
        grad: bool = False,
    ):
        if not isinstance(particles, int) or particles < 1:
            raise RimError(f"SMC(particles=...) must be a positive int, got {particles!r}")
        if resample not in RESAMPLE_MODES:
            raise RimError(f"SMC(resample={resample!r}): choose one of {RESAMPLE_MODES}")
        if not 0.0 <= ess_threshold <= 1.0:
            raise RimError(f"SMC(ess_threshold={ess_threshold}) must lie in [0, 1]")
        get_resampler(resampler)
        if grad and resample != "never":
            raise RimError(
                "SMC(grad=True) needs resample='never': resampling re-indexes particle state "
                "in place, which autograd cannot differentiate; with resample='never' the "
                "log-evidence is an importance-sampling estimate whose gradient flows to the "
                "handlers' parameters"
            )
        self.particles = particles
        self.resampler = resampler
        self.resample = resample
        self.ess_threshold = float(ess_threshold)
        self.record_ancestry = record_ancestry
        self.grad = grad

    def run(self, execute: Callable[..., Any], *args: Any, **kwargs: Any) -> SMCResult:
        batch, device = batch_size(args, kwargs, "SMC")
        k = self.particles
        args, kwargs = expand_inputs((args, kwargs), k)
        dtype = torch.get_default_dtype()
        state = _ParticleState(batch, k, device, dtype)
        # Inputs are identical across a problem's particles: resampling cannot change them.
        for t in tree_flatten((args, kwargs))[0]:
            if isinstance(t, torch.Tensor):
                state.constant(t)
        with torch.set_grad_enabled(self.grad), SMCMessenger(self, state):
            out = execute(*args, **kwargs)
        s = len(state.sum_sq)
        ess = torch.stack(state.sum_sq).reciprocal_() if s else torch.zeros(0, batch, device=device)
        if self.resample == "adaptive" and s:
            resampled = torch.stack(state.resampled)
        else:
            resampled = torch.full((s, batch), self.resample == "always", device=device)
        return SMCResult(
            values=unflatten(out, batch, k),
            log_weights=state.log_w,
            log_evidence=state.log_z.squeeze(-1),
            ess=ess,
            resampled=resampled,
            ancestors=state.ancestors,
            ancestry=state.ancestry if self.record_ancestry else None,
        )
