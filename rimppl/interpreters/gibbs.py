"""Gibbs: a program is one sweep of a Markov chain; the interpreter runs many chains of it.

A Gibbs program takes the chain state as its first argument and returns the new state (any
pytree of tensors, or dataclass instances holding them, of one structure; an object of a plain
class holding chain rows is refused, in the state or at a site, as Gibbs could not repeat, copy
or resample its tensors); it may update the state in place (the interpreter hands it memory of
its own and copies what it keeps). Each tensor input is repeated ``chains`` times along dim 0
(problem-major: row b*C + c), into the run's own copy; one the program updates in place holds
per-chain values from then on and is re-indexed with the state at resampling. In a sweep, solve
sites *sample* the full conditionals their handlers return; reweight sites give importance log-
weights of the sweep's state (summed within a sweep, not accumulated across sweeps); generate
sites give the estimand, a distribution contributing its mean (e.g. the predictive
probabilities of a Bernoulli or OneHotCategorical). The last value of each generate site in
each kept sweep is copied into ``samples`` (each generate site runs in every kept sweep, so
that its samples line up with the sweeps' weights; a run that skips one raises).

This is TabRIM's semantics: chains over P(X), each kept state reweighted by w(x) = P(e | x),
and the self-normalised estimate of E[g(X) | e]. Folding the emission into the conditionals
instead (see :func:`rimppl.fold`) targets the same posterior without weights.

**Resampling between sweeps** (``resample="adaptive"`` or ``"always"``) makes the weighted form
an SMC sampler (Del Moral, Doucet & Jasra 2006) whose move is the sweep (invariant for P(X)),
with its time reversal as the backward kernel: the incremental weight over a sweep is
w(x_{s+1}) / w(x_s). Burn-in targets P(X) and is not weighted; from the first kept sweep a
chain's weight is W_s = w(x_s) / w(x_r), with r its last resampling (w(x_r) = 1 before any).
At each kept sweep, where a problem's ESS over its chains, 1 / sum_c Wbar_s^2 with
Wbar_s = W_s / sum_c W_s, falls below ``ess_threshold * chains`` (``"adaptive"``) or always
(``"always"``), its chains are resampled by Wbar_s (the whole state re-indexed by the
ancestors) and their weights restart uniform; the evidence estimate Zhat_r = Zhat_r' mean_c W_r
(Zhat = 1 before any resampling) carries the mass of the resampled sweep on. Every kept state
then carries omega_s^c = Zhat_r W_s^c, whose sum over chains is an unbiased estimate of
Z = E_P[w(X)] at every sweep, and the estimate pools all kept states:

    E[g | e] ~= sum_{s,c} omega_s^c g(x_s^c) / sum_{s,c} omega_s^c

Without resampling omega = w(x_s), so ``resample="never"`` (default) is importance sampling of
every kept state against P(X). (Averaging per-sweep normalised estimates instead pays a
self-normalisation bias of order 1/chains that no number of sweeps removes;
``benchmarks/gibbs_pooling.py`` measures both estimates' errors.) Resampling pays when the
sweep mixes slowly, as over many learned conditionals; a sweep that forgets its state in one
pass gains nothing from it.

Weights are kept in the inputs' floating dtype (at least float32) and normalised exactly
whatever a constant shift. A problem fails (estimate NaN, ``failed[b]``) when all its kept
weights are -inf (``"never"``), when all its chains are -inf at some kept sweep (resampling:
the sampler died), or when a weight is NaN or +inf (or, with ``on_nan="raise"``, that
raises).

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

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from torch.distributions import Distribution

from rimppl.errors import RimError, SiteShapeError
from rimppl.gaussian import Gaussian
from rimppl.interpreters.batching import (
    InPlaceInputs,
    batch_size,
    expand_inputs,
    unflatten,
    weight_dtype,
)
from rimppl.interpreters.containers import leaves, map_tensors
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
    refuse_hidden_rows,
    shift_by_max,
    weight_outside_reweight,
)
from rimppl.primitives import point_value
from rimppl.weighted import Weighted


@dataclass
class GibbsResult:
    """Kept Gibbs samples, per problem in the batch (a ``WeightedResult``).

    samples: {generate site name: (S, B, C, ...)} the last value of each generate site in each
        kept sweep (copies: later in-place updates do not reach them).
    log_weights: (S, B, C) the log-weight of each kept state: log w(x) with
        resample="never" (0 without reweight sites); with resampling the chain's SMC-sampler
        weight log(Zhat_r w(x_s) / w(x_r)) (see the module docstring). NaN for a failed
        problem.
    state: the final chain state, tensors reshaped to (B, C, ...).
    failed: (B,) problems whose kept weights are all -inf, or NaN/+inf.
    log_evidence: (B,) log of the mean kept weight: an estimate of log E_P[w(X)] (with
        w = P(e | x): log P(e)); -inf for an impossible problem.
    sweep_ess: (S, B) ESS over the chains at each kept sweep (before any resampling there).
    resampled: (S, B) whether the chains of each problem were resampled after each kept sweep.
    """

    samples: dict[str, torch.Tensor]
    log_weights: torch.Tensor
    state: Any
    failed: torch.Tensor | None = None
    log_evidence: torch.Tensor | None = None
    sweep_ess: torch.Tensor | None = None
    resampled: torch.Tensor | None = None
    # (S, B, C) the estimator's weights, computed exactly when the run ends.
    _normalized: torch.Tensor | None = field(default=None, repr=False)

    def normalized_weights(self) -> torch.Tensor:
        """(S, B, C) the estimate's weights, softmax of ``log_weights`` over samples and
        chains, computed exactly (NaN for a failed problem)."""
        if self._normalized is not None:
            return self._normalized
        s, b, c = self.log_weights.shape
        lw = self.log_weights.permute(1, 0, 2).reshape(b, s * c)
        return torch.softmax(lw, -1).reshape(b, s, c).permute(1, 0, 2)

    @property
    def ess(self) -> torch.Tensor:
        """(B,) effective sample size of the kept weighted samples (0 for a failed problem)."""
        w = self.normalized_weights()
        ess = 1.0 / (w**2).sum((0, 2))
        return ess if self.failed is None else torch.where(self.failed, 0.0, ess)

    def estimate(self, fn: str | Callable[[dict], torch.Tensor] | None = None) -> torch.Tensor:
        """Self-normalised weighted mean, (B, ...), of a generate site's values (``fn`` a site
        name, or None with one site) or of ``fn(samples)``, a (S, B, C, ...) tensor."""
        if callable(fn):
            v = fn(self.samples)
            if not isinstance(v, torch.Tensor) or v.shape[:3] != self.log_weights.shape:
                raise SiteShapeError(
                    "GibbsResult.estimate(fn) needs fn(samples) to be a (samples, batch, "
                    f"chains, ...) tensor, got {type(v).__name__}"
                )
        else:
            name = self._site(fn)
            v = self.samples[name]
            if v.shape[:3] != self.log_weights.shape:
                # a value without one row per chain would broadcast against the weights
                raise SiteShapeError(
                    f"GibbsResult.estimate({name!r}): generate site {name!r} kept values of "
                    f"shape {tuple(v.shape)}, not one per (sample, problem, chain) "
                    f"{tuple(self.log_weights.shape)}: give rim.generate one value per chain "
                    "row (dim 0 = the sweep's batch rows), or pass fn= to estimate"
                )
        return weighted_mean(self.normalized_weights(), v, (0, 2))

    def _site(self, name: str | None) -> str:
        """The generate site ``estimate(name)`` weighs; None picks the only one."""
        sites = sorted(self.samples)
        call = "GibbsResult.estimate()" if name is None else f"GibbsResult.estimate({name!r})"
        if not sites:
            raise RimError(
                f"{call}: the program has no generate sites, so there is no value to estimate; "
                "add rim.generate(name, value) to the sweep for each quantity to estimate "
                "(estimate weighs the kept generate values)"
            )
        if name is None:
            if len(sites) > 1:
                raise RimError(
                    f"{call}: the program has generate sites {sites}, so there is no single "
                    f"default to estimate; pass fn={sites[0]!r} (a site name) or a callable "
                    "fn(samples) giving a (samples, batch, chains, ...) tensor"
                )
            return sites[0]
        if name not in self.samples:
            raise RimError(
                f"{call}: no generate site {name!r} was kept; pass one of {sites} or a "
                "callable fn(samples)"
            )
        return name


_UNREPEATED = (
    "Gibbs could not repeat them per chain, give the chains memory of their own nor resample them"
)


class GibbsMessenger(WeighingMessenger):
    """One sweep: samples solve sites, reads generate sites, sums the sweep's log-weights."""

    who = "Gibbs"
    row_kind = "chain"

    def __init__(self, batch: int, chains: int, dtype: torch.dtype, on_nan: str, keep: bool):
        super().__init__(batch * chains, on_nan)
        self.batch, self.chains, self.dtype, self.keep = batch, chains, dtype, keep
        # log w of the sweep's state = rel + off: rel (B, C) small, off (B,) float64 carries
        # each site's per-problem maximum exactly (a huge constant does not eat rel's digits).
        self.rel: torch.Tensor | None = None
        self.off: torch.Tensor | None = None
        self.generated: dict[str, Any] = {}

    @property
    def problems(self) -> int:
        return self.batch

    def _own(self, msg: dict, value: Any) -> Any:
        """A site's value as it is, once no chain rows hide in a plain object among its
        arguments and value (resampling and the kept copies could not reach them)."""
        self._reachable(msg, msg["args"])
        self._reachable(msg, value)
        return value

    def _pyro_solve(self, msg: dict) -> None:
        value = self._call(msg)
        if type(value) is Weighted:
            raise weight_outside_reweight(msg)
        if type(value) is Gaussian or (
            not isinstance(value, torch.Tensor) and isinstance(value, Distribution)
        ):
            value = value.sample()
        msg["value"] = self._own(msg, value)
        msg["done"] = True

    def _pyro_generate(self, msg: dict) -> None:
        value = self._call(msg)
        if type(value) is Weighted:
            raise weight_outside_reweight(msg)
        if type(value) is Gaussian or (
            not isinstance(value, torch.Tensor) and isinstance(value, Distribution)
        ):
            value = point_value(value, "generate", msg["name"], sampled_elsewhere=False)
        msg["value"] = self._own(msg, value)
        msg["done"] = True

    def _pyro_post_generate(self, msg: dict) -> None:
        if self.keep:  # a copy: the program may update the value in place later
            value = msg["value"]
            self.generated[msg["name"]] = map_tensors(torch.clone, value)

    def _pyro_reweight(self, msg: dict) -> None:
        msg["value"] = self._own(msg, self._split(msg, self._call(msg)))
        msg["done"] = True

    def weigh(self, msg: dict, lw: torch.Tensor) -> None:
        d, m = shift_by_max(lw.to(self.dtype).view(self.batch, self.chains))
        m = m.squeeze(-1).double()
        if self.rel is None:
            self.rel, self.off = d, m
        else:
            self.rel, self.off = self.rel + d, self.off + m


