"""The value a reweight handler may return when it also scores the candidate."""

from __future__ import annotations

from typing import Any, NamedTuple

import torch


class Weighted(NamedTuple):
    """A reweighted value and its log-weight increment (one entry per batch row).

    >>> import torch, rimppl as rim
    >>> w = rim.Weighted(torch.zeros(3, 2), torch.tensor([0.0, -1.0, -2.0]))
    >>> w.log_weight.shape
    torch.Size([3])
    """

    value: Any
    log_weight: torch.Tensor
