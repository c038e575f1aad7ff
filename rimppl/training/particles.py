"""Particles over a trained reasoner: SMC between supervision steps, and the baselines.

The trained network is wrapped in stochastic proposals (:mod:`rimppl.models.proposals`:
Gaussian noise around every output of f and around z0), the whole evaluation episode is one
program (:func:`rimppl.programs.episode.deep_supervision`), and after every supervision step
the "answer" site weighs each particle's decoded answer (:mod:`rimppl.models.answer_weights`:
the task's verifier, the learned halting head, or both). ``rim.SMC`` then resamples the
particles of a problem when their ESS drops, moving y, z (and a RIMformer's history) along
one ancestry. The same machine with ``weight="none", resample="never"`` is K independent noisy
runs, from which the baselines select after the run.

Decoders (one answer per problem out of K particles):

- SMC: ``best`` (the highest final weight), ``vote`` (the weighted vote over distinct
  decoded answers), ``verified`` (the highest-weight particle whose answer passes the
  verifier; the best otherwise).
- independent runs: ``verifier`` (fewest defects: best-of-K by the verifier), ``qhalt``
  (highest final halting logit), ``vote`` (majority vote), ``top1`` (highest mean top-1
  probability over supervision steps: C-Voting), ``halt_first`` (the particle whose q_halt
  crosses 0 first, with its answer at that step: "speed is confidence").

Network calls are counted per problem: K x supervision steps x recursions x (latent
updates + 1), the same count an Unroll of K x as many supervision steps costs.

>>> import torch
>>> from rimppl.tasks import TASKS
>>> from rimppl.models.trm import TRMConfig
>>> from rimppl.training.reasoner import Reasoner
>>> task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=4)
>>> meta = task.meta
>>> r = Reasoner("trm", TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16,
...                               layers=1, puzzle_emb_len=1), cycles=1, steps=1)
>>> cfg = ParticleConfig(particles=8, weight="verifier", noise=0.3)
>>> out = run_particles(r, task, task.test_split(), cfg, sup_steps=2)
>>> sorted(out.answers), out.answers["best"].shape, out.calls_per_problem
(['best', 'verified', 'vote'], torch.Size([4, 16]), 32)
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any

import torch
from tqdm.auto import tqdm

import rimppl as rim
from rimppl.errors import RimError
from rimppl.models.answer_weights import FORMS, WEIGHTS, AnswerWeight
from rimppl.models.proposals import NoisyInit, NoisyUpdate, StepClock
from rimppl.programs import PROGRAMS
from rimppl.programs.episode import deep_supervision

SMC_DECODERS = ("best", "vote", "verified")
INDEPENDENT_DECODERS = ("verifier", "qhalt", "vote", "top1", "halt_first")


class ParticleError(RimError, ValueError):
    """Particle settings that cannot run (the message names the option)."""


@dataclass(frozen=True)
class ParticleConfig:
    """How a trained reasoner runs with particles.

    particles: K per problem. weight: "none" | "verifier" | "qhalt" | "both". form:
    "increment" | "potential". lam: the verifier's inverse temperature. noise: sigma of the
    Gaussian around every output of f; noise_decay: its factor per supervision step.
    init_noise: sigma around z0 (default: ``noise``). resample: "adaptive" | "always" |
    "never"; ess_threshold; resampler: a scheme of ``rim.interpreters.resampling``.
    every: "step" (weigh and resample after every supervision step) or "recursion" (after
    every recursion; the noise decay then counts recursions). seed: the noise and the
    resampling draws, so one command gives one answer (None: torch's global generator as it
    stands).
    """

    particles: int = 16
    weight: str = "verifier"
    form: str = "increment"
    lam: float = 1.0
    noise: float = 0.3
    noise_decay: float = 1.0
    init_noise: float | None = None
    resample: str = "adaptive"
    ess_threshold: float = 0.5
    resampler: str = "systematic"
    every: str = "step"
    seed: int | None = 0

    def validate(self, task) -> ParticleConfig:
        if not isinstance(self.particles, int) or self.particles < 1:
            raise ParticleError(f"particles must be a positive integer, got {self.particles!r}")
        if self.weight not in WEIGHTS:
            raise ParticleError(f"unknown weight {self.weight!r}; choose one of {WEIGHTS}")
        if self.form not in FORMS:
            raise ParticleError(f"unknown weight form {self.form!r}; choose one of {FORMS}")
        if self.weight in ("verifier", "both") and not getattr(task, "has_verifier", False):
            raise ParticleError(
                f"weight {self.weight!r} needs a verifier, and task {task.name!r} has none: "
                "use weight qhalt (the learned halting head)"
            )
        for key in ("noise", "lam"):
            v = getattr(self, key)
            if not (v >= 0 and v < float("inf")):
                raise ParticleError(f"{key} must be a finite number >= 0, got {v}")
        if self.init_noise is not None and not self.init_noise >= 0:
            raise ParticleError(f"init_noise must be >= 0, got {self.init_noise}")
        if self.every not in ("step", "recursion"):
            raise ParticleError(f"every must be 'step' or 'recursion', got {self.every!r}")
        if self.seed is not None and (not isinstance(self.seed, int) or self.seed < 0):
            raise ParticleError(f"seed must be a non-negative integer or None, got {self.seed!r}")
        if not 0 < self.noise_decay <= 1:
            raise ParticleError(f"noise_decay must lie in (0, 1], got {self.noise_decay}")
        self.interpreter()  # the SMC options (resampler, resample, ess_threshold) are valid
        if self.particles > 1 and self.noise == 0 and (self.init_noise or 0) == 0:
            raise ParticleError(
                f"{self.particles} particles without noise are {self.particles} copies of one "
                "deterministic run: set noise > 0 (e.g. 0.3)"
            )
        return self

    def interpreter(self) -> rim.SMC:
        return rim.SMC(particles=self.particles, resample=self.resample,
                       ess_threshold=self.ess_threshold, resampler=self.resampler)  # fmt: skip

    @property
    def sigma0(self) -> float:
        return self.noise if self.init_noise is None else self.init_noise


@dataclass
class ParticleResult:
    """Per problem: each decoder's answer (N, L), and what the run cost and saw."""

    answers: dict[str, torch.Tensor]
    q_halt: dict[str, torch.Tensor]  # (N,) halting logit of each decoder's chosen particle
    calls_per_problem: int
    distinct: torch.Tensor  # (N,) distinct final answers among the K particles
    any_verified: torch.Tensor | None  # (N,) some particle's answer passes the verifier
    ess: torch.Tensor  # (S, N) ESS after each weighted step (empty without weights)
    resampled: torch.Tensor  # (S, N)
    config: dict[str, Any]


