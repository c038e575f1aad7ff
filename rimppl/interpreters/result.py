"""The result protocol: what a weighing interpreter's result answers (SMC's and Gibbs's do), so
that code downstream asks any of them the same four things.

>>> import torch
>>> w = torch.tensor([[0.25, 0.75]])                 # (B, K) normalised weights
>>> weighted_mean(w, torch.tensor([[0, 1]]), (1,))   # integer values average as floats
tensor([0.7500])
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import torch


@runtime_checkable
class WeightedResult(Protocol):
    """What an SMC or Gibbs result answers, per problem of the batch (B problems).

    - ``estimate(fn=None)``: (B, ...) the self-normalised estimate of ``fn(values)``:
      SMC weighs its particles, Gibbs its kept (sweep, chain) states. ``fn`` maps what the
      interpreter keeps (SMC: the program's return value, (B, K, ...) tensors; Gibbs: the
      dict of kept generate values, (S, B, C, ...) tensors) to one tensor of that layout.
      NaN for a failed problem, never a silent finite number.
    - ``log_weights``: the log-weights behind the estimate (SMC (B, K), Gibbs (S, B, C)).
    - ``ess``: effective sample sizes, last dim B (SMC: (S, B) after each weighted step;
      Gibbs: (B,) of all kept states); 0 for a failed problem.
    - ``failed``: (B,) bool, problems whose weights died (all -inf) or turned NaN/+inf.
    """

    log_weights: torch.Tensor
    failed: torch.Tensor

    @property
    def ess(self) -> torch.Tensor: ...

    def estimate(self, fn: Any = None) -> torch.Tensor: ...


def weighted_mean(weights: torch.Tensor, values: torch.Tensor, dims: tuple[int, ...]):
    """sum over ``dims`` of weights * values, weights (..) broadcast over the values' event
    dims; integer values are averaged in the weights' dtype. A row of weight 0 counts nothing
    whatever its value (an impossible row's NaN or inf would make 0 * value NaN); a NaN
    weight (a failed problem) stays NaN.

    >>> weighted_mean(torch.tensor([[1.0, 0.0]]), torch.tensor([[2.0, float("nan")]]), (1,))
    tensor([2.])
    """
    if not values.is_floating_point() and not values.is_complex():
        values = values.to(weights.dtype)
    w = weights.reshape(weights.shape + (1,) * (values.dim() - weights.dim())).to(values.dtype)
    return torch.where(w == 0, 0.0, w * values).sum(dims)