class Gibbs(Interpreter):
    """Run ``chains`` chains per problem of a sweep program.

    Args:
        chains: C, chains per problem in the batch.
        burn_in: sweeps discarded before the first kept sample.
        samples: number of kept samples per chain.
        thin: keep every ``thin``-th sweep after burn-in.
        grad: run with autograd on (off by default).
        resample: "never" (default: importance weights of each kept state), "adaptive" (when
            a problem's ESS over its chains < ess_threshold * chains) or "always": resample
            the chains between kept sweeps (an SMC sampler; see the module docstring).
        ess_threshold: the adaptive threshold as a fraction of the chains.
        resampler: a name from ``RESAMPLERS`` (default "systematic").
        on_nan: "fail" (default: a NaN or +inf log-weight fails its problem) or "raise".
    """

    name = "gibbs"

    def __init__(
        self,
        chains: int = 1,
        burn_in: int = 5,
        samples: int = 10,
        thin: int = 1,
        grad: bool = False,
        resample: str = "never",
        ess_threshold: float = 0.5,
        resampler: str = "systematic",
        on_nan: str = "fail",
    ):
        self.chains = int_option("Gibbs", "chains", chains, 1)
        self.burn_in = int_option("Gibbs", "burn_in", burn_in, 0)
        self.samples = int_option("Gibbs", "samples", samples, 1)
        self.thin = int_option("Gibbs", "thin", thin, 1)
        self.grad = bool_option("Gibbs", "grad", grad)
        self.resample = choice_option("Gibbs", "resample", resample, RESAMPLE_MODES)
        self.ess_threshold = float_option("Gibbs", "ess_threshold", ess_threshold, 0.0, 1.0)
        self.resampler = registry_option("Gibbs", "resampler", resampler, RESAMPLERS)
        self.on_nan = choice_option("Gibbs", "on_nan", on_nan, ON_NAN)

    def run(self, execute: Callable[..., Any], state: Any, *args: Any, **kwargs: Any):
        batch, device = batch_size((state,) + args, kwargs, "Gibbs")
        c = self.chains
        n = batch * c
        dtype = weight_dtype((state, args, kwargs))
        # Per-problem rows in a plain object would not be repeated per chain nor copied.
        refuse_hidden_rows("the state given to Gibbs", state, batch, "Gibbs", "chain", _UNREPEATED)
        state, args, kwargs = expand_inputs((state, args, kwargs), c)
        # The chain state is the program's to update: give it memory of its own.
        state = map_tensors(torch.clone, state)
        inputs = InPlaceInputs()  # an input the sweep updates in place moves with the chains
        for t in leaves((args, kwargs)):
            if isinstance(t, torch.Tensor) and t.dim() > 0 and t.shape[0] == n:
                inputs.watch(t)
        spec = _structure(state)
        chain = _Chains(self, batch, device, dtype)
        kept: dict[str, list[torch.Tensor]] = {}
        sweeps = self.burn_in + self.samples * self.thin
        with torch.set_grad_enabled(self.grad):
            for sweep in range(sweeps):
                after = sweep - self.burn_in
                keep = after >= 0 and after % self.thin == self.thin - 1
                messenger = GibbsMessenger(batch, c, dtype, self.on_nan, keep)
                with messenger:
                    state = execute(state, *args, **kwargs)
                if _structure(state) != spec:
                    raise SiteShapeError(
                        "a Gibbs program is one sweep: it takes the chain state as its first "
                        "argument and returns the new state of the same structure and shapes; "
                        f"got {_structure(state)} for a state of {spec}"
                    )
                # a state that passed no site is seen only here
                refuse_hidden_rows("the state a Gibbs sweep returned", state, n, "Gibbs", "chain")
                if keep:
                    _check_generated(kept, messenger.generated, len(chain.rel))
                    for name, value in messenger.generated.items():
                        kept.setdefault(name, []).append(value)
                    anc = chain.keep(messenger.rel, messenger.off)
                    if anc is not None:
                        state = _reindex(state, anc, n)
                        inputs.reindex(anc)
        samples = {
            name: torch.stack([unflatten(v, batch, c) for v in vals]) for name, vals in kept.items()
        }
        return chain.result(samples, unflatten(state, batch, c))


