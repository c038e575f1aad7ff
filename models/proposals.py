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
from torch import nn

import rimppl as rim

from .layers import fp32_block

NOISE_PLACES = ("both", "latent", "solution")  # where Gaussian noise goes: z and y, z, or y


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
        scale: a learned per-row scale (:class:`LearnedScale`): the standard deviation is
            then ``sigma_now() * scale(out)``, out the network's output (None: sigma alone).

    ``sigma`` is an attribute: a trainer that anneals the noise over training steps sets it.
    """

    def __init__(
        self,
        net: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        sigma: float,
        decay: float = 1.0,
        clock: StepClock | None = None,
        scale: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ):
        if not sigma >= 0:
            raise ValueError(f"noise scale sigma must be >= 0, got {sigma}")
        if not 0 < decay <= 1:
            raise ValueError(f"noise decay must lie in (0, 1], got {decay}")
        self.net, self.sigma, self.decay = net, float(sigma), float(decay)
        self.clock = clock or StepClock()
        self.scale = scale

    def sigma_now(self) -> float:
        return self.sigma * self.decay**self.clock.step

    def __call__(self, h: torch.Tensor, injection: torch.Tensor):
        out = self.net(h, injection)  # (N, P + L, D)
        sigma = self.sigma_now()
        if not sigma > 0:
            return out
        if self.scale is not None:
            return rim.Gaussian(out, sigma * self.scale(out))  # (N, 1, 1) per-row scale
        return rim.Gaussian(out, sigma)


class LearnedScale(nn.Module):
    """A per-row multiplier on a proposal's sigma, read off the update's output at position 0
    (where the halting head reads y): ``exp(bound * tanh(w . out[:, 0] / bound + b))``,
    shape (N, 1, 1). It starts at exactly 1 (w = 0, b = 0: the configured sigma, and no
    random draw at construction, so the other weights' initialisation is unchanged) and is
    bounded to [exp(-bound), exp(bound)].

    What it learns, and what does not stop it from shrinking: it is trained only by the task
    loss through the reparameterised draw ``out + sigma * scale * eps``. Noise that hurts the
    next answers raises the loss, so the gradient pushes the scale down wherever noise hurts
    and leaves it where the loss does not care (no entropy bonus or prior holds it up); the
    bound is the only floor (sigma x exp(-bound)). It learns *where* noise is cheap, per row;
    measure it (``rimppl train`` logs ``noise_scale``, the mean multiplier of the last step)
    rather than assume it stays up.

    >>> head = LearnedScale(dim=4)
    >>> head(torch.randn(3, 5, 4)).flatten().tolist()
    [1.0, 1.0, 1.0]
    """

    def __init__(self, dim: int, bound: float = 3.0):
        super().__init__()
        self.bound = float(bound)
        self.weight = nn.Parameter(torch.zeros(dim))
        self.bias = nn.Parameter(torch.zeros(()))
        self.last: torch.Tensor | None = None  # the mean multiplier of the last call

    def forward(self, out: torch.Tensor) -> torch.Tensor:  # (N, P + L, D) -> (N, 1, 1)
        with fp32_block(out):  # under autocast too: sigma's factor, and its gradient
            raw = out[:, 0].float() @ self.weight + self.bias  # (N,)
            factor = torch.exp(self.bound * torch.tanh(raw / self.bound))
        self.last = factor.detach().mean()
        return factor.to(out.dtype)[:, None, None]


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
    batched call per move, counted as network calls), the copies take the result. ``scale``:
    a learned per-row scale (:class:`LearnedScale`), as on the updates.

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
        scale: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ):
        self.update = NoisyUpdate(net, sigma, decay, clock, scale)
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


__all__ = ["NOISE_PLACES", "CopyMove", "LearnedScale", "NoisyInit", "NoisyUpdate", "StepClock"]
