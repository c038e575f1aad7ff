"""Particles over a trained reasoner: SMC between supervision steps, and the baselines.

The trained network is wrapped in stochastic proposals (:mod:`rimppl.models.proposals`:
Gaussian noise around every output of f and around z0), the whole evaluation episode is one
program (:func:`rimppl.programs.episode.deep_supervision`), and after every supervision step
the "answer" site weighs each particle's decoded answer (:mod:`rimppl.models.answer_weights`:
the task's verifier, the learned halting head, or both). ``rim.SMC`` then resamples the
particles of a problem when their ESS drops, moving y, z (and a RIMformer's history) along
one ancestry. The same machine with ``weight="none", resample="never"`` is K independent noisy
runs, from which the baselines select after the run.

The decoders that pick one answer per problem out of K particles are
:mod:`rimppl.evaluation.decoders`; :mod:`rimppl.evaluation.compare` scores them against the
baselines.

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
>>> list(out.answers)
['best', 'vote', 'verified', 'first_verified', 'best_weight_any_step', 'vote_all_steps']
>>> out.answers["best"].shape, out.calls_per_problem
(torch.Size([4, 16]), 32)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

import rimppl as rim
from rimppl import settings
from rimppl.errors import RimError
from rimppl.evaluation.decoders import (
    DECODERS,
    INDEPENDENT_DECODERS,
    NEEDS_VALUE,
    NEEDS_VERIFIER,
    SMC_DECODERS,
    Steps,
    count_distinct,
    decode,
)
from rimppl.interpreters.resampling import RESAMPLE_MODES, RESAMPLERS
from rimppl.models.answer_weights import FORMS, WEIGHTS, AnswerWeight
from rimppl.models.proposals import NOISE_PLACES, CopyMove, NoisyInit, NoisyUpdate, StepClock
from rimppl.programs import PROGRAMS
from rimppl.programs.episode import deep_supervision
from rimppl.seeding import seeded
from rimppl.settings import setting


class ParticleError(RimError, ValueError):
    """Particle settings that cannot run (the message names the option)."""

    @classmethod
    def of(cls, field: str, problem: str) -> ParticleError:
        return cls(f"{field}: {problem}")


EVERY = ("step", "recursion")
PLACES = NOISE_PLACES  # where Gaussian noise goes: z, y, or both
TEMPERS = ("none", "linear")


def _resamplers() -> tuple[str, ...]:
    return tuple(RESAMPLERS.names())


@dataclass(frozen=True)
class ParticleConfig:
    """How a trained reasoner runs with particles; each field's bounds, choices and help are
    written once, here (:mod:`rimppl.settings`): ``rimppl eval``'s particle flags are built
    from them and :meth:`validate` checks them.

    every: "step" weighs and resamples after every supervision step, "recursion" after every
    recursion (the noise decay then counts recursions). seed: None leaves torch's global
    generator as it stands (one command gives one answer only with a seed).
    """

    particles: int = setting(16, low=1, help="K, particles per problem")
    weight: str = setting(
        "verifier",
        choices=WEIGHTS,
        help="what weighs a particle's answer (qhalt: the learned halting "
        "head only; value: the learned value head, for runs trained with value=true; none: "
        "independent runs)",
    )
    form: str = setting(
        "increment",
        choices=FORMS,
        help="weigh the change of the answer's potential per step, or the potential itself",
    )
    lam: float = setting(
        1.0,
        low=0.0,
        low_open=True,
        help="lambda, the verifier's inverse temperature (weight "
        "exp(-lambda x defects); > 0: lambda 0 would ignore the "
        "verifier, use --weight none or qhalt for that)",
    )
    noise: float = setting(0.3, low=0.0, help="sigma of the Gaussian around every output of f")
    noise_decay: float = setting(
        1.0,
        low=0.0,
        low_open=True,
        high=1.0,
        help="sigma's factor per supervision step (or recursion)",
    )
    init_noise: float | None = setting(
        None, low=0.0, help="sigma around z0 (none: the same as noise)"
    )
    noise_on: str = setting(
        "both",
        choices=PLACES,
        help="which updates get noise: latent (z), solution (y), or both",
    )
    init_on: str = setting(
        "latent",
        choices=PLACES,
        help="which initial state gets init_noise: latent (z0), solution (y0), or both",
    )
    temper: str = setting(
        "none",
        choices=TEMPERS,
        help="the weight's temperature over the weighted steps: none (1 throughout); "
        "linear (beta from temper_start at the first step up to 1 at the last)",
    )
    temper_start: float = setting(
        0.0, low=0.0, high=1.0, help="beta at the first weighted step (temper linear)"
    )
    move_steps: int = setting(
        0,
        low=0,
        help="resample-move: noisy latent updates of the copies after each weighing (each "
        "counted as K network calls per step)",
    )
    soft: float = setting(
        0.0,
        low=0.0,
        high=1.0,
        high_open=True,
        help="soft resampling: draw from (1 - soft) W + soft / K, offspring weighted by "
        "the correction (0: plain resampling)",
    )
    resample: str = setting(
        "adaptive",
        choices=RESAMPLE_MODES,
        help="adaptive: when ESS < ess_threshold x K; always; never",
    )
    ess_threshold: float = setting(0.5, low=0.0, high=1.0, help="ESS fraction of K")
    resampler: str = setting("systematic", choices=_resamplers, help="the resampling scheme")
    every: str = setting(
        "step", choices=EVERY, help="weigh and resample per supervision step or per recursion"
    )
    seed: int | None = setting(
        0, low=0, help="seed of the noise and resampling draws (none: torch's global generator)"
    )
    decoders: str = setting(
        "all",
        help="the decoders to report: all (those the task allows), or a comma-separated "
        "list of " + ", ".join(DECODERS),
    )

    def validate(self, task) -> ParticleConfig:
        """Every field against its description, then what depends on the task or on two
        fields; the first problem raises a ParticleError naming the field. Returns self."""
        settings.validate(self, error=ParticleError.of)
        if self.weight in ("verifier", "both") and not getattr(task, "has_verifier", False):
            raise ParticleError(
                f"weight {self.weight!r} needs a verifier, and task {task.name!r} has none: "
                "use weight qhalt (the learned halting head)"
            )
        self.chosen_decoders(task, independent=False, value=True)  # names against the task
        self._check_diversity()
        if self.particles > 1 and self.noise == 0 and (self.init_noise or 0) == 0:
            raise ParticleError(
                f"{self.particles} particles without noise are {self.particles} copies of one "
                "deterministic run: set noise > 0 (e.g. 0.3)"
            )
        return self

    def _check_diversity(self) -> None:
        """The diversity options refused where they would do nothing."""
        if self.temper == "none" and self.temper_start != 0:
            raise ParticleError("temper_start: acts only with temper linear: set temper linear")
        if self.temper != "none" and self.weight == "none":
            raise ParticleError("temper: weight none weighs nothing to temper: drop --temper")
        if self.noise_on != "both" and self.noise == 0:
            raise ParticleError(f"noise_on: {self.noise_on} places the update noise, and noise "
                                "is 0: set noise > 0 (e.g. 0.3), or drop --noise-on")  # fmt: skip
        if self.init_on != "latent" and self.sigma0 == 0:
            raise ParticleError(f"init_on: {self.init_on} places init_noise, which is 0: set "
                                "init_noise > 0 (e.g. 0.3), or drop --init-on")  # fmt: skip
        if self.soft > 0 and self.resample == "never":
            raise ParticleError("soft: resample never draws nothing: drop --soft")
        default = ParticleConfig()
        if self.ess_threshold != default.ess_threshold and self.resample != "adaptive":
            raise ParticleError(f"ess_threshold: acts only with resample adaptive, and resample "
                                f"is {self.resample}: drop --ess-threshold, or set resample "
                                "adaptive")  # fmt: skip
        if self.resampler != default.resampler and self.resample == "never":
            raise ParticleError("resampler: resample never draws nothing: drop --resampler")
        if self.lam != default.lam and self.weight not in ("verifier", "both"):
            raise ParticleError(f"lam: the verifier's inverse temperature, and weight "
                                f"{self.weight} does not weigh by the verifier: drop --lam, or "
                                "set weight verifier or both")  # fmt: skip
        if self.form != default.form and self.weight == "none":
            raise ParticleError("form: weight none weighs nothing: drop --form")
        if self.move_steps and (self.resample == "never" or self.noise == 0):
            raise ParticleError(
                "move_steps: moves part the copies a resampling makes, with noise: needs "
                "resample adaptive or always and noise > 0"
            )

    def beta(self, weighted_steps: int):
        """Step t (1-based) -> the target's temperature (None: untempered)."""
        if self.temper == "none":
            return None
        start, span = self.temper_start, max(weighted_steps - 1, 1)
        return lambda t: min(1.0, start + (1.0 - start) * (t - 1) / span)

    def chosen_decoders(self, task, *, independent: bool, value: bool = False) -> tuple[str, ...]:
        """The decoders a run reports (SMC's, or the independent runs'), in table order; a
        named decoder that is unknown, or needs a verifier the task lacks (or a value head
        the model lacks: ``value``), is refused."""
        verifier = getattr(task, "has_verifier", False)
        own = INDEPENDENT_DECODERS if independent else SMC_DECODERS
        if self.decoders == "all":
            return tuple(
                d
                for d in own
                if (verifier or d not in NEEDS_VERIFIER) and (value or d not in NEEDS_VALUE)
            )
        wanted = [d.strip() for d in self.decoders.split(",") if d.strip()]
        for d in wanted:
            if d not in DECODERS:
                raise ParticleError(
                    f"decoders: {d!r} is not one of all, {', '.join(DECODERS)}: fix the name"
                )
            if d in NEEDS_VERIFIER and not verifier:
                raise ParticleError(
                    f"decoders: {d} needs a verifier, and task {task.name!r} has none: drop "
                    "it (best_weight_any_step and vote_all_steps use every step without one)"
                )
            if d in NEEDS_VALUE and not value:
                raise ParticleError(f"decoders: {d} {NO_VALUE_HEAD}")
        if not wanted:
            raise ParticleError("decoders: empty: name at least one decoder, or all")
        return tuple(d for d in own if d in wanted)

    def check_model(self, reasoner) -> ParticleConfig:
        """What depends on the model: weight value needs a value head. Returns self."""
        if self.weight == "value" and not has_value_head(reasoner):
            raise ParticleError(f"weight value {NO_VALUE_HEAD}")
        return self

    def rank_weight(self, task) -> str:
        """The weight whose potential ranks answers across steps (best_weight_any_step):
        the run's own, or for unweighted runs the verifier where there is one, else qhalt."""
        if self.weight != "none":
            return self.weight
        return "verifier" if getattr(task, "has_verifier", False) else "qhalt"

    def interpreter(self) -> rim.SMC:
        return rim.SMC(
            particles=self.particles,
            resample=self.resample,
            ess_threshold=self.ess_threshold,
            resampler=self.resampler,
            record_weights=True,
            soft=self.soft,
        )

    @property
    def sigma0(self) -> float:
        return self.noise if self.init_noise is None else self.init_noise