class _Chains:
    """The weights of a Gibbs run's chains over its kept sweeps, and their resampling.

    A weight is carried as rel (B, C) + off (B,) float64: off takes each site's per-problem
    maximum (and the evidence estimates), so a huge constant never eats rel's digits.
    """

    def __init__(self, interp: Gibbs, batch: int, device: torch.device, dtype: torch.dtype):
        self.interp, self.B, self.C, self.dtype = interp, batch, interp.chains, dtype
        self.device = device
        self.rel: list[torch.Tensor] = []  # per kept sweep (B, C)
        self.off: list[torch.Tensor] = []  # per kept sweep (B,) float64
        self.sweep_ess: list[torch.Tensor] = []
        self.resampled: list[torch.Tensor] = []
        # log w(x_r) of each chain at its last resampling (0 before any), in parts, and
        # log Zhat_r, the evidence estimate at that resampling (0 before any).
        self.ref_rel = torch.zeros(batch, self.C, dtype=dtype, device=device)
        self.ref_off = torch.zeros(batch, dtype=torch.float64, device=device)
        self.log_zref = torch.zeros(batch, dtype=torch.float64, device=device)
        self.rule = ResampleRule(interp.resample, interp.ess_threshold, self.C, batch, device)
        self.resample_fn = RESAMPLERS.get(interp.resampler)
        self.offsets = (torch.arange(batch, device=device) * self.C)[:, None]
        self.identity = torch.arange(self.C, device=device).expand(batch, self.C)

    def keep(self, rel: torch.Tensor | None, off: torch.Tensor | None) -> torch.Tensor | None:
        """Record a kept sweep's weights; the flat (B*C,) ancestor rows if any problem is
        resampled now, else None."""
        if rel is None:  # no weighted site in the sweep: every state weighs 1
            rel = torch.zeros(self.B, self.C, dtype=self.dtype, device=self.device)
            off = torch.zeros(self.B, dtype=torch.float64, device=self.device)
        # The chain's weight Zhat_r * w(x_s) / w(x_r); the parts subtract separately.
        rel_w = rel - self.ref_rel
        self.rel.append(rel_w)
        self.off.append(off - self.ref_off + self.log_zref)
        lse = torch.logsumexp(rel_w, -1)  # (B,)
        alive = lse.isfinite()
        weights = torch.where(alive[:, None], (rel_w - lse[:, None]).exp(), 1.0 / self.C)
        sum_sq = (weights * weights).sum(-1)
        self.sweep_ess.append(torch.where(alive, sum_sq.reciprocal(), 0.0))
        need = self.rule.need(sum_sq, alive)
        if need is None:  # resample="never"
            return None
        # A problem whose chains all died cannot be resampled: its sampler stops (Zhat = 0).
        self.log_zref = torch.where(lse == -math.inf, -math.inf, self.log_zref)
        self.resampled.append(need)
        if not bool(need.any()):
            return None
        anc = torch.where(need[:, None], self.resample_fn(weights), self.identity)
        # Zhat_s = Zhat_r * mean_c w(x_s) / w(x_r), the evidence estimate carried on.
        z = self.log_zref + (off - self.ref_off) + lse.double() - math.log(self.C)
        self.log_zref = torch.where(need, z, self.log_zref)
        self.ref_rel = torch.where(need[:, None], rel.gather(1, anc), self.ref_rel)
        self.ref_off = torch.where(need, off, self.ref_off)
        return (anc + self.offsets).view(-1)

    def result(self, samples: dict[str, torch.Tensor], state: Any) -> GibbsResult:
        rel = torch.stack(self.rel)  # (S, B, C)
        off = torch.stack(self.off)  # (S, B)
        s, b, c = rel.shape
        # The estimator's weights, normalised jointly over (sweep, chain) per problem.
        top = off.amax(0)
        top = torch.where(top.isfinite(), top, 0.0)
        centred = rel + (off - top).to(self.dtype)[..., None]
        flat = centred.permute(1, 0, 2).reshape(b, s * c)
        lse = torch.logsumexp(flat, -1, keepdim=True)
        failed = ~lse.squeeze(-1).isfinite()
        normalized = torch.where(failed[:, None], math.nan, (flat - lse).exp())
        normalized = normalized.reshape(b, s, c).permute(1, 0, 2)
        # log of the mean weight as max + log mean(exp(w - max)), not lse - log(S*C): equal
        # weights give exactly their value (0 without weights), not a rounding of log(S*C).
        m = torch.where(failed[:, None], 0.0, flat.amax(-1, keepdim=True))
        log_mean = (m + (flat - m).exp().mean(-1, keepdim=True).log()).squeeze(-1)
        log_evidence = torch.where(
            failed, failure_value(lse.squeeze(-1)), log_mean.double() + top
        ).to(self.dtype)
        log_weights = rel + off.to(self.dtype)[..., None]
        log_weights = torch.where(failed[None, :, None], math.nan, log_weights)
        if self.interp.resample == "never":
            resampled = torch.zeros(s, b, dtype=torch.bool, device=self.device)
        else:
            resampled = torch.stack(self.resampled)
        return GibbsResult(
            samples=samples,
            log_weights=log_weights,
            state=state,
            failed=failed,
            log_evidence=log_evidence,
            sweep_ess=torch.stack(self.sweep_ess),
            resampled=resampled,
            _normalized=normalized,
        )


