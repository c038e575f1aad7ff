"""SMC: Sequential Monte Carlo over a program, with importance weights and resampling.

Every tensor input is repeated ``particles`` times along dim 0 (problem-major: row b*K + k), so
handlers see one ordinary batch of B*K rows. Distributions returned by solve/generate handlers
are proposals and get sampled (``rim.Gaussian`` and ``Normal`` on a short path); reweight
handlers that return a :class:`~rimppl.Weighted` value add log-weight increments (scaled by
Pyro's ``scale`` and ``mask``), and so do observed ``pyro.sample`` sites. After each weighted
site the per-problem ESS is checked and the problems below the threshold are resampled (or
all, every step).

Resampling reaches *all* particle state: every particle-batched tensor that has passed through
a site, as an argument or an output, alone or inside a tuple, list, dict or dataclass, is
tracked by the memory it occupies (:mod:`rimppl.interpreters.memory_tracking`: views and
aliases are re-indexed once, slices move their whole rows) and re-indexed in place from its
ancestors, so inner and outer loop state and any history the program keeps all stay on one
ancestry. Python values computed from sites and kept across a resampling event without
passing through a site again are not tracked: send state through the primitives. An object of
a plain class (no dataclass, no pytree) that holds particle rows is refused at its site: its
tensors could not be moved. The interpreter keeps no trace: memory is flat in the
number of steps.

Weights are kept in the inputs' floating dtype (float64 inputs: float64 weights and evidence;
half-precision inputs: float32) and normalised per problem exactly, whatever a constant
shift (see :mod:`rimppl.interpreters.weighing`). A problem whose particles all reach
log-weight -inf fails: log-evidence -inf, log-weights and estimate NaN, ESS 0, no
resampling, ``failed[b]`` True; a NaN or +inf log-weight fails its problem likewise
(log-evidence NaN) or, with ``on_nan="raise"``, raises naming the site and problems. Other
problems are unaffected.

>>> import torch, rimppl as rim
>>> from torch.distributions import Normal
>>> @rim.program
... def walk(x, obs):
...     for t in range(obs.shape[1]):
...         x = rim.reweight("x", rim.solve("x", x), x, obs[:, t])
...     return x
>>> m = rim.Machine(walk, solve=lambda x: rim.Gaussian(x, 1.0),
...                 reweight=lambda c, p, o: rim.Weighted(c, Normal(c, 1.0).log_prob(o)))
>>> res = m.run(rim.SMC(particles=256), torch.zeros(2), torch.zeros(2, 5))
>>> res.log_evidence.shape, res.values.shape, res.failed.tolist()
(torch.Size([2]), torch.Size([2, 256]), [False, False])
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch.distributions import Distribution, Normal

from rimppl.errors import RimError, SiteShapeError
from rimppl.gaussian import Gaussian
from rimppl.interpreters.batching import (
    InPlaceInputs,
    batch_size,
    expand_inputs,
    unflatten,
    weight_dtype,
)
from rimppl.interpreters.containers import map_tensors, tensors
from rimppl.interpreters.memory_tracking import ParticleMemory
from rimppl.interpreters.messenger import Interpreter
from rimppl.interpreters.options import (
    bool_option,
    choice_option,
    float_option,
    int_option,
    registry_option,
)
from rimppl.interpreters.resampling import RESAMPLE_MODES, RESAMPLERS, ResampleRule
from rimppl.interpreters.result import weighted_mean
from rimppl.interpreters.weighing import (
    ON_NAN,
    WeighingMessenger,
    failure_value,
    shift_by_max,
    weight_outside_reweight,
)
from rimppl.weighted import Weighted

_SCALARS = (int, float, bool, str, type(None))


@dataclass
class SMCResult:
    """What one SMC run returns, per problem in the batch (a ``WeightedResult``).

    values: the program's return value, particle tensors reshaped to (B, K, ...).
    log_weights: (B, K) normalised final log-weights (NaN for a failed problem).
    log_evidence: (B,) estimate of log Z (log of an unbiased estimate of Z); -inf for an
        impossible problem, NaN for one with NaN or +inf weights.
    ess: (S, B) effective sample size after each of the S weighted steps (0 once failed).
    resampled: (S, B) whether each problem was resampled after each step.
    ancestors: (B, K) the initial particle each final particle descends from.
    failed: (B,) problems whose weights died or turned invalid.
    ancestry: per resampled step, the (B, K) ancestor indices (only if record_ancestry).
    step_weights: (S, B, K) the normalised weights after each weighted step's increment,
        before its resampling, in that step's particle order (only if record_weights).
    """

    values: Any
    log_weights: torch.Tensor
    log_evidence: torch.Tensor
    ess: torch.Tensor
    resampled: torch.Tensor
    ancestors: torch.Tensor
    failed: torch.Tensor
    ancestry: list[torch.Tensor] | None = None
    step_weights: torch.Tensor | None = None

    @property
    def weights(self) -> torch.Tensor:
        return self.log_weights.exp()

    def estimate(self, fn: Callable[[Any], torch.Tensor] | None = None) -> torch.Tensor:
        """Self-normalised estimate E[fn(value)] per problem: sum_k W_k fn(value_k).

        ``fn`` maps the (B, K, ...) values to a (B, K, ...) tensor; identity by default.
        A failed problem's estimate is NaN.
        """
        v = self.values if fn is None else fn(self.values)
        if not isinstance(v, torch.Tensor) or v.shape[:2] != self.log_weights.shape:
            raise SiteShapeError(
                "SMCResult.estimate needs a (batch, particles, ...) tensor; pass fn= to pick "
                f"one out of the program's return value (got {type(v).__name__})"
            )
        return weighted_mean(self.weights, v, (1,))


class _ParticleState:
    """Weights, evidence and failures of one SMC run, and its tracked particle memory."""

    def __init__(self, batch: int, particles: int, device: torch.device, dtype: torch.dtype):
        self.B, self.K, self.N = batch, particles, batch * particles
        self.dtype = dtype
        self.log_w = torch.full(
            (batch, particles), -math.log(particles), device=device, dtype=dtype
        )
        self.log_z = torch.zeros(batch, 1, device=device, dtype=dtype)
        self.failed = torch.zeros(batch, 1, device=device, dtype=torch.bool)
        self.any_failed = False  # on the CPU: skip the failure bookkeeping until one fails
        self.ancestors = torch.arange(particles, device=device).expand(batch, particles)
        self.offsets = (torch.arange(batch, device=device) * particles)[:, None]
        self.identity = torch.arange(particles, device=device).expand(batch, particles)
        self.memory = ParticleMemory(self.N)
        # The run's expanded inputs with their version counters at the start: one that the
        # program updated in place (x.add_(eps)) has become particle state.
        self.inputs = InPlaceInputs()
        self.sum_sq: list[torch.Tensor] = []  # sum_k W_k^2 = 1 / ESS per weighted step, (B,)
        self.resampled: list[torch.Tensor] = []
        self.ancestry: list[torch.Tensor] = []
        self.step_weights: list[torch.Tensor] = []

    def promote(self, dtype: torch.dtype) -> None:
        """Carry on in a wider dtype (a handler's float64 weights with float32 inputs)."""
        self.dtype = dtype
        self.log_w, self.log_z = self.log_w.to(dtype), self.log_z.to(dtype)


class SMCMessenger(WeighingMessenger):
    who = "SMC"
    row_kind = "particle"

    def __init__(self, interp: SMC, state: _ParticleState):
        super().__init__(state.N, interp.on_nan)
        self.interp = interp
        self.state = state
        self.resample_fn = RESAMPLERS.get(interp.resampler)
        self.sync_free = state.log_w.device.type != "cpu"
        self.grad = interp.grad
        self.rule = ResampleRule(
            interp.resample, interp.ess_threshold, state.K, state.B, state.log_w.device
        )
        self.log_uniform = -math.log(state.K)
        self.exact_below = 1e-4 / torch.finfo(state.dtype).eps  # see step()

    @property
    def problems(self) -> int:
        return self.state.B

    # -- values -------------------------------------------------------------------------
    def _own(self, msg: dict, value: Any) -> Any:
        """Track the particle tensors among a site's arguments and value (any pytree, and
        dataclass instances: :mod:`rimppl.interpreters.containers`)."""
        memory = self.state.memory
        seen = memory.seen
        for a in msg["args"]:
            if isinstance(a, torch.Tensor):
                if id(a) not in seen and not memory.track(a):
                    raise _shared_layout(msg)
            elif not isinstance(a, _SCALARS):
                self._reachable(msg, a)
                for leaf in tensors(a):
                    if not memory.track(leaf):
                        raise _shared_layout(msg)
        if isinstance(value, torch.Tensor):
            if memory.foreign(value) or (id(value) not in seen and not memory.track(value)):
                value = value.clone()  # a value is ours to give its own memory
                memory.track(value)
            return value
        if isinstance(value, _SCALARS):
            return value
        self._reachable(msg, value)
        return map_tensors(self._own_leaf, value)

    def _own_leaf(self, leaf: torch.Tensor) -> torch.Tensor:
        """A tensor of a site's value, tracked (a copy where its memory cannot be)."""
        memory = self.state.memory
        if not memory.foreign(leaf) and memory.track(leaf):
            return leaf
        leaf = leaf.clone()
        memory.track(leaf)
        return leaf

    def _pyro_solve(self, msg: dict) -> None:
        value = self._call(msg)
        kind = type(value)
        if kind is torch.Tensor:
            pass
        elif kind is Gaussian:
            loc, scale = value.loc, value.scale
            if self.grad:
                value = value.rsample()
            elif type(scale) is float and isinstance(loc, torch.Tensor):
                value = torch.normal(loc, scale)  # one fused draw (autograd is off)
            else:
                value = value.sample()
        elif kind is Normal and not self.grad:
            loc = value.loc  # the same law as rsample, without its shape bookkeeping
            value = loc + value.scale * torch.randn_like(loc)
        elif isinstance(value, Distribution):
            # Same law either way; rsample lets gradients reach the proposal parameters
            # when grad=True.
            value = value.rsample() if value.has_rsample else value.sample()
        elif kind is Weighted:
            raise weight_outside_reweight(msg)
        msg["value"] = self._own(msg, value)
        msg["done"] = True

    _pyro_generate = _pyro_solve

    def _pyro_reweight(self, msg: dict) -> None:
        msg["value"] = self._own(msg, self._split(msg, self._call(msg)))
        msg["done"] = True

    # -- weights ------------------------------------------------------------------------
    def weigh(self, msg: dict, lw: torch.Tensor) -> None:
        st = self.state
        if lw.dtype != st.dtype:
            wider = torch.promote_types(lw.dtype, st.dtype)
            if wider != st.dtype:
                st.promote(wider)
            lw = lw.to(st.dtype)
        self.step(lw.view(st.B, st.K))

    def step(self, inc: torch.Tensor) -> None:
        """Add log-weight increments (B, K); update log Z; resample where the ESS is low."""
        st, rule = self.state, self.rule
        # The common step: w = log W + inc, normalised by its per-problem maximum (the
        # logsumexp is spelled out so that its exponentials give the weights too).
        w = st.log_w + inc
        lse, e, total = _normalise(w, safe=False)
        if self.sync_free or st.any_failed:
            clean = False
        else:  # on the CPU one scalar read decides whether every problem is plain
            if st.B == 0:  # an empty batch: nothing to check
                clean = True
            else:
                big = lse if st.B == 1 else torch.linalg.vector_norm(lse, math.inf)
                clean = abs(float(big.detach())) <= self.exact_below  # False for NaN, inf
        if clean:
            st.log_z = st.log_z + lse
            log_w = w - lse if self.grad else w.sub_(lse)
            weights = e / total if self.grad else e.div_(total)
        else:
            log_w, weights = self._exact(inc, w, lse, e, total)
        sum_sq = torch.linalg.vecdot(weights, weights)  # (B,) ESS = 1 / sum_k W_k^2
        alive = None
        if self.sync_free or st.any_failed:
            alive = ~st.failed.squeeze(-1)
            sum_sq = torch.where(alive, sum_sq, math.inf)  # ESS 0 for failed problems
        st.sum_sq.append(sum_sq)
        if self.interp.record_weights:
            st.step_weights.append(weights.clone())
        need = rule.need(sum_sq, alive)
        if need is None:  # never: the resampled history is filled in once, at the end
            st.log_w = log_w
            return
        st.resampled.append(need)
        if not self.sync_free:
            # On the CPU a tensor -> bool test costs nothing (there is no device queue to
            # drain), so skip the work no problem needs; on accelerators stay sync-free.
            if rule.mode == "always" and alive is None:
                every = True
            elif st.B == 1:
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
                anc, fresh, shift = self.draw(weights)
                st.log_w = torch.full_like(log_w, self.log_uniform) if fresh is None else fresh
                if shift is not None:
                    st.log_z = st.log_z + shift
                self.reindex(anc)
                return
        drawn, fresh, shift = self.draw(weights)
        anc = torch.where(need[:, None], drawn, st.identity)
        st.log_w = torch.where(need[:, None], self.log_uniform if fresh is None else fresh, log_w)
        if shift is not None:
            st.log_z = st.log_z + torch.where(need[:, None], shift, 0.0)
        self.reindex(anc)

    def draw(self, weights: torch.Tensor):
        """(ancestors (B, K), their normalised log-weights or None (uniform), the log-evidence
        shift (B, 1) or None). Soft resampling draws from q = (1 - soft) W + soft / K and
        weights offspring k by W / (K q) at its ancestor, so the weighted offspring still
        represent W without bias: the log-weights are those normalised and log Z gets the
        log of their sum. A problem whose offspring all drew weight-0 ancestors (possible
        only for tiny K) is resampled plainly instead."""
        soft = self.interp.soft
        if soft == 0:
            return self.resample_fn(weights), None, None
        k = weights.shape[-1]
        q = (1 - soft) * weights + soft / k
        anc = self.resample_fn(q)
        ratio = (weights / q).gather(1, anc) / k  # (B, K) unnormalised offspring weights
        total = ratio.sum(-1, keepdim=True)
        dead = total <= 0
        log_w = (ratio / total.clamp(min=torch.finfo(ratio.dtype).tiny)).log()
        if bool(dead.any()):
            anc = torch.where(dead, self.resample_fn(weights), anc)
            log_w = torch.where(dead, self.log_uniform, log_w)
        return anc, log_w, torch.where(dead, 0.0, total.log())

    def _exact(self, inc, w, lse, e, total) -> tuple[torch.Tensor, torch.Tensor]:
        """The step problem by problem. A problem whose weights grew large against the dtype's
        resolution (a huge constant in its increments) is redone with the increments shifted
        by their maximum first, so that log W keeps its digits (log Z gets the shift); a
        problem whose normaliser is not finite fails: it keeps uniform weights (nothing
        downstream sees NaN) and the log-evidence (-inf or NaN) of the step it failed at.
        Every other problem computes exactly what the common step computes."""
        st = self.state
        risky = ~(lse.abs() <= self.exact_below)  # (B, 1): large, infinite or NaN
        d, m = shift_by_max(inc)
        w2 = d + st.log_w
        lse2, e2, total2 = _normalise(w2, safe=True)
        step_z = torch.where(risky, m + lse2, lse)  # (B, 1) log sum_k W_k exp(inc_k)
        ok = step_z.isfinite() & ~st.failed
        st.log_z = torch.where(
            st.failed, st.log_z, torch.where(ok, st.log_z + step_z, failure_value(step_z))
        )
        if self.sync_free or not bool(ok.all()):
            st.any_failed = True
        st.failed = ~ok
        log_w = torch.where(risky, w2 - lse2, w - lse)
        weights = torch.where(risky, e2 / total2, e / total)
        return torch.where(ok, log_w, self.log_uniform), torch.where(ok, weights, 1.0 / st.K)

    def reindex(self, anc: torch.Tensor) -> None:
        st = self.state
        flat = (anc + st.offsets).view(-1) if st.B > 1 else anc.view(-1)
        st.memory.reindex(flat)
        if st.inputs:
            st.inputs.reindex(flat)
        st.ancestors = st.ancestors.gather(1, anc)
        if self.interp.record_ancestry:
            st.ancestry.append(anc)


def _normalise(w: torch.Tensor, safe: bool) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(lse (B, 1), e, total) with e = exp(w - max), total = sum_k e: logsumexp spelled out.

    ``safe`` sets a non-finite maximum to 0 (a problem all -inf gives lse -inf, not NaN); for
    finite rows both ways compute the same numbers.
    """
    top = w.amax(-1, keepdim=True)
    if safe:
        top = torch.nan_to_num(top, nan=0.0, posinf=0.0, neginf=0.0)
    e = (w - top).exp()
    total = e.sum(-1, keepdim=True)
    return total.log() + top, e, total


def _shared_layout(msg: dict) -> SiteShapeError:
    return SiteShapeError(
        f"{msg['type']} site {msg['name']!r}: an argument shares memory with another particle "
        "tensor in a layout whose particle rows do not line up with it (e.g. a transpose of "
        "tracked state), so resampling could not move each particle's memory once; pass "
        ".clone() or .contiguous() of it"
    )


class SMC(Interpreter):
    """Sequential Monte Carlo with ``particles`` per problem.

    Args:
        particles: K, particles per problem in the batch.
        resampler: a name from ``RESAMPLERS``: "multinomial", "stratified", "systematic"
            (default) or "residual".
        resample: "adaptive" (when ESS < ess_threshold * K), "always" (after every weighted
            step) or "never".
        ess_threshold: the adaptive threshold as a fraction of K.
        record_ancestry: keep the (B, K) ancestors of every resampling step (memory grows
            with the number of steps; off by default).
        record_weights: keep the (B, K) normalised weights of every weighted step, before
            its resampling (``SMCResult.step_weights``; off by default).
        soft: in [0, 1): soft resampling, ancestors drawn from (1 - soft) W + soft / K and
            weighted by W / that mixture (0: ordinary resampling to uniform weights).
        grad: run with autograd on (needs resample="never": in-place resampling cannot be
            differentiated); proposals are reparameterised where the distribution allows.
        on_nan: "fail" (default: a NaN or +inf log-weight fails its problem) or "raise" (an
            InvalidWeightError naming the site and problems; costs a host sync per site).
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
        on_nan: str = "fail",
        record_weights: bool = False,
        soft: float = 0.0,
    ):
        self.record_weights = bool_option("SMC", "record_weights", record_weights)
        self.soft = float_option("SMC", "soft", soft, 0.0, 1.0)
        if self.soft >= 1:
            raise RimError(f"SMC soft must be < 1 (1 would ignore the weights), got {soft}")
        self.particles = int_option("SMC", "particles", particles, 1)
        self.resampler = registry_option("SMC", "resampler", resampler, RESAMPLERS)
        self.resample = choice_option("SMC", "resample", resample, RESAMPLE_MODES)
        self.ess_threshold = float_option("SMC", "ess_threshold", ess_threshold, 0.0, 1.0)
        self.record_ancestry = bool_option("SMC", "record_ancestry", record_ancestry)
        self.grad = bool_option("SMC", "grad", grad)
        self.on_nan = choice_option("SMC", "on_nan", on_nan, ON_NAN)
        if grad and resample != "never":
            raise RimError(
                "SMC(grad=True) needs resample='never': resampling re-indexes particle state "
                "in place, which autograd cannot differentiate; with resample='never' the "
                "log-evidence is an importance-sampling estimate whose gradient flows to the "
                "handlers' parameters"
            )

    def run(self, execute: Callable[..., Any], *args: Any, **kwargs: Any) -> SMCResult:
        batch, device = batch_size(args, kwargs, "SMC")
        k = self.particles
        dtype = weight_dtype((args, kwargs))
        args, kwargs = expand_inputs((args, kwargs), k)
        state = _ParticleState(batch, k, device, dtype)
        # Inputs are identical across a problem's particles: resampling cannot change them.
        for t in tensors((args, kwargs)):
            state.memory.constant(t)
            if t.dim() and t.shape[0] == batch * k and t.stride(0) and k > 1:
                state.inputs.watch(t)
        # So are the handlers' weights, whatever their shape: a parameter or buffer with B*K
        # rows passed to a site must not be re-indexed as if it were particle state.
        for t in _module_tensors(execute):
            state.memory.constant(t, weight=True)
        with torch.set_grad_enabled(self.grad), SMCMessenger(self, state):
            out = execute(*args, **kwargs)
        s = len(state.sum_sq)
        if s:
            ess = torch.stack(state.sum_sq).reciprocal_()
        else:
            ess = torch.zeros(0, batch, device=device, dtype=state.dtype)
        if self.resample != "never" and s:
            resampled = torch.stack(state.resampled)
        else:
            resampled = torch.zeros((s, batch), dtype=torch.bool, device=device)
        failed = state.failed.squeeze(-1)
        log_w = state.log_w
        if state.any_failed:
            log_w = torch.where(state.failed, math.nan, log_w)
        return SMCResult(
            values=unflatten(out, batch, k),
            log_weights=log_w,
            log_evidence=state.log_z.squeeze(-1),
            ess=ess,
            resampled=resampled,
            ancestors=state.ancestors,
            failed=failed,
            ancestry=state.ancestry if self.record_ancestry else None,
            step_weights=_stacked(state.step_weights, batch, k, device, state.dtype)
            if self.record_weights
            else None,
        )


def _module_tensors(execute: Callable[..., Any]) -> list[torch.Tensor]:
    """The parameters and buffers of the module ``execute`` is a method of (a Machine's)."""
    owner = getattr(execute, "__self__", None)
    if not isinstance(owner, torch.nn.Module):
        return []
    return [t for t in (*owner.parameters(), *owner.buffers()) if t.dim() > 0]


def _stacked(weights: list[torch.Tensor], batch: int, k: int, device, dtype) -> torch.Tensor:
    """(S, B, K): the recorded steps' weights (S = 0: an empty tensor)."""
    if weights:
        return torch.stack([w.to(dtype) for w in weights])
    return torch.zeros(0, batch, k, device=device, dtype=dtype)
