"""RIMformer: SimRIM-S with the k-lookback transformer Reweighter.

z^(n+1) = R(z~^(n), z^(n), ..., z^(n-k+1)): the Reweighter sees the candidate, the previous
value and older values. The program keeps that history itself and passes it to every reweight
site as context (newest first), so the history is ordinary program state: interpreters see it
(SMC resamples it with everything else) and the handler stays stateless.

The history restarts with each supervision step (the carried y, z start it); gradients flow
through the last recursion only, as in TRM.

>>> import torch, rimppl as rim
>>> from rimppl.models.reweighters import LookbackTransformerReweighter as Lookback
>>> f = lambda h, injection: torch.tanh(h + injection)
>>> m = rim.Machine(rimformer, solve=f, generate=f,
...                 reweight={"z": Lookback(k=3, dim=8, heads=2), "y": Lookback(3, 8, 2)})
>>> x, y, z = torch.randn(3, 2, 5, 8).unbind(0)
>>> m(x, y, z, cycles=2, steps=3, k=3)[0].shape
torch.Size([2, 5, 8])
"""

from __future__ import annotations

import torch

import rimppl as rim


def _update(name, candidate, history, k):
    """Reweigh ``candidate`` against the newest value and up to k - 1 older ones."""
    value = rim.reweight(name, candidate, history[-1], *reversed(history[-k:-1]))
    history.append(value)
    del history[:-k]  # keep the k newest: memory stays flat however long the recursion
    return value


@rim.program
def rimformer(x, y, z, *, cycles=3, steps=6, k=4):
    """N = ``cycles`` recursions of ``steps`` latent updates and one solution update, each
    reweighed by a k-lookback Reweighter over its own history."""
    ys, zs = [y], [z]

    def recursion():
        nonlocal y, z
        for _ in range(steps):
            z = _update("z", rim.solve("z", z, y + x), zs, k)
        y = _update("y", rim.generate("y", y, z), ys, k)

    with torch.no_grad():
        for _ in range(cycles - 1):
            recursion()
    recursion()
    return y, z