def episode_machine(reasoner, task, cfg: ParticleConfig, *, record=None) -> rim.Machine:
    """The reasoner's networks as proposals, its Reweighters, and the answer weight."""
    clock = StepClock()
    gen_net = reasoner.net_h if reasoner.net_h is not None else reasoner.trm.net
    answer = AnswerWeight(
        reasoner.trm.logits,
        reasoner.trm.q_logits,
        task if cfg.weight in ("verifier", "both") else None,
        weight=cfg.weight,
        form=cfg.form,
        lam=cfg.lam if cfg.lam > 0 else 1.0,
        clock=clock,
    )
    if record is not None:
        answer = _Recording(answer, reasoner, record)
    reweight = dict(reasoner.machine_reweighters())
    reweight["answer"] = answer
    return rim.Machine(
        deep_supervision,
        solve={
            "z": NoisyUpdate(reasoner.trm.net, cfg.noise, cfg.noise_decay, clock),
            "y0": NoisyInit(0.0, clock),
            "z0": NoisyInit(cfg.sigma0, clock),
        },
        generate={"y": NoisyUpdate(gen_net, cfg.noise, cfg.noise_decay, clock)},
        reweight=reweight,
    )


class _Recording:
    """The answer weight, also keeping per-step answers, q_halt and mean top-1 probability
    (only meaningful without resampling: the records are in particle order of each step)."""

    def __init__(self, inner, reasoner, record: dict):
        self.inner, self.reasoner, self.record = inner, reasoner, record

    def __call__(self, y, y_previous, tokens):
        logits = self.reasoner.trm.logits(y)  # (N, L, V)
        probs = torch.softmax(logits.float(), -1)
        self.record.setdefault("answers", []).append(logits.argmax(-1))
        self.record.setdefault("q_halt", []).append(self.reasoner.trm.q_logits(y)[:, 0].float())
        self.record.setdefault("top1", []).append(probs.max(-1).values.mean(-1))
        return self.inner(y, y_previous, tokens)