NO_VALUE_HEAD = (
    "needs a value head, and this model was trained without one: train it with "
    "--set value=true, or use --weight qhalt (the halting head)"
)


def has_value_head(reasoner) -> bool:
    """Whether the reasoner learned a value (``rimppl train --set value=true``)."""
    return getattr(reasoner.trm, "value_head", None) is not None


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


def episode_machine(
    reasoner, task, cfg: ParticleConfig, *, record: dict | None = None, weighted_steps: int = 1
) -> rim.Machine:
    """The reasoner's networks as proposals, its Reweighters, and the answer weight
    (``weighted_steps``: how many "answer" sites the episode has, for tempering); with
    ``cfg.move_steps`` also the "move" handler (run the program with ``move=True``)."""
    clock = StepClock()
    gen_net = reasoner.net_h if reasoner.net_h is not None else reasoner.trm.net
    answer = AnswerWeight(
        reasoner.trm.logits,
        reasoner.trm.q_logits,
        task if cfg.weight in ("verifier", "both") else None,
        weight=cfg.weight,
        form=cfg.form,
        lam=cfg.lam,
        clock=clock,
        beta=cfg.beta(weighted_steps),
        value_logits=reasoner.trm.value_logits if has_value_head(reasoner) else None,
    )
    if record is not None:
        answer = _Recording(answer, reasoner, record, task if task.has_verifier else None)
    reweight = dict(reasoner.machine_reweighters())
    reweight["answer"] = answer
    z_noise = cfg.noise if cfg.noise_on in ("both", "latent") else 0.0
    y_noise = cfg.noise if cfg.noise_on in ("both", "solution") else 0.0
    z0_noise = cfg.sigma0 if cfg.init_on in ("both", "latent") else 0.0
    y0_noise = cfg.sigma0 if cfg.init_on in ("both", "solution") else 0.0
    scale = getattr(reasoner, "noise_head", None)  # a learned per-row scale, if trained so
    solve = {
        "z": NoisyUpdate(reasoner.trm.net, z_noise, cfg.noise_decay, clock, scale),
        "y0": NoisyInit(y0_noise, clock),
        "z0": NoisyInit(z0_noise, clock),
    }
    if cfg.move_steps:
        solve["move"] = CopyMove(
            reasoner.trm.net, cfg.noise, cfg.move_steps, cfg.particles, cfg.noise_decay, clock,
            scale,
        )  # fmt: skip
    return rim.Machine(
        deep_supervision,
        solve=solve,
        generate={"y": NoisyUpdate(gen_net, y_noise, cfg.noise_decay, clock, scale)},
        reweight=reweight,
    )


