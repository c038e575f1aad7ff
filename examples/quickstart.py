"""A first rimppl program: one RIM, three interpreters.

python examples/quickstart.py
"""

import torch
from torch import nn
from torch.distributions import Normal

import rimppl as rim


@rim.program
def rim_loop(x, y, z, *, cycles=3, steps=4):
    """The paper's RIM: T Solver steps per cycle, then one Generator step; R weighs both."""
    for _ in range(cycles):
        for _ in range(steps):
            z = rim.reweight("z", rim.solve("z", x, y, z), z)
        y = rim.reweight("y", rim.generate("y", y, z), y)
    return y


class Step(nn.Module):
    """A tiny network used both as the Solver f(z + y + x) and the Generator f(y + z)."""

    def __init__(self, d=8):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(d, 32), nn.SiLU(), nn.Linear(32, d))

    def forward(self, *parts):
        return torch.tanh(self.mlp(sum(parts)))


class GatedEMA(nn.Module):
    """RIMA's Reweighter: alpha = sigmoid(Linear(candidate)); alpha c + (1 - alpha) previous."""

    def __init__(self, d=8):
        super().__init__()
        self.gate = nn.Linear(d, d)

    def forward(self, candidate, previous):
        alpha = torch.sigmoid(self.gate(candidate))
        return alpha * candidate + (1 - alpha) * previous


f = Step()
rima = rim.Machine(rim_loop, solve=f, generate=f, reweight={"z": GatedEMA(), "y": GatedEMA()})
x, y0, z0 = torch.randn(4, 8), torch.zeros(4, 8), torch.zeros(4, 8)

# 1. Unroll: deterministic, differentiable, what training uses.
y = rima(x, y0, z0)
y.square().mean().backward()
print("unroll:", tuple(y.shape), "grad of f:", f.mlp[0].weight.grad.norm().item())

# 2. The same program under SMC: stochastic proposals, and a Reweighter that scores them.
noisy = rim.Machine(
    rim_loop,
    solve=lambda x, y, z: Normal(f(x, y, z), 0.1),
    generate=lambda y, z: Normal(f(y, z), 0.1),
    reweight={"y": lambda c, p: rim.Weighted(c, -(c - p).square().sum(-1))},  # prefer stable y
)
with torch.no_grad():
    res = noisy.run(rim.SMC(particles=64, resampler="systematic"), x, y0, z0)
print(
    "smc: values",
    tuple(res.values.shape),
    "log Z",
    res.log_evidence.numpy().round(2),
    "final ESS",
    res.ess[-1].numpy().round(1),
)

# 3. A trace of one execution and its data-flow graph.
with rim.trace() as tr:
    rima(x, y0, z0, cycles=1, steps=2)
print("trace:", [s.address for s in tr.sites])
print(tr.to_dot())
