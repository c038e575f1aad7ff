"""An exponential moving average of the trainable weights, for evaluation and checkpoints.

``ema <- rate * ema + (1 - rate) * weight`` after every optimizer step (rate 0.999 in TRM).

With ``warmup`` the rate at step t is ``min(rate, 1 - (1 + t) ** (-2/3))`` (ema-pytorch's
``inv_gamma=1, power=2/3``): early on the copy follows the weights closely, so a short run's
EMA is not dominated by the random initial weights (with a constant 0.995 the copy still
holds 22% of the initial weights after 300 steps and scores 0% where the raw weights score
55%). The reference TRM uses a constant rate: the paper presets turn warm-up off.
The puzzle embedding is not averaged: it is trained by sign descent and the copy takes its
current value (as the reference's EMA covers only the network). Buffers (y0, z0) are copied.
The TRM paper's ablation: without EMA, Sudoku-Extreme drops from 87.4% to 79.9%.

>>> import torch
>>> from torch import nn
>>> net = nn.Linear(1, 1, bias=False)
>>> _ = nn.init.constant_(net.weight, 0.0)
>>> ema = EMA(net, rate=0.5)
>>> _ = nn.init.constant_(net.weight, 1.0)
>>> ema.update(net)
>>> ema.module.weight.item()                                 # 0.5 * 0 + 0.5 * 1
0.5
"""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA:
    """An EMA copy (``.module``, no gradients) of ``model``'s weights.

    ``skip``: parameters copied as they are instead of averaged (the puzzle embedding).
    """

    def __init__(self, model: nn.Module, rate: float = 0.999, skip=(), warmup: bool = False):
        if not 0.0 <= rate < 1.0:
            raise ValueError(f"EMA rate must lie in [0, 1), got {rate}")
        self.rate, self.warmup = rate, warmup
        self.updates = 0  # optimizer steps averaged so far
        self.module = copy.deepcopy(model).eval().requires_grad_(False)
        names = {id(p): n for n, p in model.named_parameters()}
        self.skip = {names[id(p)] for p in skip}

    def rate_at(self, step: int) -> float:
        """The rate used at optimizer step ``step`` (1-based).

        >>> ema = EMA(nn.Linear(1, 1), rate=0.995, warmup=True)
        >>> round(ema.rate_at(1), 3), round(ema.rate_at(300), 3), ema.rate_at(10**6)
        (0.37, 0.978, 0.995)
        """
        if not self.warmup:
            return self.rate
        return min(self.rate, 1.0 - (1.0 + step) ** (-2.0 / 3.0))

    @torch.no_grad()
    def update(self, model: nn.Module, step: int | None = None) -> None:
        """Average ``model`` in; ``step`` (1-based) sets the warm-up rate (default: count)."""
        self.updates = self.updates + 1 if step is None else step
        rate = self.rate_at(self.updates)
        params = dict(model.named_parameters())
        for name, shadow in self.module.named_parameters():
            p = params[name].detach()
            if name in self.skip:
                shadow.copy_(p)
            else:
                shadow.lerp_(p, 1.0 - rate)
        mine = dict(self.module.named_buffers())
        for name, b in model.named_buffers():
            mine[name].copy_(b)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.module.state_dict()

    def load_state_dict(self, state: dict[str, torch.Tensor], step: int = 0) -> None:
        self.module.load_state_dict(state)
        self.updates = step
