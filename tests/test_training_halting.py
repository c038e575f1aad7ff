"""HRM's Q-learning halting: halt when q_halt > q_continue, q_continue trained towards the
sigmoid of the best next-step Q value, taken from one more no-grad supervision step."""

import copy
import math
from dataclasses import replace

import pytest
import torch

from rimppl.training import trainer as trainer_mod
from rimppl.training.act import ACT
from rimppl.training.loss import deep_supervision_loss
from rimppl.training.presets import PRESETS


def _sigmoid(x):
    return 1 / (1 + math.exp(-x))


def test_advance_with_q_continue_compares_the_two_logits():
    act = ACT(max_steps=5, exploration_prob=0.0)
    carry = act.initial_carry(torch.zeros(4, 1, 2), torch.zeros(4, 1, 2), seq_len=3)
    carry = replace(carry, halted=torch.zeros(4, dtype=torch.bool))
    q_halt = torch.tensor([1.0, 1.0, -2.0, -2.0])
    q_continue = torch.tensor([0.5, 3.0, -3.0, -1.0])
    out = act.advance(carry, q_halt, q_continue=q_continue)
    assert out.halted.tolist() == [True, False, True, False]  # not the q_halt > 0 rule
    assert act.advance(carry, q_halt).halted.tolist() == [True, True, False, False]
    assert not act.advance(carry, q_halt, training=False, q_continue=q_continue).halted.any()


def test_q_continue_target_matches_the_reference_rule_row_by_row():
    act = ACT(max_steps=4)
    steps = torch.tensor([0, 1, 2, 3, 2, 0])
    nh = torch.tensor([0.3, -1.0, 2.0, -0.5, -4.0, 1.5])
    nc = torch.tensor([1.2, -2.0, 0.1, 3.0, 5.0, -1.0])
    got = act.q_continue_target(steps, nh, nc)
    for i in range(6):
        last = steps[i].item() + 1 >= 4  # the step just run was the N_sup-th
        best = nh[i].item() if last else max(nh[i].item(), nc[i].item())
        assert got[i].item() == pytest.approx(_sigmoid(best), abs=1e-6)


def test_loss_adds_the_continue_bce():
    torch.manual_seed(0)
    logits, labels = torch.randn(3, 4, 5), torch.randint(0, 5, (3, 4))
    q_halt, q_cont, target = torch.randn(3), torch.randn(3), torch.rand(3)
    plain = deep_supervision_loss(logits, labels, q_halt, 3)
    kw = dict(q_continue=q_cont, q_continue_target=target)
    q = deep_supervision_loss(logits, labels, q_halt, 3, **kw)
    bce = sum(
        -(t * math.log(_sigmoid(c)) + (1 - t) * math.log(1 - _sigmoid(c)))
        for c, t in zip(q_cont.tolist(), target.tolist(), strict=True)
    )
    assert (q.q_loss - plain.q_loss).item() == pytest.approx(bce, rel=1e-5)
    assert (q.loss - plain.loss).item() == pytest.approx(0.5 * bce / 3, rel=1e-4)
    with pytest.raises(ValueError, match="both q_continue and q_continue_target"):
        deep_supervision_loss(logits, labels, q_halt, 3, q_continue=q_cont)


def test_halting_rule_resolves_per_program_and_rejects_unknown_names():
    tiny = PRESETS.build("tiny")
    assert replace(tiny, program="hrm").q_learning and not tiny.q_learning
    assert replace(tiny, halting="q_learning").q_learning
    assert not replace(tiny, program="hrm", halting="threshold").q_learning
    with pytest.raises(ValueError, match="halting: .sometimes. is not one of"):
        trainer_mod.Trainer(replace(tiny, halting="sometimes"))


def test_trainer_targets_come_from_one_more_step_of_the_pre_update_model(monkeypatch):
    cfg = replace(PRESETS.build("tiny"), program="hrm", exploration_prob=0.0, ema_rate=0.0)
    tr = trainer_mod.Trainer(cfg)
    with torch.no_grad():  # a halting head past its -5 start, so the two rules disagree
        torch.manual_seed(3)
        tr.model.trm.q_head.weight.normal_(0, 1.0)
        tr.model.trm.q_head.bias.zero_()
    before = copy.deepcopy(tr.model)
    seen = {}

    def spy(logits, labels, q_halt, batch, **kw):
        seen.update(q_halt=q_halt.detach(), **kw)
        return deep_supervision_loss(logits, labels, q_halt, batch, **kw)

    monkeypatch.setattr(trainer_mod, "deep_supervision_loss", spy)
    tr.train_step()
    # The oracle: two supervision steps of the untouched copy on the same rows.
    inputs, ids = tr.carry.inputs, tr.carry.puzzle_ids
    y0, z0 = before.initial_carry(len(inputs))
    with torch.no_grad():
        first = before(inputs, ids, y0, z0, torch.ones(len(inputs), dtype=torch.bool))
        second = before(inputs, ids, first.y, first.z)
    want = torch.sigmoid(torch.maximum(second.q_halt, second.q_continue))  # step 1 < N_sup
    torch.testing.assert_close(seen["q_continue_target"], want)
    torch.testing.assert_close(seen["q_continue"].detach(), first.q_continue)
    assert torch.equal(tr.carry.halted, seen["q_halt"] > seen["q_continue"].detach())
    assert not torch.equal(tr.carry.halted, seen["q_halt"] > 0)  # the test tells them apart
    # TRM's rule passes no continue term.
    seen.clear()
    trainer_mod.Trainer(replace(cfg, program="trm")).train_step()
    assert "q_continue" not in seen
