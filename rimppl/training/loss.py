"""The deep-supervision loss: stablemax cross-entropy on the tokens + 0.5 * halting BCE.

Stablemax (TRM/HRM) replaces exp in the softmax by s(x) = x + 1 for x >= 0, 1 / (1 - x) for
x < 0: it grows linearly, so confident logits do not blow up the loss late in training the
way softmax's exponent can. Computed in float64, as the reference does.

Per supervision step, on the rows of this process::

    lm   = sum over rows of (mean token loss over the row's non-ignored tokens)
    q    = sum over rows of BCE(q_halt, [whole row predicted exactly right])
         (+ sum over rows of BCE(q_continue, target) with HRM's Q-learning halting)
    loss = (lm + 0.5 * q) / global batch

>>> import torch
>>> logits = torch.zeros(2, 3, 4)                                   # uniform predictions
>>> labels = torch.tensor([[1, 2, 3], [0, 1, -100]])
>>> out = deep_supervision_loss(logits, labels, torch.zeros(2), global_batch_size=2)
>>> round(out.lm_loss.item(), 4) == round(2 * torch.log(torch.tensor(4.0)).item(), 4)
True
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

IGNORE_INDEX = -100


def stablemax_log_probs(logits: torch.Tensor) -> torch.Tensor:
    """log s(x) - log sum s(x) over the last axis, in float64.

    >>> stablemax_log_probs(torch.tensor([0.0, 1.0])).exp()           # s = (1, 2)
    tensor([0.3333, 0.6667], dtype=torch.float64)
    """
    x = logits.double()
    # where() evaluates both branches; clamp keeps the unused one finite so no nan leaks into
    # the gradient.
    s = torch.where(x >= 0, x + 1, 1 / (1 - x.clamp(max=0)))
    return s.log() - s.sum(-1, keepdim=True).log()


def stablemax_cross_entropy(
    logits: torch.Tensor, labels: torch.Tensor, ignore_index: int = IGNORE_INDEX
) -> torch.Tensor:
    """Per-token loss (B, L) float64; 0 at ignored tokens.

    >>> stablemax_cross_entropy(torch.tensor([[[0.0, 1.0]]]), torch.tensor([[1]]))
    tensor([[0.4055]], dtype=torch.float64)
    """
    valid = labels != ignore_index
    logp = stablemax_log_probs(logits)  # (B, L, V)
    picked = logp.gather(-1, torch.where(valid, labels, 0).unsqueeze(-1)).squeeze(-1)
    return torch.where(valid, -picked, 0.0)


class LossOutput(NamedTuple):
    loss: torch.Tensor  # scalar: (lm + 0.5 q) / global batch, what backward() sees
    lm_loss: torch.Tensor  # scalar: sum over rows of the mean token loss
    q_loss: torch.Tensor  # scalar: sum over rows of the halting BCE (halt + continue terms)
    correct: torch.Tensor  # (B,) bool: the whole row right (the halting target)
    token_correct: torch.Tensor  # (B,) number of right tokens per row
    tokens: torch.Tensor  # (B,) number of non-ignored tokens per row


def deep_supervision_loss(
    logits: torch.Tensor,  # (B, L, V)
    labels: torch.Tensor,  # (B, L), ignore_index where there is no target
    q_halt: torch.Tensor,  # (B,)
    global_batch_size: int,
    ignore_index: int = IGNORE_INDEX,
    q_continue: torch.Tensor | None = None,  # (B,) with q_continue_target: Q-learning
    q_continue_target: torch.Tensor | None = None,  # (B,) in [0, 1], ACT.q_continue_target
) -> LossOutput:
    """The loss of one supervision step (see the module docstring).

    >>> import torch
    >>> out = deep_supervision_loss(torch.zeros(1, 2, 3), torch.zeros(1, 2, dtype=torch.long),
    ...     torch.zeros(1), 1, q_continue=torch.zeros(1), q_continue_target=torch.ones(1))
    >>> round(out.q_loss.item(), 4)                           # 2 * BCE(0, .) = 2 log 2
    1.3863
    """
    if (q_continue is None) != (q_continue_target is None):
        raise ValueError("Q-learning halting needs both q_continue and q_continue_target")
    valid = labels != ignore_index  # (B, L)
    counts = valid.sum(-1)  # (B,)
    token_loss = stablemax_cross_entropy(logits, labels, ignore_index)  # (B, L) float64
    # A row with no target contributes nothing (clamp only avoids 0/0).
    lm = (token_loss.sum(-1) / counts.clamp(min=1)).sum()
    with torch.no_grad():
        right = (logits.argmax(-1) == labels) & valid  # (B, L)
        correct = (right.sum(-1) == counts) & (counts > 0)  # (B,)
    q = F.binary_cross_entropy_with_logits(
        q_halt.float(), correct.to(q_halt.dtype).float(), reduction="sum"
    )
    if q_continue is not None:
        q = q + F.binary_cross_entropy_with_logits(
            q_continue.float(), q_continue_target.detach().float(), reduction="sum"
        )
    loss = ((lm + 0.5 * q.double()) / global_batch_size).float()
    return LossOutput(loss, lm.detach(), q.detach(), correct, right.sum(-1), counts)
