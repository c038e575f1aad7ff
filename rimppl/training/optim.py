"""Optimizers of the recursive reasoners, in plain PyTorch: AdamATan2 and SignSGD.

TRM and HRM train their networks with AdamATan2 and their puzzle embeddings with SignSGD,
both with decoupled weight decay. The public AdamATan2 package is a CUDA-only extension;
this one runs wherever torch does and follows its update rule exactly (no 1.27 update scale,
and weight decay ``1 - lr * wd``, not ``1 - lr / init_lr * wd`` as in one popular port).

>>> import torch
>>> from rimppl.training.optim import AdamATan2, SignSGD
>>> net, emb = torch.nn.Linear(4, 2), torch.nn.Parameter(torch.zeros(3, 4))
>>> opts = [AdamATan2(net.parameters(), lr=1e-4, weight_decay=1.0),
...         SignSGD([emb], lr=1e-4, weight_decay=1.0)]
>>> (net(torch.randn(8, 4) + emb[0]) ** 2).sum().backward()
>>> for opt in opts:
...     opt.step()
...     opt.zero_grad()
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import torch
from torch.optim import Optimizer


def _check(lr: float | torch.Tensor, weight_decay: float) -> None:
    if float(lr) < 0:
        raise ValueError(f"learning rate must be >= 0, got {float(lr)}")
    if weight_decay < 0:
        raise ValueError(f"weight_decay must be >= 0, got {weight_decay}")


def _closure_loss(closure: Callable[[], float] | None) -> float | None:
    """Re-evaluate the model through ``closure`` (with grad on), as torch optimizers do."""
    if closure is None:
        return None
    with torch.enable_grad():
        return closure()


class AdamATan2(Optimizer):
    """Adam with ``atan2`` in place of the eps-guarded division (Everett et al., 2024).

    For a parameter p with gradient g, at its step t = 1, 2, ...::

        p     <- p * (1 - lr * weight_decay)         # decoupled decay, before the update
        m     <- beta1 * m + (1 - beta1) * g
        v     <- beta2 * v + (1 - beta2) * g**2
        m_hat  = m / (1 - beta1**t)
        v_hat  = v / (1 - beta2**t)
        p     <- p - lr * atan2(m_hat, sqrt(v_hat))

    There is no eps: atan2 is bounded (|update| <= lr * pi/2), invariant to the scale of the
    gradient, and 0 where m and v are both 0. The arithmetic matches the CUDA package's
    reference: ``m_hat = m * (1 / (1 - beta1**t))`` and ``sqrt(v_hat) = sqrt(v) /
    sqrt(1 - beta2**t)``. ``lr`` may be a float or a 0-d tensor (read each step, so a
    scheduler may write it in place). Sparse gradients are refused: give an embedding with
    sparse gradients to :class:`SignSGD`.

    >>> p = torch.nn.Parameter(torch.tensor([1.0, -1.0]))
    >>> opt = AdamATan2([p], lr=0.1)
    >>> p.grad = torch.tensor([2.0, -3.0])
    >>> opt.step()                     # first step: atan2(g, |g|) = pi/4 * sign(g)
    >>> p.data
    tensor([ 0.9215, -0.9215])
    """

    def __init__(
        self,
        params: Iterable,
        lr: float | torch.Tensor = 1e-4,
        betas: tuple[float, float] = (0.9, 0.95),
        weight_decay: float = 0.0,
    ):
        _check(lr, weight_decay)
        if not all(0.0 <= b < 1.0 for b in betas):
            raise ValueError(f"betas must lie in [0, 1), got {betas}")
        super().__init__(params, dict(lr=lr, betas=tuple(betas), weight_decay=weight_decay))

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> float | None:
        loss = _closure_loss(closure)
        for group in self.param_groups:
            lr, wd = float(group["lr"]), group["weight_decay"]
            beta1, beta2 = group["betas"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                if p.grad.is_sparse:
                    raise RuntimeError("AdamATan2 has no sparse update: optimise with SignSGD")
                self._update(p, p.grad, self.state[p], lr, wd, beta1, beta2)
        return loss

    @staticmethod
    def _update(p, g, state, lr, wd, beta1, beta2) -> None:
        if not state:
            state["step"] = torch.tensor(0.0)
            state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        state["step"] += 1
        t = state["step"].item()
        m, v = state["exp_avg"], state["exp_avg_sq"]
        p.mul_(1 - lr * wd)
        m.lerp_(g, 1 - beta1)
        v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
        m_hat = m * (1 / (1 - beta1**t))
        sqrt_v_hat = v.sqrt() / math.sqrt(1 - beta2**t)
        p.add_(torch.atan2(m_hat, sqrt_v_hat), alpha=-lr)


class SignSGD(Optimizer):
    """Sign descent with decoupled weight decay: ``p <- p * (1 - lr * wd) - lr * sign(g)``.

    A sparse gradient (an embedding built with ``sparse=True``) updates only the rows it
    holds, its duplicate rows summed first: rows that no sample in the batch used keep their
    value, weight decay included (the reference's update of the puzzle embeddings).

    >>> p = torch.nn.Parameter(torch.tensor([1.0, 1.0]))
    >>> opt = SignSGD([p], lr=0.1, weight_decay=1.0)
    >>> p.grad = torch.tensor([3.0, -0.5])
    >>> opt.step()                     # 1 * (1 - 0.1) -/+ 0.1
    >>> p.data
    tensor([0.8000, 1.0000])
    """

    def __init__(
        self, params: Iterable, lr: float | torch.Tensor = 1e-4, weight_decay: float = 0.0
    ):
        _check(lr, weight_decay)
        super().__init__(params, dict(lr=lr, weight_decay=weight_decay))

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> float | None:
        loss = _closure_loss(closure)
        for group in self.param_groups:
            lr, wd = float(group["lr"]), group["weight_decay"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                if p.grad.is_sparse:
                    g = p.grad.coalesce()
                    rows = g.indices()[0]
                    updated = p[rows].mul_(1 - lr * wd).add_(g.values().sign(), alpha=-lr)
                    p.index_copy_(0, rows, updated)
                else:
                    p.mul_(1 - lr * wd).add_(p.grad.sign(), alpha=-lr)
        return loss
