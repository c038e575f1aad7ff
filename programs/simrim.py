"""SimRIM: the RIMs with an identity Reweighter. SimRIM-S is TRM (one shared network f),
SimRIM-D is HRM (separate f_L for the Solver and f_H for the Generator).

One recursion is T = ``steps`` Solver updates of the state z followed by one Generator update
of the solution y; a supervision step runs N = ``cycles`` recursions. The programs differ from
each other only where the paper says the models differ:

- which networks the Machine binds to "z" and "y" (one f, or f_L and f_H): not the program's
  business at all;
- the gradient policy, written into the program: TRM backpropagates through the whole last
  recursion (steps + 1 network calls), HRM uses the 1-step gradient (the last f_L and the last
  f_H call only).

The Reweighter sites are there in both, so RIMA (an EMA Reweighter) is SimRIM-S with other
reweight handlers bound: see :mod:`rimppl.programs.rima`.

>>> import torch, rimppl as rim
>>> f = lambda h, injection: torch.tanh(h + injection)
>>> trm = rim.Machine(simrim_s, solve=f, generate=f)
>>> x, y, z = torch.randn(3, 2, 5, 8).unbind(0)                       # (B, L, D) each
>>> y, z = trm(x, y, z, cycles=3, steps=6)
>>> y.shape, z.shape
(torch.Size([2, 5, 8]), torch.Size([2, 5, 8]))
"""

from __future__ import annotations

import torch

import rimppl as rim


@rim.program
def latent_update(x, y, z):
    """The Solver proposes a state update from z and the injection y + x; R weighs it."""
    return rim.reweight("z", rim.solve("z", z, y + x), z)


@rim.program
def solution_update(y, z):
    """The Generator proposes a solution update from y and the state z; R weighs it."""
    return rim.reweight("y", rim.generate("y", y, z), y)


@rim.program
def recursion(x, y, z, *, steps):
    """One recursion: ``steps`` latent updates, then one solution update."""
    for _ in range(steps):
        z = latent_update(x, y, z)
    return solution_update(y, z), z


@rim.program
def simrim_s(x, y, z, *, cycles=3, steps=6):
    """TRM: N = ``cycles`` recursions; gradients through the last recursion only.

    Returns the new (y, z), to be carried (detached) to the next supervision step.
    """
    with torch.no_grad():
        for _ in range(cycles - 1):
            y, z = recursion(x, y, z, steps=steps)
    return recursion(x, y, z, steps=steps)


@rim.program
def simrim_d(x, y, z, *, cycles=2, steps=2):
    """HRM: the same recursions, with the 1-step gradient (the last f_L and f_H calls)."""
    with torch.no_grad():
        for cycle in range(cycles):
            last = cycle == cycles - 1
            for _ in range(steps - 1 if last else steps):
                z = latent_update(x, y, z)
            if not last:
                y = solution_update(y, z)
    z = latent_update(x, y, z)
    return solution_update(y, z), z
