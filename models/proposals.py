"""Stochastic proposals around a trained, deterministic reasoner.

A trained TRM is deterministic: one answer per input. To run it under SMC (or as K
independent noisy runs) its updates become proposals: :class:`NoisyUpdate` wraps the network
f so a latent (or solution) update returns ``rim.Gaussian(f(h, injection), sigma)``, and
:class:`NoisyInit` does the same for the initial state. The same trained weights are used;
nothing is retrained. With ``sigma = 0`` both return plain tensors, so Unroll computes exactly
what the wrapped network computes.

The noise level may be annealed over supervision steps: ``sigma_s = sigma * decay ** s`` for
supervision step s = 0, 1, ...; the step comes from a shared :class:`StepClock`, which the
initial-state handler resets and the per-step weight handler advances (so no handler needs
to know the program's loop).

>>> import torch, rimppl as rim
>>> net = lambda h, injection: h + injection
>>> clock = StepClock()
>>> update = NoisyUpdate(net, sigma=0.5, decay=0.5, clock=clock)
>>> h = torch.zeros(2, 3)
>>> type(update(h, h)).__name__, update.sigma_now()
('Gaussian', 0.5)
>>> clock.advance(); update.sigma_now()
0.25
>>> torch.equal(NoisyUpdate(net, sigma=0.0)(h, h + 1), h + 1)    # sigma 0: the plain network
True
"""

from __future__ import annotations

from collections.abc import Callable

import torch

import rimppl as rim


class StepClock:
    """The current supervision step of an episode (shared by the handlers of one machine)."""

    def __init__(self) -> None:
        self.step = 0

    def reset(self) -> None:
        self.step = 0

    def advance(self) -> None:
        self.step += 1


class NoisyUpdate:
    """``f(h, injection)`` as a Gaussian proposal with standard deviation ``sigma``.

    Args:
        net: the trained update network (a ``ReasoningNet``: ``net(h, injection)``).
        sigma: noise scale (0: deterministic).
        decay: per-supervision-step factor on sigma (1: constant).
        clock: the episode's :class:`StepClock` (needed only when ``decay != 1``).
    """

    def __init__(
        self,
        net: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        sigma: float,
        decay: float = 1.0,
        clock: StepClock | None = None,
    ):
        if not sigma >= 0:
            raise ValueError(f"noise scale sigma must be >= 0, got {sigma}")
        if not 0 < decay <= 1:
            raise ValueError(f"noise decay must lie in (0, 1], got {decay}")
        self.net, self.sigma, self.decay = net, float(sigma), float(decay)
        self.clock = clock or StepClock()

    def sigma_now(self) -> float:
        return self.sigma * self.decay**self.clock.step

    def __call__(self, h: torch.Tensor, injection: torch.Tensor):
        out = self.net(h, injection)  # (N, P + L, D)
        sigma = self.sigma_now()
        return rim.Gaussian(out, sigma) if sigma > 0 else out


class NoisyInit:
    """The initial state as a Gaussian around its fixed value (y0 or z0); resets the clock.

    >>> init = NoisyInit(sigma=0.0)
    >>> torch.equal(init(torch.ones(2)), torch.ones(2))
    True
    """

    def __init__(self, sigma: float, clock: StepClock | None = None):
        if not sigma >= 0:
            raise ValueError(f"initial-state noise must be >= 0, got {sigma}")
        self.sigma = float(sigma)
        self.clock = clock or StepClock()

    def __call__(self, state: torch.Tensor):
        self.clock.reset()
        return rim.Gaussian(state, self.sigma) if self.sigma > 0 else state


class CopyMove:
    """Resample-move: ``moves`` noisy latent updates ``f(z, injection) + sigma eps`` on the
    particle rows that are copies of an earlier row of their problem (what a resampling
    made), so copies part again; every other row keeps its z. All rows are computed (one
    batched call per move, counted as network calls), the copies take the result.

    >>> net = lambda h, injection: h
    >>> move = CopyMove(net, sigma=1.0, moves=1, particles=3)
    >>> z = torch.tensor([[1.0], [1.0], [2.0]])            # row 1 copies row 0
    >>> out = move(z, torch.zeros(3, 1))
    >>> bool(out[0] == 1.0), bool(out[1] != 1.0), bool(out[2] == 2.0)
    (True, True, True)
    """

    def __init__(
        self,
        net,
        sigma: float,
        moves: int,
        particles: int,
        decay: float = 1.0,
        clock: StepClock | None = None,
    ):
        self.update = NoisyUpdate(net, sigma, decay, clock)
        self.moves, self.particles = int(moves), int(particles)

    def copies(self, z: torch.Tensor) -> torch.Tensor:
        """(N,) bool: rows equal to an earlier row of their problem (K rows each)."""
        k = self.particles
        flat = z.reshape(-1, k, z[0].numel())  # (b, K, M)
        same = (flat[:, :, None, :] == flat[:, None, :, :]).all(-1)  # (b, K, K)
        earlier = torch.ones(k, k, dtype=torch.bool, device=z.device).tril(-1)
        return (same & earlier).any(-1).reshape(-1)

    def __call__(self, z: torch.Tensor, injection: torch.Tensor):
        moving = self.copies(z).view(-1, *([1] * (z.dim() - 1)))
        for _ in range(self.moves):
            out = self.update(z, injection)
            out = out.sample() if isinstance(out, rim.Gaussian) else out
            z = torch.where(moving, out, z)
        return z


__all__ = ["CopyMove", "NoisyInit", "NoisyUpdate", "StepClock"]
