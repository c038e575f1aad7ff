"""A linear-Gaussian state-space model as a RIM program, and its exact Kalman filter: the
oracle that SMC's log-evidence and filtering mean are checked against (``rimppl demo``,
benchmarks/smc_ssm.py).

x_0 ~ N(x0, 1), x_t = A x_{t-1} + N(0, Q), y_t | x_t ~ N(x_t, R).

>>> import torch
>>> log_z, mean = kalman(torch.tensor([0.5, -0.2, 1.0]))
>>> round(log_z, 4), round(mean, 4)
(-4.1873, 0.4881)
"""

from __future__ import annotations

import math

import torch

import rimppl as rim

A, Q, R = 0.9, 0.5, 1.0


@rim.program
def lgssm(x0, ys):
    """x_t = A x_{t-1} + N(0, Q) proposed by solve; y_t | x_t ~ N(x_t, R) weighed by reweight."""
    x = rim.solve("init", x0)
    for t in range(ys.shape[1]):
        x = rim.reweight("x", rim.solve("x", x), x, ys[:, t])
    return x


def kalman(ys: torch.Tensor) -> tuple[float, float]:
    m, p, log_z = 0.0, 1.0, 0.0
    for y in ys.double().tolist():
        m, p = A * m, A * A * p + Q
        s = p + R
        log_z += -0.5 * (math.log(2 * math.pi * s) + (y - m) ** 2 / s)
        g = p / s
        m, p = m + g * (y - m), (1 - g) * p
    return log_z, m


__all__ = ["A", "Q", "R", "kalman", "lgssm"]
