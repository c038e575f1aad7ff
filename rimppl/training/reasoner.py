"""The Reasoner: a RIM program, TRM's neural parts and a Reweighter, as one trainable module.

One call is one deep-supervision step: embed the puzzle tokens (and puzzle ids) as x, take the
carried (y, z) (reset to the fixed y0, z0 for rows flagged new), run the Machine for ``cycles``
recursions of ``steps`` latent updates, and read the LM head and the halting head off y. The
new (y, z) come back detached: deep supervision carries the state, never its graph.

The program (``programs.PROGRAMS``: trm, hrm, rima, rimformer) owns the control flow and the
gradient policy; the handlers are ``models.trm`` networks (one f for TRM-like programs, f_L and
f_H for HRM) and Reweighters from ``models.reweighters.REWEIGHTERS`` (identity, ema,
learnable, gated, gated_z, gated_y, lookback; each program names the paper's pairing).

>>> import torch
>>> from rimppl.models.trm import TRMConfig
>>> net = TRMConfig(vocab_size=6, seq_len=16, dim=16, layers=1, puzzle_emb_len=1)
>>> r = Reasoner("rima", net, cycles=2, steps=2)                  # gated EMA by default
>>> tokens, ids = torch.randint(1, 6, (3, 16)), torch.zeros(3, dtype=torch.long)
>>> y, z = r.initial_carry(3)
>>> out = r(tokens, ids, y, z, reset=torch.ones(3, dtype=torch.bool))
>>> out.logits.shape, out.q_halt.shape, out.y.requires_grad
(torch.Size([3, 16, 6]), torch.Size([3]), False)
>>> out = r(tokens, ids, out.y, out.z, cycles=4)                  # more test-time compute

Trained as a stochastic program: with ``noise > 0`` the Solver and Generator are bound as the
Gaussian proposals SMC uses (:class:`~rimppl.models.proposals.NoisyUpdate`); under the default
``Unroll()`` they give their mean (the deterministic reasoner), under ``Unroll(draw=True)`` a
reparameterised draw (what ``rimppl train --set noise=...`` runs). With ``noise == 0`` and
``init_noise == 0`` the networks are bound as they are, exactly as without these options.

>>> noisy = Reasoner("trm", net, cycles=2, steps=2, noise=0.5, noise_on="latent")
>>> y, z = noisy.initial_carry(3)
>>> a = noisy(tokens, ids, y, z, interpreter=rim.Unroll(draw=True)).logits
>>> b = noisy(tokens, ids, y, z).logits                          # the mean: deterministic
>>> bool((a != b).any()), torch.equal(b, noisy(tokens, ids, y, z).logits)
(True, True)
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from torch import nn

import rimppl as rim
from rimppl.models.proposals import NOISE_PLACES, LearnedScale, NoisyUpdate
from rimppl.models.reweighters import make_reweighters, needs_history
from rimppl.models.trm import TRM, ReasoningNet, TRMConfig
from rimppl.programs import PROGRAMS


class ReasonerOutput(NamedTuple):
    logits: torch.Tensor  # (B, L, V), from y at the token positions
    q_halt: torch.Tensor  # (B,) fp32 halting logit: halt when > 0 (or > q_continue)
    y: torch.Tensor  # (B, P + L, D) new solution state, detached
    z: torch.Tensor  # (B, P + L, D) new latent state, detached
    q_continue: torch.Tensor  # (B,) fp32 continue logit (HRM's Q-learning halting)
    value: torch.Tensor | None = None  # (B,) fp32 value logit (None: no value head)


def _point(result: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """(y, z) from what an interpreter returns: Unroll's tuple, or a weighted result's
    self-normalised mean over particles (SMC) for evaluation under other interpreters."""
    if isinstance(result, tuple):
        return result
    if hasattr(result, "estimate") and hasattr(result, "values"):
        return result.estimate(lambda v: v[0]), result.estimate(lambda v: v[1])
    raise TypeError(f"cannot read (y, z) out of an interpreter result {type(result).__name__}")


class Reasoner(nn.Module):
    """A RIM for token puzzles: ``program`` + TRM neural parts + ``reweighter``.

    Args:
        program: a name from ``programs.PROGRAMS`` (trm, hrm, rima, rimformer).
        net: the network shape (``models.trm.TRMConfig``).
        cycles, steps: N recursions of T latent updates per supervision step (defaults;
            each call may override them, e.g. more at test time).
        reweighter: a name from ``models.reweighters.REWEIGHTERS``; None: the program's own.
        alpha: fixed EMA rate ("ema") or the initial rate ("learnable", "gated*").
        k: lookback window (rimformer).
        noise: sigma of the Gaussian proposals around f's outputs (0: plain networks).
        noise_on: which updates are proposals: "latent" (z), "solution" (y) or "both".
        init_noise, init_on: sigma around the initial states of new rows, and which ones
            (drawn only under a drawing interpreter, like the updates).
        learned_scale: a :class:`~rimppl.models.proposals.LearnedScale` head (``noise_head``)
            multiplies sigma per row.

    Parameters: ``trm`` holds embeddings, f (= f_L for HRM), heads, y0 and z0; ``net_h`` is
    HRM's f_H; the reweighters live in ``machine``. ``puzzle_embedding_parameters`` are the
    ones a trainer gives to SignSGD.
    """

    def __init__(
        self,
        program: str = "trm",
        net: TRMConfig | None = None,
        *,
        cycles: int = 3,
        steps: int = 6,
        reweighter: str | None = None,
        alpha: float = 0.5,
        k: int = 4,
        noise: float = 0.0,
        noise_on: str = "both",
        init_noise: float = 0.0,
        init_on: str = "latent",
        learned_scale: bool = False,
    ):
        super().__init__()
        for key, place in (("noise_on", noise_on), ("init_on", init_on)):
            if place not in NOISE_PLACES:
                raise ValueError(f"{key} must be one of {NOISE_PLACES}, got {place!r}")
        if learned_scale and not noise > 0:
            raise ValueError("learned_scale multiplies the noise: it needs noise > 0")
        spec = PROGRAMS.build(program)  # unknown names fail with the list
        reweighter = reweighter or spec.reweighter
        if needs_history(reweighter) and not spec.history:
            with_history = [n for n in PROGRAMS.names() if PROGRAMS.build(n).history]
            raise ValueError(
                f"reweighter {reweighter!r} weighs against a history that program {program!r} "
                f"does not keep: use a program with one ({with_history})"
            )
        if cycles < 1 or steps < 1:
            raise ValueError(f"cycles and steps must be >= 1, got {cycles} and {steps}")
        net = net or TRMConfig()
        self.program_name, self.reweighter_name = program, reweighter
        self.cycles, self.steps, self.k = cycles, steps, k
        self.history = spec.history
        self.trm = TRM(net)
        # HRM (SimRIM-D) has separate Solver and Generator networks; the others share one f.
        self.net_h = ReasoningNet(net) if spec.generator == "separate" else None
        generate = self.net_h if self.net_h is not None else self.trm.net
        heads = net.heads if net.dim % net.heads == 0 else 1
        rw = make_reweighters(reweighter, net.dim, alpha=alpha, k=k, heads=heads)
        # Built last and without a random draw: the other weights start as without noise.
        self.noise_head = LearnedScale(net.dim) if learned_scale else None
        self.noise, self.noise_on = float(noise), noise_on
        self.init_noise, self.init_on = float(init_noise), init_on
        self.noise_factor = 1.0  # a trainer's annealing factor on every sigma
        solve = self.trm.net
        self.noisy: dict[str, NoisyUpdate] = {}
        if self.noise > 0:
            places = {"z": ("both", "latent"), "y": ("both", "solution")}
            nets = {"z": self.trm.net, "y": generate}
            self.noisy = {
                site: NoisyUpdate(nets[site], self.noise if noise_on in on else 0.0,
                                  scale=self.noise_head)
                for site, on in places.items()
            }  # fmt: skip
            solve, generate = self.noisy["z"], self.noisy["y"]
        self.machine = rim.Machine(
            spec.program,
            solve=solve,
            generate=generate,
            reweight=rw or None,
        )

    def set_noise_factor(self, factor: float) -> None:
        """Scale every training sigma (updates and initial states) by ``factor``: annealing."""
        self.noise_factor = float(factor)
        for site, update in self.noisy.items():
            on = ("both", "latent") if site == "z" else ("both", "solution")
            update.sigma = self.noise * self.noise_factor if self.noise_on in on else 0.0

    def _noisy_initial(self, y0: torch.Tensor, z0: torch.Tensor):
        """(y0, z0) with the initial-state noise drawn (training under a drawing Unroll)."""
        sigma = self.init_noise * self.noise_factor
        if self.init_on in ("both", "solution"):
            y0 = rim.Gaussian(y0, sigma).rsample()
        if self.init_on in ("both", "latent"):
            z0 = rim.Gaussian(z0, sigma).rsample()
        return y0, z0

    def compute(self, cycles: int | None = None, steps: int | None = None) -> tuple[int, int]:
        """(recursions T, latent updates n) of one supervision step: the given ones, None
        meaning this reasoner's own (the one place that default is resolved)."""
        return (self.cycles if cycles is None else cycles, self.steps if steps is None else steps)

    @property
    def config(self) -> TRMConfig:
        return self.trm.config

    def machine_reweighters(self) -> dict[str, nn.Module]:
        """The Reweighter bound to each reweight site ("z", "y"); absent sites: identity."""
        handlers = getattr(self.machine, "reweight_handlers", None)
        return dict(handlers.items()) if handlers is not None else {}

    def puzzle_embedding_parameters(self) -> list[nn.Parameter]:
        return [self.trm.puzzle_emb.weight]

    def network_parameters(self) -> list[nn.Parameter]:
        """Every trainable parameter but the puzzle embedding (AdamATan2's, and EMA's)."""
        skip = {id(p) for p in self.puzzle_embedding_parameters()}
        return [p for p in self.parameters() if id(p) not in skip]

    def initial_carry(self, batch_size: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(y0, z0), each (B, P + L, D): the state every new row starts from."""
        return self.trm.initial_state(batch_size)

    def forward(
        self,
        tokens: torch.Tensor,  # (B, L) puzzle tokens
        puzzle_ids: torch.Tensor,  # (B,)
        y: torch.Tensor,  # (B, P + L, D) carried solution state
        z: torch.Tensor,  # (B, P + L, D) carried latent state
        reset: torch.Tensor | None = None,  # (B,) bool: rows that start a new puzzle
        *,
        cycles: int | None = None,
        steps: int | None = None,
        interpreter: Any = None,
    ) -> ReasonerOutput:
        if reset is not None:
            y0, z0 = self.initial_carry(tokens.shape[0])
            if self.init_noise > 0 and getattr(interpreter, "draw", False):
                y0, z0 = self._noisy_initial(y0, z0)
            keep = ~reset.to(y.device)[:, None, None]  # (B, 1, 1)
            y, z = torch.where(keep, y, y0), torch.where(keep, z, z0)
        x = self.trm.embed(tokens, puzzle_ids)  # (B, P + L, D)
        cycles, steps = self.compute(cycles, steps)
        kwargs = dict(cycles=cycles, steps=steps)
        if self.history:
            kwargs["k"] = self.k
        if interpreter is None:
            y, z = self.machine(x, y, z, **kwargs)
        else:
            y, z = _point(self.machine.run(interpreter, x, y, z, **kwargs))
        q = self.trm.q_logits(y)  # (B, 2): (q_halt, q_continue)
        # The value head reads y detached: learning it never changes the reasoner's training.
        value = self.trm.value_logits(y.detach()) if self.trm.value_head is not None else None
        return ReasonerOutput(self.trm.logits(y), q[:, 0], y.detach(), z.detach(), q[:, 1], value)
