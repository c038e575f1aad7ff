"""RIMA: SimRIM-S with an exponential-moving-average Reweighter.

The paper defines RIMA as TRM's Solver and Generator (one shared network) with the Reweighter
R_L(z~, z) = alpha z~ + (1 - alpha) z (and R_H alike), alpha fixed, learned, or gated on the
candidate. The control flow is SimRIM-S's, so the program *is* ``simrim_s``; RIMA is made by
binding EMA handlers (``rimppl.models.reweighters``) to its "z" and/or "y" reweight sites.

>>> import torch, rimppl as rim
>>> from rimppl.models.reweighters import GatedEMA
>>> f = lambda h, injection: torch.tanh(h + injection)
>>> m = rim.Machine(rima, solve=f, generate=f, reweight={"z": GatedEMA(8), "y": GatedEMA(8)})
>>> x, y, z = torch.randn(3, 2, 5, 8).unbind(0)
>>> m(x, y, z, cycles=2, steps=3)[0].shape
torch.Size([2, 5, 8])
"""

from __future__ import annotations

from .simrim import simrim_s as rima

__all__ = ["rima"]
