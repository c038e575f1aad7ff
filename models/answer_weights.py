"""Weights on a reasoner's decoded answer, for the episode's "answer" reweight site.

After every supervision step the handler decodes the answer of the new solution state y
(argmax of the LM head) and scores it. Signals, chosen by name:

=============  ========================================================================
weight         log-weight of a particle after supervision step t
=============  ========================================================================
none           0 (K independent runs; selection happens after the run)
verifier       the task's verifier: -lambda * V_t, V_t = defects of the decoded answer
               (Sudoku: duplicate pairs + blanks + changed givens; Maze: path defects)
qhalt          the learned halting head: log sigmoid(q_halt_t) (verifier off: a
               learned-weight-only mode, so comparisons are not won by the verifier)
both           the sum of the two
value          the learned value head: log sigmoid(v_t), its probability that the
               trajectory's final answer will be exactly right (no verifier; needs a
               model trained with ``value=true``)
=============  ========================================================================

``form="increment"`` (default) weighs each step by the change of the potential, e.g.
-lambda (V_t - V_{t-1}): the increments telescope, so the final target is the proposal's
path measure times exp(-lambda V_T), with exp(-lambda V_t) as intermediate twists (Feynman-Kac
steering with potential differences). ``form="potential"`` weighs each step by the potential
itself (the product over steps favours trajectories that are good early as well).

``beta`` tempers the target over the episode: step t's target is exp(beta_t x potential_t),
so an increment is beta_t phi_t - beta_{t-1} phi_{t-1} (beta_0 = beta_1: the initial state is
every particle's) and a potential beta_t phi_t; beta_1 = 0 weighs the first step uniformly.

The handler also advances the episode's :class:`~rimppl.models.proposals.StepClock`.

>>> import torch
>>> class Toy:                       # a one-token task whose answer 2 is right
...     def verify(self, inputs, answers):
...         return (answers != 2).long().sum(-1)
>>> logits = lambda y: y                          # y is (N, L, V) logits already
>>> q = lambda y: torch.zeros(y.shape[0], 2)
>>> w = AnswerWeight(logits, q, Toy(), weight="verifier", lam=1.0)
>>> y_prev = torch.tensor([[[0., 5., 0.]], [[0., 5., 0.]]])  # both answer 1: V = 1
>>> y = torch.tensor([[[0., 0., 5.]], [[0., 5., 0.]]])       # now 2 (V = 0) and 1 (V = 1)
>>> w(y, y_prev, torch.zeros(2, 1, dtype=torch.long)).log_weight
tensor([1., 0.])
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F

import rimppl as rim

WEIGHTS = ("none", "verifier", "qhalt", "both", "value")
FORMS = ("increment", "potential")


class AnswerWeight:
    """Reweight handler ``(y, y_previous, tokens) -> Weighted(y, log_weight)``.

    Args:
        logits: y (N, P + L, D) -> token logits (N, L, V) (the reasoner's LM head).
        q_logits: y -> (N, 2) halting logits (q_halt first).
        task: anything with ``verify(inputs, answers) -> (N,) defects`` (for the verifier).
        weight: a name from ``WEIGHTS``.
        form: "increment" or "potential" (see the module docstring).
        lam: lambda, the verifier's inverse temperature.
        clock: advanced once per call (the episode's supervision step).
        beta: step t (1, 2, ...) -> the target's temperature beta_t (None: 1 throughout;
            needs ``clock``).
        value_logits: y -> (N,) the value head's logits (for ``weight="value"``).
    """

    def __init__(
        self,
        logits: Callable[[torch.Tensor], torch.Tensor],
        q_logits: Callable[[torch.Tensor], torch.Tensor],
        task=None,
        *,
        weight: str = "verifier",
        form: str = "increment",
        lam: float = 1.0,
        clock=None,
        beta: Callable[[int], float] | None = None,
        value_logits: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ):
        if weight not in WEIGHTS:
            raise ValueError(f"unknown answer weight {weight!r}; choose one of {WEIGHTS}")
        if form not in FORMS:
            raise ValueError(f"unknown weight form {form!r}; choose one of {FORMS}")
        if weight in ("verifier", "both") and (task is None or not getattr(task, "verify", None)):
            raise ValueError(f"weight {weight!r} needs a task with a verifier")
        if weight == "value" and value_logits is None:
            raise ValueError("weight 'value' needs the value head's logits (value_logits)")
        if not lam > 0:
            raise ValueError(f"the verifier's lambda must be > 0, got {lam}")
        self.logits, self.q_logits, self.task = logits, q_logits, task
        self.weight, self.form, self.lam, self.clock = weight, form, float(lam), clock
        if beta is not None and clock is None:
            raise ValueError("a tempered answer weight (beta) needs the episode's clock")
        self.beta = beta
        self.value_logits = value_logits

    def potential(self, y: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        """(N,) log-potential of the answer decoded from y (float32)."""
        out = torch.zeros(y.shape[0], device=y.device)
        if self.weight in ("verifier", "both"):
            answers = self.logits(y).argmax(-1)  # (N, L)
            out = out - self.lam * self.task.verify(tokens, answers).float()
        if self.weight in ("qhalt", "both"):
            out = out + F.logsigmoid(self.q_logits(y)[:, 0].float())
        if self.weight == "value":
            out = out + F.logsigmoid(self.value_logits(y).float())
        return out

    def __call__(self, y: torch.Tensor, y_previous: torch.Tensor, tokens: torch.Tensor):
        if self.clock is not None:
            self.clock.advance()
        if self.weight == "none":
            return y
        if self.beta is None:
            lw = self.potential(y, tokens)
            if self.form == "increment":
                lw = lw - self.potential(y_previous, tokens)
            return rim.Weighted(y, lw)
        t = self.clock.step
        now, before = self.beta(t), self.beta(max(t - 1, 1))
        lw = now * self.potential(y, tokens)
        if self.form == "increment":
            lw = lw - before * self.potential(y_previous, tokens)
        return rim.Weighted(y, lw)


__all__ = ["FORMS", "WEIGHTS", "AnswerWeight"]
