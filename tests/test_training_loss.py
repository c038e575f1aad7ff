"""The deep-supervision loss against the formula written out directly."""

import math

import torch

from rimppl.training.loss import IGNORE_INDEX, deep_supervision_loss, stablemax_log_probs


def direct_loss(logits, labels, q_halt, global_batch):
    """Row by row, token by token: the reference's formula with plain Python loops."""
    total_lm, total_q = 0.0, 0.0
    for b in range(logits.shape[0]):
        token_losses, right = [], True
        for t in range(logits.shape[1]):
            if labels[b, t] == IGNORE_INDEX:
                continue
            s = [v + 1 if v >= 0 else 1 / (1 - v) for v in logits[b, t].double().tolist()]
            token_losses.append(-math.log(s[labels[b, t]] / sum(s)))
            right &= int(logits[b, t].argmax()) == int(labels[b, t])
        if token_losses:
            total_lm += sum(token_losses) / len(token_losses)
        target = float(right and bool(token_losses))
        p = 1 / (1 + math.exp(-q_halt[b].item()))
        total_q += -(target * math.log(p) + (1 - target) * math.log(1 - p))
    return (total_lm + 0.5 * total_q) / global_batch, total_lm, total_q


def test_loss_matches_direct_formula():
    g = torch.Generator().manual_seed(0)
    logits = 3 * torch.randn(4, 5, 6, generator=g)
    labels = torch.randint(0, 6, (4, 5), generator=g)
    labels[1, 2] = IGNORE_INDEX
    labels[3] = IGNORE_INDEX  # a row with no target contributes nothing to lm
    labels[0] = logits[0].argmax(-1)  # a row predicted exactly right: halting target 1
    q = torch.randn(4, generator=g)
    out = deep_supervision_loss(logits, labels, q, global_batch_size=8)
    want, lm, qloss = direct_loss(logits, labels, q, 8)
    assert abs(out.loss.item() - want) < 1e-6
    assert abs(out.lm_loss.item() - lm) < 1e-9
    assert abs(out.q_loss.item() - qloss) < 1e-5
    assert out.correct.tolist() == [True, False, False, False]


def test_stablemax_is_float64_and_normalised_with_finite_grads():
    x = torch.tensor([[-50.0, 0.0, 1e4]], requires_grad=True)
    lp = stablemax_log_probs(x)
    assert lp.dtype == torch.float64
    assert torch.allclose(lp.exp().sum(-1), torch.ones(1, dtype=torch.float64))
    lp[0, 0].backward()
    assert torch.isfinite(x.grad).all()


def test_loss_gradient_flows_to_logits_and_q():
    logits = torch.randn(2, 3, 4, requires_grad=True)
    q = torch.zeros(2, requires_grad=True)
    deep_supervision_loss(logits, torch.randint(0, 4, (2, 3)), q, 2).loss.backward()
    assert logits.grad.abs().sum() > 0 and q.grad.abs().sum() > 0