class _Recording:
    """The answer weight, also keeping per-step answers, q_halt, mean top-1 probability and
    (with a verifier) defects, in each step's particle order (before its resampling)."""

    def __init__(self, inner, reasoner, record: dict, verifier=None):
        self.inner, self.reasoner, self.record = inner, reasoner, record
        self.verifier = verifier

    def __call__(self, y, y_previous, tokens):
        logits = self.reasoner.trm.logits(y)  # (N, L, V)
        probs = torch.softmax(logits.float(), -1)
        answers = logits.argmax(-1)
        self.record.setdefault("answers", []).append(answers)
        if self.verifier is not None:
            self.record.setdefault("defects", []).append(self.verifier.verify(tokens, answers))
        self.record.setdefault("q_halt", []).append(self.reasoner.trm.q_logits(y)[:, 0].float())
        if has_value_head(self.reasoner):
            self.record.setdefault("value", []).append(self.reasoner.trm.value_logits(y))
        self.record.setdefault("top1", []).append(probs.max(-1).values.mean(-1))
        return self.inner(y, y_previous, tokens)


def network_calls(
    sup_steps: int, cycles: int, steps: int, particles: int, moves: int = 0, weighted: int = 0
) -> int:
    """Network calls per problem: K x supervision steps x recursions x (latent updates + 1),
    plus K x ``moves`` per weighted step (resample-move) over ``weighted`` steps."""
    return particles * (sup_steps * cycles * (steps + 1) + moves * weighted)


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
    checked: bool = False,
    rank_by: str | None = None,
) -> ParticleResult:
    """Run every problem of ``split`` with ``cfg.particles`` particles (see module doc).

    ``batch_size`` problems run at once (batch_size x K rows per network call). ``cycles`` and
    ``steps`` (None: the reasoner's own) are the recursions T and latent updates n per
    supervision step. ``cfg`` is validated here, once (``checked=True``: the caller did).
    ``rank_by`` (None: :meth:`ParticleConfig.rank_weight`) is the weight whose potential
    ranks answers across steps.
    """
    if not checked:
        cfg.validate(task)
    cfg.check_model(reasoner)
    if sup_steps < 1:
        raise ParticleError(f"sup_steps must be >= 1, got {sup_steps}")
    independent = cfg.weight == "none" and cfg.resample == "never"
    device = next(reasoner.parameters()).device
    cycles, steps = reasoner.compute(cycles, steps)
    kwargs: dict[str, Any] = dict(cycles=cycles, steps=steps)
    if reasoner.history:
        kwargs["k"] = reasoner.k
        if cfg.every == "recursion":
            raise ParticleError(
                f"every='recursion' would restart {reasoner.program_name}'s history at every "
                "recursion: weigh per supervision step (every='step')"
            )
    kwargs["per_recursion"] = cfg.every == "recursion"
    weighted_steps = sup_steps * cycles if kwargs["per_recursion"] else sup_steps
    if cfg.move_steps:
        if reasoner.history:
            raise ParticleError(
                f"move_steps: {reasoner.program_name} keeps a history that a move would have "
                "to extend: use move_steps 0 with it"
            )
        kwargs["move"] = True
    inner = PROGRAMS.build(reasoner.program_name).program
    interp = cfg.interpreter()
    decoders = cfg.chosen_decoders(task, independent=independent, value=has_value_head(reasoner))
    rank_by = rank_by or cfg.rank_weight(task)
    parts: dict[str, list] = {d: [] for d in decoders}
    q_parts: dict[str, list] = {d: [] for d in decoders}
    distinct, verified, ess, resampled = [], [], [], []
    was_training = reasoner.training
    reasoner.eval()
    n = len(split)
    bar = tqdm(
        total=n, unit="puzzle", desc=f"smc K={cfg.particles}", disable=not progress, leave=False
    )
    with seeded(cfg.seed, device):
        try:
            for start in range(0, n, batch_size):
                rows = slice(start, min(start + batch_size, n))
                tokens = split.inputs[rows].to(device)  # (b, L)
                ids = split.puzzle_ids[rows].to(device)
                b = tokens.shape[0]
                record: dict = {}
                machine = episode_machine(
                    reasoner, task, cfg, record=record, weighted_steps=weighted_steps
                )
                x = reasoner.trm.embed(tokens, ids)  # (b, P + L, D)
                y0, z0 = reasoner.initial_carry(b)
                res = machine.run(
                    interp, x, y0, z0, tokens, inner=inner, sup_steps=sup_steps, **kwargs
                )
                y = res.values[0]  # (b, K, P + L, D)
                K = cfg.particles
                flat = y.reshape(b * K, *y.shape[2:])
                answers = reasoner.trm.logits(flat).argmax(-1).view(b, K, -1)  # (b, K, L)
                q = reasoner.trm.q_logits(flat)[:, 0].float().view(b, K)
                lw = res.log_weights  # (b, K)
                defects = None
                if task.has_verifier:
                    defects = task.verify(
                        tokens.repeat_interleave(K, 0), answers.reshape(b * K, -1)
                    ).view(b, K)
                    verified.append((defects == 0).any(1).cpu())
                distinct.append(count_distinct(answers).cpu())
                ess.append(res.ess.cpu())
                resampled.append(res.resampled.cpu())
                steps_ = _steps(record, res.step_weights, b, K, rank_by, cfg.lam)
                chosen = decode(
                    decoders,
                    answers,
                    q,
                    lw,
                    defects,
                    record,
                    b,
                    K,
                    independent=independent,
                    steps=steps_,
                )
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
        calls_per_problem=network_calls(
            sup_steps, cycles, steps, cfg.particles, cfg.move_steps, weighted_steps
        ),
        distinct=torch.cat(distinct),
        any_verified=torch.cat(verified) if verified else None,
        ess=torch.cat(ess, 1) if ess and ess[0].numel() else torch.zeros(0, n),
        resampled=torch.cat(resampled, 1)
        if resampled and resampled[0].numel()
        else torch.zeros(0, n, dtype=torch.bool),
        config={**asdict(cfg), "sup_steps": sup_steps, "cycles": cycles, "steps": steps},
    )


