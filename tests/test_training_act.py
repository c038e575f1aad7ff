"""ACT carry: halting, exploration minimums, replacement of halted rows."""

import torch

from rimppl.training.act import ACT


def _draw_counter():
    calls = []

    def draw(n):
        calls.append(n)
        base = 10 * len(calls)
        x = torch.arange(base, base + n)[:, None].repeat(1, 3)
        return x, x + 1

    return draw, calls


def _carry(act, B=4):
    return act.initial_carry(torch.zeros(B, 2, 5), torch.zeros(B, 2, 5), seq_len=3)


def test_halts_on_q_or_at_max_and_refills_only_halted_rows():
    act = ACT(max_steps=3, exploration_prob=0.0)
    gen = torch.Generator().manual_seed(0)
    draw, calls = _draw_counter()
    carry, reset = act.refill(_carry(act), draw, gen)
    assert reset.all() and calls == [4]
    first = carry.inputs.clone()
    carry = act.advance(carry, torch.tensor([1.0, -1.0, -1.0, 0.0]))
    assert carry.halted.tolist() == [True, False, False, False]  # q > 0 only (0 is not > 0)
    carry, reset = act.refill(carry, draw, gen)
    assert reset.tolist() == [True, False, False, False] and calls == [4, 1]
    assert torch.equal(carry.inputs[1:], first[1:]) and not torch.equal(carry.inputs[0], first[0])
    assert carry.steps.tolist() == [0, 1, 1, 1]
    for _ in range(2):
        carry = act.advance(carry, torch.full((4,), -1.0))
    assert carry.halted.tolist() == [False, True, True, True]  # N_sup = 3 reached
    assert carry.steps.tolist() == [2, 3, 3, 3]


def test_evaluation_ignores_q_halt():
    act = ACT(max_steps=2, exploration_prob=0.0)
    carry, _ = act.refill(_carry(act), _draw_counter()[0], torch.Generator())
    carry = act.advance(carry, torch.full((4,), 5.0), training=False)
    assert not carry.halted.any()
    carry = act.advance(carry, torch.full((4,), 5.0), training=False)
    assert carry.halted.all()


def test_exploration_forces_a_minimum_of_2_to_nsup_steps():
    act = ACT(max_steps=16, exploration_prob=0.1)
    mins = act.sample_min_steps(20000, torch.Generator().manual_seed(1))
    explored = mins > 0
    assert abs(explored.float().mean().item() - 0.1) < 0.01
    assert mins[explored].min() == 2 and mins[explored].max() == 16
    act = ACT(max_steps=4, exploration_prob=1.0)
    carry, _ = act.refill(_carry(act), _draw_counter()[0], torch.Generator().manual_seed(0))
    carry = act.advance(carry, torch.full((4,), 9.0))  # every row wants to halt after 1 step
    assert not carry.halted.any()  # but all have a minimum >= 2
    assert (carry.min_steps >= 2).all()


def test_carry_state_dict_round_trip():
    act = ACT(max_steps=3)
    carry, _ = act.refill(_carry(act), _draw_counter()[0], torch.Generator())
    again = type(carry).from_state_dict(carry.state_dict())
    assert all(
        torch.equal(a, b)
        for a, b in zip(carry.state_dict().values(), again.state_dict().values(), strict=True)
    )


def test_trainer_redraws_exploration_minimums_every_step(tmp_path):
    from dataclasses import replace as dc_replace

    from rimppl.training.presets import PRESETS
    from rimppl.training.trainer import Trainer

    cfg = dc_replace(PRESETS.build("tiny"), exploration_prob=1.0, max_sup_steps=8, batch_size=16)
    trainer = Trainer(cfg, None)
    seen = []
    for _ in range(3):
        trainer.train_step()
        seen.append(trainer.carry.min_steps.clone())
    assert all((m >= 2).all() and (m <= 8).all() for m in seen)
    assert not torch.equal(seen[0], seen[1])  # redrawn for every row, not once per puzzle