def _check_generated(kept: dict[str, list], generated: dict[str, Any], done: int) -> None:
    """Every kept sweep must give the same generate sites a value: one that a sweep skipped
    (or ran for the first time) would leave its samples out of step with the sweeps'
    weights. ``done``: the kept sweeps before this one."""
    if not done or set(generated) == set(kept):
        return
    missing, new = sorted(set(kept) - set(generated)), sorted(set(generated) - set(kept))
    which = (f"skipped {missing}" if missing else "") + (
        f"{' and ' if missing else ''}ran {new} for the first time" if new else ""
    )
    raise RimError(
        f"Gibbs: kept sweep {done + 1} {which}, so the kept samples would not line up with the "
        "sweeps' weights: call each rim.generate site once or more in every sweep"
    )


def _structure(state: Any) -> list:
    """What the state's leaves are: tensor shapes, and the types of other values (a sweep may
    change a Python value it keeps, such as a counter, but not what it is)."""
    return [
        tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__ for t in leaves(state)
    ]


def _reindex(state: Any, rows: torch.Tensor, n: int) -> Any:
    """Every (N, ...) tensor of the state takes rows ``rows`` (the resampled chains)."""

    def take(t: Any) -> Any:
        if isinstance(t, torch.Tensor) and t.dim() > 0 and t.shape[0] == n:
            return t.index_select(0, rows.to(t.device))
        return t

    return map_tensors(take, state)
