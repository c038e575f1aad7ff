"""Independent oracles for the inference tests: exact Kalman filters and small Gaussian models.

Written in float64 with plain torch linear algebra; nothing here imports rimppl.
"""

from __future__ import annotations

import math

import torch


def kalman_1d(ys: torch.Tensor, a: float, q: float, r: float, m0: float, p0: float):
    """Exact filter for x_0 ~ N(m0, p0), x_t = a x_{t-1} + N(0, q), y_t = x_t + N(0, r).

    ys: (B, T) observations y_1..y_T. Returns (log Z (B,), filter means (B, T), vars (B, T)).
    """
    ys = ys.double()
    b, t_len = ys.shape
    m = torch.full((b,), m0, dtype=torch.float64)
    p = torch.full((b,), p0, dtype=torch.float64)
    log_z = torch.zeros(b, dtype=torch.float64)
    means, variances = [], []
    for t in range(t_len):
        m, p = a * m, a * a * p + q  # predict
        s = p + r
        log_z += -0.5 * (math.log(2 * math.pi) + s.log() + (ys[:, t] - m) ** 2 / s)
        gain = p / s
        m, p = m + gain * (ys[:, t] - m), (1 - gain) * p
        means.append(m)
        variances.append(p)
    return log_z, torch.stack(means, 1), torch.stack(variances, 1)


def kalman(
    m: torch.Tensor,
    p: torch.Tensor,
    steps: list[tuple[torch.Tensor, torch.Tensor, int, float]],
    obs: torch.Tensor,
):
    """Exact filter for a linear-Gaussian model with a schedule of (A, Q, observed index, R).

    m: (B, D) and p: (D, D) the initial mean and covariance; step s applies x <- A x + N(0, Q)
    and observes component ``idx`` of x with noise variance R: obs[:, s].
    Returns (log Z (B,), final means (B, D), final covariance (D, D)).
    """
    m = m.double()
    p = p.double()
    log_z = torch.zeros(m.shape[0], dtype=torch.float64)
    for s, (a, q, idx, r) in enumerate(steps):
        a, q = a.double(), q.double()
        m = m @ a.T
        p = a @ p @ a.T + q
        h = torch.zeros(m.shape[1], dtype=torch.float64)
        h[idx] = 1.0
        sv = h @ p @ h + r
        resid = obs[:, s].double() - m @ h
        log_z += -0.5 * (math.log(2 * math.pi) + math.log(sv) + resid**2 / sv)
        gain = p @ h / sv
        m = m + resid[:, None] * gain[None, :]
        p = p - torch.outer(gain, h @ p)
    return log_z, m, p
