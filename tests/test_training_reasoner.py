"""The Reasoner computes exactly what hand-written TRM / HRM loops compute (logits, q_halt and
every gradient), and each program keeps its gradient policy."""

import pytest
import torch

from rimppl.models.reweighters import REWEIGHTERS
from rimppl.models.trm import TRMConfig
from rimppl.training.loss import deep_supervision_loss
from rimppl.training.reasoner import Reasoner

NET = TRMConfig(vocab_size=6, seq_len=16, dim=16, layers=2, heads=2, puzzle_emb_len=2)


def _batch(B=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    tokens = torch.randint(1, 6, (B, 16), generator=g)
    labels = torch.randint(2, 6, (B, 16), generator=g)
    return tokens, torch.zeros(B, dtype=torch.long), labels


def plain_trm_step(trm, tokens, ids, y, z, cycles, steps):
    """TRM's deep-supervision step in plain PyTorch (the reference's loop)."""
    x = trm.embed(tokens, ids)
    with torch.no_grad():
        for _ in range(cycles - 1):
            for _ in range(steps):
                z = trm.net(z, y + x)
            y = trm.net(y, z)
    for _ in range(steps):
        z = trm.net(z, y + x)
    y = trm.net(y, z)
    q = trm.q_logits(y)
    return trm.logits(y), q[:, 0], y.detach(), z.detach(), q[:, 1]


def plain_hrm_step(trm, net_h, tokens, ids, y, z, cycles, steps):
    """HRM's 1-step gradient: only the last f_L and the last f_H calls are differentiated."""
    x = trm.embed(tokens, ids)
    with torch.no_grad():
        for i in range(cycles * steps - 1):
            z = trm.net(z, y + x)
            if (i + 1) % steps == 0:
                y = net_h(y, z)
    z = trm.net(z, y + x)
    y = net_h(y, z)
    q = trm.q_logits(y)
    return trm.logits(y), q[:, 0], y.detach(), z.detach(), q[:, 1]


def _grads(module):
    return {n: None if p.grad is None else p.grad.clone() for n, p in module.named_parameters()}


@pytest.mark.parametrize("program", ["trm", "hrm"])
def test_reasoner_equals_plain_loop_exactly(program):
    torch.manual_seed(0)
    r = Reasoner(program, NET, cycles=3, steps=2)
    tokens, ids, labels = _batch()
    y, z = r.initial_carry(3)
    for carry_step in range(2):  # a fresh row, then a carried one
        reset = torch.tensor([True, carry_step == 0, False]) if carry_step else None
        r.zero_grad()
        out = r(tokens, ids, y, z, reset)
        deep_supervision_loss(out.logits, labels, out.q_halt, 3).loss.backward()
        ours = _grads(r)

        r.zero_grad()
        y_in, z_in = y, z
        if reset is not None:
            y0, z0 = r.initial_carry(3)
            keep = ~reset[:, None, None]
            y_in, z_in = torch.where(keep, y, y0), torch.where(keep, z, z0)
        if program == "trm":
            ref = plain_trm_step(r.trm, tokens, ids, y_in, z_in, 3, 2)
        else:
            ref = plain_hrm_step(r.trm, r.net_h, tokens, ids, y_in, z_in, 3, 2)
        deep_supervision_loss(ref[0], labels, ref[1], 3).loss.backward()
        theirs = _grads(r)
        assert out.value is None  # no value head: nothing else in the output
        for a, b in zip(out[:5], ref, strict=True):
            assert torch.equal(a, b)
        for name in ours:
            assert (ours[name] is None) == (theirs[name] is None), name
            if ours[name] is not None:
                assert torch.equal(ours[name], theirs[name]), name
        y, z = out.y, out.z


def test_hrm_has_two_networks_and_one_step_gradient():
    torch.manual_seed(1)
    r = Reasoner("hrm", NET, cycles=2, steps=2)
    assert r.net_h is not None and r.net_h is not r.trm.net
    tokens, ids, labels = _batch()
    # Count differentiated network calls by hooking the forward passes.
    calls = {"L": 0, "H": 0}
    hooks = [
        r.trm.net.register_forward_hook(
            lambda m, i, o: calls.__setitem__("L", calls["L"] + o.requires_grad)
        ),
        r.net_h.register_forward_hook(
            lambda m, i, o: calls.__setitem__("H", calls["H"] + o.requires_grad)
        ),
    ]
    out = r(tokens, ids, *r.initial_carry(3))
    for h in hooks:
        h.remove()
    assert calls == {"L": 1, "H": 1}
    deep_supervision_loss(out.logits, labels, out.q_halt, 3).loss.backward()
    assert all(p.grad is not None for p in r.net_h.parameters())
    assert all(p.grad is not None for p in r.trm.net.parameters())


def test_trm_backpropagates_through_the_whole_last_recursion():
    r = Reasoner("trm", NET, cycles=3, steps=4)
    n = {"grad": 0, "all": 0}

    def hook(m, i, o):
        n["all"] += 1
        n["grad"] += o.requires_grad

    r.trm.net.register_forward_hook(hook)
    tokens, ids, _ = _batch()
    r(tokens, ids, *r.initial_carry(3))
    assert n == {"all": 3 * (4 + 1), "grad": 4 + 1}


@pytest.mark.parametrize("reweighter", REWEIGHTERS.names())
def test_every_reweighter_builds_trains_and_keeps_shapes(reweighter):
    program = "rimformer" if reweighter == "lookback" else "rima"
    r = Reasoner(program, NET, cycles=2, steps=2, reweighter=reweighter, k=3)
    tokens, ids, labels = _batch()
    out = r(tokens, ids, *r.initial_carry(3))
    assert out.logits.shape == (3, 16, 6) and out.q_halt.shape == (3,)
    deep_supervision_loss(out.logits, labels, out.q_halt, 3).loss.backward()
    rw = [p for n, p in r.machine.named_parameters() if n.startswith("reweight")]
    assert all(p.grad is not None for p in rw)
    if reweighter in ("learnable", "gated", "lookback"):
        assert rw


def test_lookback_needs_rimformer_and_test_time_compute():
    with pytest.raises(ValueError, match="rimformer"):
        Reasoner("trm", NET, reweighter="lookback")
    r = Reasoner("trm", NET, cycles=1, steps=1)
    tokens, ids, _ = _batch()
    a = r(tokens, ids, *r.initial_carry(3))
    b = r(tokens, ids, *r.initial_carry(3), cycles=3, steps=2)
    c = r(tokens, ids, *r.initial_carry(3), interpreter="unroll")
    assert not torch.equal(a.logits, b.logits) and torch.equal(a.logits, c.logits)