def _calls(reasoner, sup_steps: int, cycles: int, steps: int, particles: int) -> int:
    return particles * sup_steps * cycles * (steps + 1)


@torch.no_grad()
def run_particles(
    reasoner,
    task,
    split,
    cfg: ParticleConfig,
    *,
    sup_steps: int,
    cycles: int | None = None,
    steps: int | None = None,
    batch_size: int = 16,
    progress: bool = False,
) -> ParticleResult:
    """Run every problem of ``split`` with ``cfg.particles`` particles (see module doc).

    ``batch_size`` problems run at once (batch_size x K rows per network call).
    """
    cfg.validate(task)
    if sup_steps < 1:
        raise ParticleError(f"sup_steps must be >= 1, got {sup_steps}")
    independent = cfg.weight == "none" and cfg.resample == "never"
    device = next(reasoner.parameters()).device
    cycles, steps = cycles or reasoner.cycles, steps or reasoner.steps
    kwargs: dict[str, Any] = dict(cycles=cycles, steps=steps)
    if reasoner.history:
        kwargs["k"] = reasoner.k
        if cfg.every == "recursion":
            raise ParticleError(
                f"every='recursion' would restart {reasoner.program_name}'s history at every "
                "recursion: weigh per supervision step (every='step')"
            )
    kwargs["per_recursion"] = cfg.every == "recursion"
    inner = PROGRAMS.build(reasoner.program_name).program
    interp = cfg.interpreter()
    decoders = INDEPENDENT_DECODERS if independent else SMC_DECODERS
    if not task.has_verifier:
        decoders = tuple(d for d in decoders if d not in ("verifier", "verified"))
    parts: dict[str, list] = {d: [] for d in decoders}
    q_parts: dict[str, list] = {d: [] for d in decoders}
    distinct, verified, ess, resampled = [], [], [], []
    was_training = reasoner.training
    reasoner.eval()
    n = len(split)
    bar = tqdm(total=n, unit="puzzle", desc=f"smc K={cfg.particles}", disable=not progress,
               leave=False)  # fmt: skip
    with _seeded(cfg.seed, device):
        try:
            for start in range(0, n, batch_size):
                rows = slice(start, min(start + batch_size, n))
                tokens = split.inputs[rows].to(device)  # (b, L)
                ids = split.puzzle_ids[rows].to(device)
                b = tokens.shape[0]
                record: dict | None = {} if independent else None
                machine = episode_machine(reasoner, task, cfg, record=record)
                x = reasoner.trm.embed(tokens, ids)  # (b, P + L, D)
                y0, z0 = reasoner.initial_carry(b)
                res = machine.run(interp, x, y0, z0, tokens, inner=inner, sup_steps=sup_steps,
                                  **kwargs)  # fmt: skip
                y = res.values[0]  # (b, K, P + L, D)
                K = cfg.particles
                flat = y.reshape(b * K, *y.shape[2:])
                answers = reasoner.trm.logits(flat).argmax(-1).view(b, K, -1)  # (b, K, L)
                q = reasoner.trm.q_logits(flat)[:, 0].float().view(b, K)
                lw = res.log_weights  # (b, K)
                defects = None
                if task.has_verifier:
                    defects = task.verify(tokens.repeat_interleave(K, 0),
                                          answers.reshape(b * K, -1)).view(b, K)  # fmt: skip
                    verified.append((defects == 0).any(1).cpu())
                distinct.append(_distinct(answers).cpu())
                ess.append(res.ess.cpu())
                resampled.append(res.resampled.cpu())
                chosen = _decode(decoders, answers, q, lw, defects, record, b, K)
                for d, (ans, qq) in chosen.items():
                    parts[d].append(ans.cpu())
                    q_parts[d].append(qq.cpu())
                bar.update(b)
        finally:
            bar.close()
            reasoner.train(was_training)
    return ParticleResult(
        answers={d: torch.cat(v) for d, v in parts.items()},
        q_halt={d: torch.cat(v) for d, v in q_parts.items()},
        calls_per_problem=_calls(reasoner, sup_steps, cycles, steps, cfg.particles),
        distinct=torch.cat(distinct),
        any_verified=torch.cat(verified) if verified else None,
        ess=torch.cat(ess, 1) if ess and ess[0].numel() else torch.zeros(0, n),
        resampled=torch.cat(resampled, 1)
        if resampled and resampled[0].numel()
        else torch.zeros(0, n, dtype=torch.bool),
        config={**asdict(cfg), "sup_steps": sup_steps, "cycles": cycles, "steps": steps},
    )


