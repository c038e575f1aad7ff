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
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from torch import nn

import rimppl as rim
from rimppl.models.reweighters import make_reweighters, needs_history
from rimppl.models.trm import TRM, ReasoningNet, TRMConfig
from rimppl.programs import PROGRAMS


class ReasonerOutput(NamedTuple):
    logits: torch.Tensor  # (B, L, V), from y at the token positions
    q_halt: torch.Tensor  # (B,) fp32 halting logit: halt when > 0 (or > q_continue)
    y: torch.Tensor  # (B, P + L, D) new solution state, detached
    z: torch.Tensor  # (B, P + L, D) new latent state, detached
    q_continue: torch.Tensor  # (B,) fp32 continue logit (HRM's Q-learning halting)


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
    ):
        super().__init__()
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
        self.machine = rim.Machine(
            spec.program,
            solve=self.trm.net,
            generate=generate,
            reweight=rw or None,
        )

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
        return ReasonerOutput(self.trm.logits(y), q[:, 0], y.detach(), z.detach(), q[:, 1])
