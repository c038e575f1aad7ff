"""A whole deep-supervision episode as one program: the time axis of SMC over a reasoner.

Training runs one supervision step per call and carries (y, z) between calls; evaluation runs
``sup_steps`` of them from (y0, z0). Written as one program, the episode is what a particle
interpreter can weigh and resample *between* supervision steps: after each step the
"answer" reweight site scores the new solution state against the previous one (with the
puzzle tokens as context), and SMC re-indexes y, z and everything else that passed a site.

Sites, beyond those of the inner reasoner program (``inner``: TRM, HRM, RIMA, RIMformer):

- ``solve("y0", y)``, ``solve("z0", z)``: the initial states (identity handlers for the
  deterministic reasoner; a Gaussian around them for noisy initial states);
- ``reweight("answer", y, y_previous, tokens)``: once per supervision step, after the inner
  program (or, with ``per_recursion=True``, after each of its ``cycles`` recursions: the inner
  program then runs one recursion at a time, the same computation for TRM, RIMA and HRM; a
  program with a history restarts it per call, so it is refused); its handler decodes the
  answer and returns a log-weight (a verifier's potential, the halting head's confidence,
  ...), or the identity;
- ``solve("move", z, y + x)`` (only with ``move=True``): after each "answer" site, a move of
  the latent (resample-move: its handler updates the copies a resampling made).

>>> import torch, rimppl as rim
>>> from rimppl.programs import simrim_s
>>> f = lambda h, injection: torch.tanh(h + injection)
>>> keep = lambda v: v
>>> m = rim.Machine(deep_supervision, solve={"z": f, "y0": keep, "z0": keep}, generate=f)
>>> x, y, z = torch.randn(3, 2, 5, 8).unbind(0)                   # (B, L, D) each
>>> tokens = torch.zeros(2, 5, dtype=torch.long)
>>> y1, z1 = m(x, y, z, tokens, inner=simrim_s, sup_steps=3, cycles=2, steps=2)
>>> y1.shape
torch.Size([2, 5, 8])
"""

from __future__ import annotations

import rimppl as rim


@rim.program
def deep_supervision(
    x, y, z, tokens, *, inner, sup_steps, per_recursion=False, move=False, **inner_kwargs
):
    """``sup_steps`` supervision steps of ``inner(x, y, z, **inner_kwargs) -> (y, z)`` from
    the initial states, each followed by the "answer" reweight site (and, with ``move``,
    the "move" site); returns the last (y, z).

    The first "answer" site weighs the first answer against the *given* y, not the drawn
    y0: the given one is every particle's, so a weight's increments telescope to the last
    potential minus one constant per problem, also when y0 is drawn with noise (against
    the drawn y0 a particle would gain what its own start lost: exp(phi_T - phi(y0_k)))."""
    previous = y
    y = rim.solve("y0", y)
    z = rim.solve("z0", z)
    if per_recursion:
        if "k" in inner_kwargs:
            raise ValueError("per_recursion would restart the history of a lookback program")
        cycles = inner_kwargs.pop("cycles")
        for _ in range(sup_steps * cycles):
            y, z = inner(x, y, z, cycles=1, **inner_kwargs)
            y = previous = rim.reweight("answer", y, previous, tokens)
            if move:
                z = rim.solve("move", z, y + x)
        return y, z
    for _ in range(sup_steps):
        y, z = inner(x, y, z, **inner_kwargs)
        y = previous = rim.reweight("answer", y, previous, tokens)
        if move:
            z = rim.solve("move", z, y + x)
    return y, z


__all__ = ["deep_supervision"]
