"""AdamATan2 and SignSGD against direct transcriptions of their update rules."""

from __future__ import annotations

import math

import pytest
import torch

from rimppl.models.trm import PuzzleEmbedding
from rimppl.training.optim import AdamATan2, SignSGD


def adam_atan2_reference(params, grads_per_step, lr, betas, wd):
    """The update rule written out per tensor, in float64, step by step."""
    b1, b2 = betas
    ps = [p.detach().double().clone() for p in params]
    ms = [torch.zeros_like(p) for p in ps]
    vs = [torch.zeros_like(p) for p in ps]
    ts = [0 for _ in ps]
    for grads in grads_per_step:
        for i, g in enumerate(grads):
            if g is None:
                continue  # no gradient: no step, no decay, the step count stays
            g = g.double()
            ts[i] += 1
            t = ts[i]
            ps[i] = ps[i] * (1 - lr * wd)
            ms[i] = b1 * ms[i] + (1 - b1) * g
            vs[i] = b2 * vs[i] + (1 - b2) * g * g
            m_hat = ms[i] / (1 - b1**t)
            v_hat = vs[i] / (1 - b2**t)
            ps[i] = ps[i] - lr * torch.atan2(m_hat, torch.sqrt(v_hat))
    return ps


def run(opt_cls, params, grads_per_step, **kw):
    opt = opt_cls(params, **kw)
    for grads in grads_per_step:
        for p, g in zip(params, grads, strict=True):
            p.grad = None if g is None else g.clone()
        opt.step()
    return opt


def make_problem(seed=0, steps=6):
    g = torch.Generator().manual_seed(seed)
    params = [
        torch.nn.Parameter(torch.randn(4, 3, generator=g)),
        torch.nn.Parameter(torch.randn(5, generator=g)),
    ]
    grads = [
        [torch.randn(4, 3, generator=g) * 10 ** (s % 3 - 1), torch.randn(5, generator=g)]
        for s in range(steps)
    ]
    grads[2][1] = None  # the second tensor skips a step
    grads[3][0][0] = 0.0  # exactly-zero gradients in some entries
    return params, grads


@pytest.mark.parametrize("lr", [1e-2, torch.tensor(1e-2)], ids=["float-lr", "tensor-lr"])
def test_adam_atan2_matches_the_update_rule(lr):
    params, grads = make_problem()
    expected = adam_atan2_reference(params, grads, lr=1e-2, betas=(0.9, 0.95), wd=1.0)
    run(AdamATan2, params, grads, lr=lr, weight_decay=1.0)
    for p, e in zip(params, expected, strict=True):
        torch.testing.assert_close(p.detach().double(), e, rtol=0, atol=1e-6)


def test_adam_atan2_defaults_are_the_reference_betas():
    opt = AdamATan2([torch.nn.Parameter(torch.zeros(1))])
    assert opt.defaults["betas"] == (0.9, 0.95)


def test_adam_atan2_first_step_is_lr_pi_over_4_times_the_sign():
    # m_hat = g and sqrt(v_hat) = |g| on step 1; no 1.27 scale, no eps
    p = torch.nn.Parameter(torch.tensor([0.5, -2.0, 3.0]))
    p.grad = torch.tensor([1e-12, -7.0, 0.0])
    AdamATan2([p], lr=0.1, weight_decay=0.0).step()
    expected = torch.tensor([0.5 - 0.1 * math.pi / 4, -2.0 + 0.1 * math.pi / 4, 3.0])
    torch.testing.assert_close(p.detach(), expected, rtol=0, atol=1e-7)


def test_adam_atan2_decay_is_one_minus_lr_times_wd():
    # a zero gradient isolates the decay: p <- p * (1 - lr * wd), whatever the initial lr
    p = torch.nn.Parameter(torch.tensor([2.0]))
    opt = AdamATan2([p], lr=0.1, weight_decay=0.5)
    for lr in (0.1, 0.01):
        opt.param_groups[0]["lr"] = lr
        p.grad = torch.zeros(1)
        before = p.detach().clone()
        opt.step()
        torch.testing.assert_close(p.detach(), before * (1 - lr * 0.5), rtol=0, atol=0)


def test_adam_atan2_is_invariant_to_the_gradient_scale():
    params_a, grads = make_problem(seed=1)
    params_b = [torch.nn.Parameter(p.detach().clone()) for p in params_a]
    scaled = [[None if g is None else 1e3 * g for g in gs] for gs in grads]
    run(AdamATan2, params_a, grads, lr=1e-2)
    run(AdamATan2, params_b, scaled, lr=1e-2)
    for a, b in zip(params_a, params_b, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6)


def test_adam_atan2_resumes_from_its_state_dict():
    params_a, grads = make_problem(seed=2)
    params_b = [torch.nn.Parameter(p.detach().clone()) for p in params_a]
    run(AdamATan2, params_a, grads, lr=1e-2, weight_decay=0.1)
    opt = run(AdamATan2, params_b, grads[:3], lr=1e-2, weight_decay=0.1)
    resumed = AdamATan2(params_b, lr=1e-2, weight_decay=0.1)
    resumed.load_state_dict(opt.state_dict())
    for gs in grads[3:]:
        for p, g in zip(params_b, gs, strict=True):
            p.grad = None if g is None else g.clone()
        resumed.step()
    for a, b in zip(params_a, params_b, strict=True):
        assert torch.equal(a, b)


def test_adam_atan2_refuses_sparse_gradients_and_bad_hyperparameters():
    emb = PuzzleEmbedding(3, 4, length=2, sparse=True)
    emb(torch.tensor([0, 2])).sum().backward()
    with pytest.raises(RuntimeError, match="SignSGD"):
        AdamATan2(emb.parameters()).step()
    with pytest.raises(ValueError, match="betas"):
        AdamATan2(emb.parameters(), betas=(0.9, 1.0))
    with pytest.raises(ValueError, match="weight_decay"):
        SignSGD(emb.parameters(), weight_decay=-1.0)


def test_sign_sgd_matches_the_update_rule_bit_for_bit():
    params, grads = make_problem(seed=3)
    lr, wd = 1e-2, 1.0
    expected = [p.detach().clone() for p in params]
    for gs in grads:
        for i, g in enumerate(gs):
            if g is not None:
                expected[i] = expected[i] * (1 - lr * wd) - lr * torch.sign(g)
    run(SignSGD, params, grads, lr=torch.tensor(lr), weight_decay=wd)
    for p, e in zip(params, expected, strict=True):
        assert torch.equal(p.detach(), e)


def test_sign_sgd_sparse_updates_only_the_rows_a_batch_used():
    torch.manual_seed(0)
    emb = PuzzleEmbedding(num_identifiers=4, dim=3, length=2, sparse=True)
    with torch.no_grad():
        emb.weight.normal_()
    before = emb.weight.detach().clone()
    ids = torch.tensor([0, 2, 0])
    target = torch.randn(3, 3)
    ((emb(ids)[:, 0] - target) ** 2).sum().backward()
    assert emb.weight.grad.is_sparse
    dense_grad = emb.weight.grad.to_dense()  # duplicates of row 0 summed
    SignSGD(emb.parameters(), lr=0.1, weight_decay=0.5).step()
    expected = before.clone()
    for row in (0, 2):
        expected[row] = before[row] * (1 - 0.1 * 0.5) - 0.1 * torch.sign(dense_grad[row])
    assert torch.equal(emb.weight.detach(), expected)  # rows 1 and 3 untouched, not decayed
