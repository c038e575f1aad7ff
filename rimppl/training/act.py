"""The ACT carry: which puzzle each batch row holds, its state, and when it halts.

Deep supervision trains on a batch whose rows live across optimizer steps: each optimizer step
is one supervision step for every row. A row keeps its puzzle and its carried (y, z) until it
halts; then it is refilled with a fresh puzzle from the data stream and its state is reset to
(y0, z0) (the Reasoner resets rows flagged ``reset``).

Halting, as in TRM (``halt_max_steps`` = N_sup, 16 by default):

- training: a row halts when q_halt > 0 (TRM) or q_halt > q_continue (HRM's Q-learning
  halting, when ``advance`` gets ``q_continue``), or when it has run N_sup steps; exploration: with
  probability ``exploration_prob`` (0.1) a row gets a random minimum of 2..N_sup steps
  before it may halt, so the halting head also sees (and learns the value of) longer runs.
  ``advance`` reads the minimum from the carry: ``refill`` draws one for each new row, and the
  trainer redraws it for every row at every step, as the reference does.
- evaluation: every row runs N_sup steps (``training=False``).

All randomness comes from a ``torch.Generator`` the caller passes, so a trainer that seeds it
from (seed, step) replays the same halting decisions after a resume.

>>> import torch
>>> act = ACT(max_steps=3, exploration_prob=0.0)
>>> carry = act.initial_carry(torch.zeros(2, 1, 4), torch.zeros(2, 1, 4), seq_len=5)
>>> carry.halted.tolist()                                   # every row starts empty
[True, True]
>>> gen = torch.Generator().manual_seed(0)
>>> carry, reset = act.refill(carry, lambda n: (torch.ones(n, 5, dtype=torch.long),) * 2, gen)
>>> reset.tolist(), carry.steps.tolist()
([True, True], [0, 0])
>>> carry = act.advance(carry, q_halt=torch.tensor([1.0, -1.0]))
>>> carry.halted.tolist(), carry.steps.tolist()             # row 0 halts on q_halt > 0
([True, False], [1, 1])
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import torch


@dataclass
class ACTCarry:
    """Per-row training state between supervision steps (B rows of this process)."""

    y: torch.Tensor  # (B, P + L, D) carried solution state
    z: torch.Tensor  # (B, P + L, D) carried latent state
    inputs: torch.Tensor  # (B, L) puzzle tokens
    labels: torch.Tensor  # (B, L) solution tokens
    puzzle_ids: torch.Tensor  # (B,)
    steps: torch.Tensor  # (B,) supervision steps run on the current puzzle
    min_steps: torch.Tensor  # (B,) exploration: may not halt before this many steps
    halted: torch.Tensor  # (B,) bool: halted after the last step (refill before the next)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor]) -> ACTCarry:
        return cls(**{f.name: state[f.name] for f in fields(cls)})

    def to(self, device: torch.device | str) -> ACTCarry:
        return ACTCarry(**{k: v.to(device) for k, v in self.state_dict().items()})


class ACT:
    """Adaptive computation time over supervision steps (see the module docstring)."""

    def __init__(self, max_steps: int = 16, exploration_prob: float = 0.1):
        if max_steps < 1:
            raise ValueError(f"max_steps (N_sup) must be >= 1, got {max_steps}")
        if not 0.0 <= exploration_prob <= 1.0:
            raise ValueError(f"exploration_prob must lie in [0, 1], got {exploration_prob}")
        self.max_steps, self.exploration_prob = max_steps, exploration_prob

    def initial_carry(self, y0: torch.Tensor, z0: torch.Tensor, seq_len: int) -> ACTCarry:
        """An empty batch: every row halted, so the first refill fills them all."""
        B, device = y0.shape[0], y0.device
        zeros = torch.zeros(B, dtype=torch.long, device=device)
        empty = torch.zeros(B, seq_len, dtype=torch.long, device=device)
        halted = torch.ones(B, dtype=torch.bool, device=device)
        return ACTCarry(y0, z0, empty, empty.clone(), zeros, zeros.clone(), zeros.clone(), halted)

    def sample_min_steps(self, n: int, generator: torch.Generator) -> torch.Tensor:
        """(n,) minimum steps: 0 (halt freely) or, with prob exploration_prob, 2..N_sup."""
        explore = torch.rand(n, generator=generator) < self.exploration_prob
        low, high = min(2, self.max_steps), self.max_steps + 1
        length = torch.randint(low, high, (n,), generator=generator)
        return torch.where(explore, length, 0)

    def refill(
        self,
        carry: ACTCarry,
        draw: Callable[[int], tuple[torch.Tensor, torch.Tensor]],
        generator: torch.Generator,
        halted: torch.Tensor | None = None,
        rows: slice | None = None,
    ) -> tuple[ACTCarry, torch.Tensor]:
        """Replace the halted rows by ``draw(n)`` = (inputs, labels[, puzzle_ids]) -> (carry,
        reset): inputs and labels (n, L), puzzle identifiers (n,) (0 when not given).

        ``reset`` (B,) marks the new rows; the caller's Reasoner resets their (y, z). Rows that
        did not halt keep their puzzle, step count and state.

        Distributed: pass the whole batch's ``halted`` flags and this rank's ``rows``; every
        rank then draws the replacements (puzzles and exploration) of the whole batch from the
        same stream and keeps its own, so a row's data never depends on the world size.
        """
        reset = carry.halted.clone()
        if halted is None:
            halted, rows = reset, slice(0, len(reset))
        n = int(halted.sum())
        if n == 0:
            return carry, reset
        device = carry.inputs.device
        pick = (halted.cumsum(0) - 1)[rows][reset.to(halted.device)]  # into the n replacements
        drawn = tuple(draw(n))
        new_inputs, new_labels = (t[pick].to(device) for t in drawn[:2])
        inputs, labels = carry.inputs.clone(), carry.labels.clone()
        inputs[reset], labels[reset] = new_inputs, new_labels
        puzzle_ids = carry.puzzle_ids.clone()
        puzzle_ids[reset] = drawn[2][pick].to(device) if len(drawn) > 2 else 0
        steps = torch.where(reset, 0, carry.steps)
        min_steps = carry.min_steps.clone()
        min_steps[reset] = self.sample_min_steps(n, generator)[pick].to(device)
        carry = replace(
            carry,
            inputs=inputs,
            labels=labels,
            puzzle_ids=puzzle_ids,
            steps=steps,
            min_steps=min_steps,
        )
        return carry, reset

    def advance(
        self,
        carry: ACTCarry,
        q_halt: torch.Tensor,
        training: bool = True,
        q_continue: torch.Tensor | None = None,
    ) -> ACTCarry:
        """Count the step just run and decide who halts; q_halt (B,) from that step.

        With ``q_continue`` (B,) a row wants to halt when q_halt > q_continue (HRM's
        Q-learning halting); without it when q_halt > 0 (TRM).
        """
        steps = carry.steps + 1
        halted = steps >= self.max_steps
        if training:
            bar = 0.0 if q_continue is None else q_continue.detach()
            wants = (q_halt.detach() > bar) & (steps >= carry.min_steps)
            halted = halted | wants
        return replace(carry, steps=steps, halted=halted)

    def q_continue_target(
        self, steps: torch.Tensor, next_q_halt: torch.Tensor, next_q_continue: torch.Tensor
    ) -> torch.Tensor:
        """HRM's Q-learning target for q_continue (B,), from one more (no-grad) supervision
        step on the carried state: the value of going on is the best of halting or continuing
        at the next step, or (as in the reference) of halting there when the step just run
        was the N_sup-th. ``steps`` (B,) counts the steps run before the current one.

        >>> act = ACT(max_steps=2)
        >>> act.q_continue_target(torch.tensor([0, 1]), torch.zeros(2), torch.full((2,), 2.0))
        tensor([0.8808, 0.5000])
        """
        last = steps + 1 >= self.max_steps  # the step just run was the N_sup-th
        best = torch.where(last, next_q_halt, torch.maximum(next_q_halt, next_q_continue))
        return torch.sigmoid(best.detach().float())
