"""Unroll equals the same computation written as a plain PyTorch loop, bit for bit."""

from __future__ import annotations

import torch
from torch import nn

import rimppl as rim


class Net(nn.Module):
    def __init__(self, d=16):
        super().__init__()
        self.norm = nn.LayerNorm(d)
        self.fc1, self.fc2 = nn.Linear(d, 4 * d), nn.Linear(4 * d, d)

    def forward(self, h, injection):
        h = h + injection
        return self.norm(h + self.fc2(torch.relu(self.fc1(h))))


class EMA(nn.Module):
    def __init__(self, d=16):
        super().__init__()
        self.gate = nn.Linear(d, d)

    def forward(self, candidate, previous):
        a = torch.sigmoid(self.gate(candidate))
        return a * candidate + (1 - a) * previous


@rim.program
def rim_loop(x, y, z, *, cycles=3, steps=4):
    for i in range(cycles):
        for _ in range(steps):
            z = rim.reweight("z", rim.solve("z", z, x + y), z)
        y = rim.reweight("y", rim.generate("y", y, z), y)
        if i < cycles - 1:  # data-dependent-looking control flow is plain Python
            y = y * 1.0
    return y


def plain_loop(net, ema_z, ema_y, x, y, z, cycles=3, steps=4):
    for i in range(cycles):
        for _ in range(steps):
            z = ema_z(net(z, x + y), z)
        y = ema_y(net(y, z), y)
        if i < cycles - 1:
            y = y * 1.0
    return y


def test_unroll_is_bit_for_bit_a_plain_loop_forward_and_backward():
    net, ema_z, ema_y = Net(), EMA(), EMA()
    m = rim.Machine(rim_loop, solve=net, generate=net, reweight={"z": ema_z, "y": ema_y})
    x, y0, z0 = torch.randn(5, 7, 16), torch.randn(5, 7, 16), torch.randn(5, 7, 16)
    out = m(x, y0, z0)
    out.square().mean().backward()
    grads = [p.grad.clone() for p in m.parameters()]
    m.zero_grad()
    ref = plain_loop(net, ema_z, ema_y, x, y0, z0)
    ref.square().mean().backward()
    assert torch.equal(out, ref)
    for g, p in zip(grads, m.parameters(), strict=True):
        assert torch.equal(g, p.grad)


def test_distributions_contribute_their_mean_and_weights_are_recorded_not_applied():
    @rim.program
    def step(x):
        return rim.reweight("x", rim.solve("x", x), x)

    m = rim.Machine(
        step,
        solve=lambda x: torch.distributions.Normal(2 * x, 3.0),
        reweight=lambda c, p: rim.Weighted(c + 1, torch.full(c.shape[:1], -1.0)),
    )
    with rim.trace() as tr:
        out = m.run("unroll", torch.ones(4, 2))
    assert torch.equal(out, torch.full((4, 2), 3.0))
    assert torch.equal(tr["reweight:x#0"].log_weight, torch.full((4,), -1.0))


def test_program_kwargs_set_test_time_compute():
    net, ema = Net(), EMA()
    m = rim.Machine(rim_loop, solve=net, generate=net, reweight=ema)
    x = torch.randn(2, 3, 16)
    with rim.trace() as tr:
        m(x, x, x, cycles=5, steps=2)
    assert sum(s.type == "solve" for s in tr.sites) == 10
