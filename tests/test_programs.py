"""The RIM family's programs against hand-written loops: values, gradient policies, history."""

from __future__ import annotations

import pytest
import torch
from torch import nn

import rimppl as rim
from rimppl.models.reweighters import GatedEMA, LookbackTransformerReweighter
from rimppl.programs import PROGRAMS, rima, rimformer, simrim_d, simrim_s


class Net(nn.Module):
    def __init__(self, d=8):
        super().__init__()
        self.lin = nn.Linear(d, d)
        self.grad_calls = 0

    def forward(self, h, injection):
        self.grad_calls += torch.is_grad_enabled()
        return torch.tanh(self.lin(h + injection))


def inputs(b=2, l=5, d=8):
    return torch.randn(3, b, l, d).unbind(0)


def trm_loop(f, x, y, z, cycles, steps):
    with torch.no_grad():
        for _ in range(cycles - 1):
            for _ in range(steps):
                z = f(z, y + x)
            y = f(y, z)
    for _ in range(steps):
        z = f(z, y + x)
    return f(y, z), z


def test_simrim_s_is_trm_and_gradients_flow_through_the_last_recursion_only():
    f = Net()
    x, y, z = inputs()
    out = rim.Machine(simrim_s, solve=f, generate=f)(x, y, z, cycles=3, steps=6)
    assert f.grad_calls == 7  # n + 1 network calls of the last recursion
    ref = trm_loop(f, x, y, z, 3, 6)
    assert torch.equal(out[0], ref[0]) and torch.equal(out[1], ref[1])


def test_simrim_d_is_hrm_with_the_one_step_gradient():
    f_l, f_h = Net(), Net()
    x, y, z = inputs()
    m = rim.Machine(simrim_d, solve=f_l, generate=f_h)
    y_out, z_out = m(x, y, z, cycles=2, steps=3)
    assert (f_l.grad_calls, f_h.grad_calls) == (1, 1)
    with torch.no_grad():  # plain HRM loop: all 2 x 3 f_L calls and 2 f_H calls
        zz, yy = z, y
        for _ in range(2):
            for _ in range(3):
                zz = f_l(zz, yy + x)
            yy = f_h(yy, zz)
    assert torch.allclose(y_out, yy) and torch.allclose(z_out, zz)
    y_out.sum().backward()
    assert f_l.lin.weight.grad is not None and f_h.lin.weight.grad is not None


def test_rima_is_simrim_s_with_ema_reweighters():
    f, gz, gy = Net(), GatedEMA(8), GatedEMA(8)
    x, y, z = inputs()
    out = rim.Machine(rima, solve=f, generate=f, reweight={"z": gz, "y": gy})(
        x, y, z, cycles=2, steps=2
    )
    with torch.no_grad():
        zz, yy = z, y
        for _ in range(2):
            zz = gz(f(zz, yy + x), zz)
        yy = gy(f(yy, zz), yy)
    for _ in range(2):
        zz = gz(f(zz, yy + x), zz)
    yy = gy(f(yy, zz), yy)
    assert torch.equal(out[0], yy) and torch.equal(out[1], zz)


class Recorder(nn.Module):
    """A Reweighter that records how much history it was given."""

    def __init__(self):
        super().__init__()
        self.seen = []

    def forward(self, candidate, previous, *older):
        self.seen.append(1 + len(older))
        return candidate


def test_rimformer_passes_the_k_newest_values_newest_first():
    f, rz = Net(), Recorder()
    x, y, z = inputs()
    rim.Machine(rimformer, solve=f, generate=f, reweight={"z": rz})(x, y, z, cycles=2, steps=4, k=3)
    assert rz.seen == [1, 2, 3, 3, 3, 3, 3, 3]
    lb = LookbackTransformerReweighter(k=3, dim=8, heads=2)
    hist = []

    def spy(candidate, previous, *older):
        hist.append((previous, older))
        return lb(candidate, previous, *older)

    out = rim.Machine(rimformer, solve=f, generate=f, reweight={"z": spy})(
        x, y, z, cycles=1, steps=3, k=3
    )
    # the third update sees the second update's output as previous, the first's as older
    assert hist[2][1][0] is hist[1][0] or torch.equal(hist[2][1][0], hist[1][0])
    assert out[0].shape == y.shape


def test_rimformer_starts_as_trm():
    # issue 16: its Reweighter starts as the identity, so an untrained RIMformer is TRM
    f = Net()
    x, y, z = inputs()
    rw = {s: LookbackTransformerReweighter(k=4, dim=8, heads=2) for s in "zy"}
    out = rim.Machine(rimformer, solve=f, generate=f, reweight=rw)(x, y, z, cycles=2, steps=3)
    ref = trm_loop(f, x, y, z, 2, 3)
    torch.testing.assert_close(out, ref, rtol=0, atol=0)


@pytest.mark.parametrize("name", sorted(PROGRAMS))
def test_every_program_runs_under_smc_with_stochastic_proposals(name):
    f = Net()
    noisy = lambda h, inj: torch.distributions.Normal(f(h, inj), 0.1)  # noqa: E731
    handlers = {"reweight": {"y": lambda c, p, *o: rim.Weighted(c, -c.pow(2).sum((1, 2)))}}
    m = rim.Machine(PROGRAMS.build(name).program, solve=noisy, generate=noisy, **handlers)
    x, y, z = inputs()
    res = m.run(rim.SMC(particles=6, resample="always"), x, y, z, cycles=2, steps=2)
    y_out, z_out = res.values
    assert y_out.shape == (2, 6, 5, 8) and z_out.shape == (2, 6, 5, 8)
    assert res.ess.shape[0] == 2  # one weighted y site per cycle