def _steps(record: dict, step_weights, b: int, K: int, rank_by: str, lam: float) -> Steps:
    """Every weighted step's particles (:class:`~rimppl.evaluation.decoders.Steps`) from the
    recording and SMC's per-step weights (uniform where the run had no weighted steps)."""
    answers = torch.stack(record["answers"])
    S = answers.shape[0]
    answers = answers.view(S, b, K, -1)
    q = torch.stack(record["q_halt"]).view(S, b, K)
    defects = torch.stack(record["defects"]).view(S, b, K) if "defects" in record else None
    if step_weights is not None and step_weights.shape[0] == S:
        weights = step_weights.float()
    else:
        weights = torch.full((S, b, K), 1.0 / K, device=q.device)
    potential = torch.zeros_like(q)
    if rank_by in ("verifier", "both") and defects is not None:
        potential = potential - lam * defects.float()
    if rank_by in ("qhalt", "both"):
        potential = potential + F.logsigmoid(q)
    value = torch.stack(record["value"]).view(S, b, K) if "value" in record else None
    if rank_by == "value":
        potential = potential + F.logsigmoid(value)
    return Steps(answers, q, defects, weights, potential, value)


__all__ = [
    "INDEPENDENT_DECODERS",
    "SMC_DECODERS",
    "ParticleConfig",
    "ParticleError",
    "ParticleResult",
    "episode_machine",
    "has_value_head",
    "network_calls",
    "run_particles",
]