@contextmanager
def _seeded(seed: int | None, device: torch.device):
    """Torch's generator seeded for the block and restored after it (None: left as it is),
    so a run is reproducible without disturbing the caller's random state."""
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else [],
                               enabled=seed is not None):  # fmt: skip
        if seed is not None:
            torch.manual_seed(seed)
        yield


def _pick(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """values (b, K, ...) at particle idx (b,) -> (b, ...)."""
    return values[torch.arange(values.shape[0], device=values.device), idx]


def _distinct(answers: torch.Tensor) -> torch.Tensor:
    """(b,) number of distinct answers among each problem's K particles."""
    b, K, L = answers.shape
    _, inverse = torch.unique(answers.reshape(b * K, L), dim=0, return_inverse=True)
    ids = inverse.view(b, K).sort(1).values
    return 1 + (ids[:, 1:] != ids[:, :-1]).sum(1)


def _vote(answers: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """(b,) the particle holding the answer with the largest total weight (ties: the
    heaviest single particle among the tied answers' holders, then the lowest index)."""
    b, K, L = answers.shape
    _, inverse = torch.unique(answers.reshape(b * K, L), dim=0, return_inverse=True)
    groups = inverse.view(b, K)  # (b, K) answer id of each particle
    totals = torch.zeros(b, int(inverse.max()) + 1, dtype=weights.dtype, device=weights.device)
    totals.scatter_add_(1, groups, weights)
    mass = totals.gather(1, groups)  # (b, K) total weight of each particle's answer
    # Lexicographic: answer mass first, then the particle's own weight.
    best = mass.max(1, keepdim=True).values
    candidate = torch.where(mass >= best, weights, torch.full_like(weights, -1.0))
    return candidate.argmax(1)


def _decode(decoders, answers, q, lw, defects, record, b, K):
    """{decoder: (answers (b, L), q_halt (b,))}."""
    out = {}
    weights = torch.nan_to_num(lw.exp(), nan=0.0)  # a failed problem: all weights 0
    big = torch.finfo(torch.float32).max
    for d in decoders:
        if d == "best":
            idx = torch.nan_to_num(lw, nan=-big).argmax(1)
        elif d == "verified":
            ok = defects == 0
            score = torch.where(ok, torch.nan_to_num(lw, nan=-big), torch.full_like(lw, -big))
            idx = torch.where(ok.any(1), score.argmax(1), torch.nan_to_num(lw, nan=-big).argmax(1))
        elif d == "vote":
            w = weights if record is None else torch.ones_like(weights)
            idx = _vote(answers, w)
        elif d == "verifier":
            # fewest defects; ties by the halting head
            key = -defects.double() * 1e6 + q.double().clamp(-1e5, 1e5)
            idx = key.argmax(1)
        elif d == "qhalt":
            idx = q.argmax(1)
        elif d == "top1":
            top1 = torch.stack(record["top1"]).mean(0).view(b, K)  # (b, K) mean over steps
            idx = top1.argmax(1)
        elif d == "halt_first":
            out[d] = _halt_first(record, answers, q, b, K)
            continue
        else:  # pragma: no cover - the tuples above list every decoder
            raise ParticleError(f"unknown decoder {d!r}")
        out[d] = (_pick(answers, idx), _pick(q, idx))
    return out


def _halt_first(record, answers, q, b, K):
    """The particle whose q_halt crosses 0 at the earliest step, with its answer then."""
    qs = torch.stack(record["q_halt"]).view(-1, b, K)  # (S, b, K)
    steps_ = qs.shape[0]
    halted = qs > 0
    first = torch.where(halted.any(0), halted.float().argmax(0), steps_)  # (b, K)
    # earliest step, ties by the q_halt at that step
    q_at = qs.gather(0, first.clamp(max=steps_ - 1)[None]).squeeze(0)
    key = -first.double() * 1e6 + q_at.double().clamp(-1e5, 1e5)
    idx = key.argmax(1)  # (b,)
    step = first.gather(1, idx[:, None]).squeeze(1).clamp(max=steps_ - 1)  # (b,)
    all_answers = torch.stack(record["answers"]).view(steps_, b, K, -1)  # (S, b, K, L)
    rows = torch.arange(b, device=idx.device)
    chosen = all_answers[step, rows, idx]  # (b, L)
    return chosen, qs[step, rows, idx]


__all__ = [
    "INDEPENDENT_DECODERS",
    "SMC_DECODERS",
    "ParticleConfig",
    "ParticleError",
    "ParticleResult",
    "episode_machine",
    "run_particles",
]


def score_particles(task, split, result: ParticleResult) -> dict[str, dict[str, float]]:
    """{decoder: task metrics} of a particle run's answers."""
    return {d: task.score(split, a, result.q_halt[d]) for d, a in result.answers.items()}


# The fields of a result row that say what ran; the rest of a row is the task's metrics.
ROW_FIELDS = ("method", "decoder", "particles", "weight", "calls")


def compare(
    reasoner,
    task,
    split,
    cfg: ParticleConfig,
    *,
    sup_steps: int,
    cycles: int | None = None,
    steps: int | None = None,
    batch_size: int = 16,
    eval_batch_size: int = 256,
    progress: bool = False,
    baselines: bool = True,
) -> list[dict[str, Any]]:
    """SMC against its baselines at equal network calls, on one split (``baselines=False``:
    the SMC rows only).

    Rows: the deterministic unroll (``sup_steps``, and K x ``sup_steps`` supervision steps:
    the same calls as K particles), K independent noisy runs with every selection rule, and
    SMC with ``cfg``'s weight and every SMC decoder. Each row: method, decoder, particles,
    weight, network calls per problem, the task's metrics (and, with a verifier, the share of
    problems where some particle's answer verifies).
    """
    from rimppl.training.evaluate import predict

    cycles, steps = cycles or reasoner.cycles, steps or reasoner.steps
    K = cfg.particles
    rows: list[dict[str, Any]] = []
    for mult in sorted({1, K}) if baselines else ():
        preds, q = predict(reasoner, split, sup_steps=mult * sup_steps,
                           batch_size=eval_batch_size, cycles=cycles, steps=steps)  # fmt: skip
        rows.append(dict(method="unroll", decoder=f"{mult * sup_steps} steps", particles=1,
                         weight="-", calls=_calls(reasoner, mult * sup_steps, cycles, steps, 1),
                         **task.score(split, preds[-1], q[-1])))  # fmt: skip
    runs = [("independent", ParticleConfig(**{**asdict(cfg), "weight": "none",
                                               "resample": "never"}))]  # fmt: skip
    runs = (runs if baselines else []) + [("smc", cfg)]
    for method, c in runs:
        res = run_particles(reasoner, task, split, c, sup_steps=sup_steps, cycles=cycles,
                            steps=steps, batch_size=batch_size, progress=progress)  # fmt: skip
        for decoder, metrics in score_particles(task, split, res).items():
            row = dict(method=method, decoder=decoder, particles=K, weight=c.weight,
                       calls=res.calls_per_problem, **metrics)  # fmt: skip
            if res.any_verified is not None:
                row["some_particle_verified"] = res.any_verified.double().mean().item()
            row["distinct_answers"] = res.distinct.double().mean().item()
            if res.ess.numel():
                row["mean_ess"] = res.ess.mean().item()
                row["resampled_steps"] = res.resampled.double().sum(0).mean().item()
            rows.append(row)
    return rows
