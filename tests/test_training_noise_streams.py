"""Training under noise draws from its own stream per (seed, step, rank), not from torch's
global generator: ranks draw independent noise for their rows, the caller's random numbers
neither change the training noise nor are consumed by it, and HRM's second forward has its own."""

from __future__ import annotations

from dataclasses import replace

import torch

from rimppl.seeding import seeded
from rimppl.training.config import TrainConfig
from rimppl.training.presets import PRESETS
from rimppl.training.trainer import Trainer, noise_seed


def _tiny(**changes) -> TrainConfig:
    base = replace(PRESETS.build("tiny"), compile="off", bf16="off", device="cpu")
    return replace(base, **changes)


def _losses(trainer: Trainer, n: int, scramble: int | None = None) -> list[float]:
    out = []
    for _ in range(n):
        if scramble is not None:  # the caller draws between steps, from its own seed
            torch.manual_seed(scramble)
            torch.randn(1000)
        out.append(trainer.train_step()["loss"])
    return out


def test_the_callers_global_generator_does_not_change_the_training_noise():
    config = _tiny(noise=0.5, init_noise=0.3)
    quiet = _losses(Trainer(config), 3)
    busy = _losses(Trainer(config), 3, scramble=123)
    assert quiet == busy


def test_training_under_noise_leaves_the_global_generator_where_it_was():
    trainer = Trainer(_tiny(noise=0.5))
    torch.manual_seed(7)
    expected = torch.randn(4)
    torch.manual_seed(7)
    trainer.train_step()
    assert torch.equal(torch.randn(4), expected)


def test_each_rank_draws_its_own_noise_and_rank_0_the_single_process_noise():
    config = _tiny(noise=0.5)
    a = _losses(Trainer(config), 3)
    rank1 = Trainer(config)
    # world_size stays 1 (no process group); only the rank that names the stream changes
    rank1.ctx = replace(rank1.ctx, rank=1)
    b = _losses(rank1, 3)
    assert a[0] != b[0]  # step 1 already: the initial rows' noise differs
    assert a != b
    assert _losses(Trainer(config), 3) == a


def test_without_noise_the_rank_plays_no_part():
    plain, rank1 = Trainer(_tiny()), Trainer(_tiny())
    rank1.ctx = replace(rank1.ctx, rank=1)
    assert _losses(plain, 2) == _losses(rank1, 2)


def test_the_noise_stream_is_the_documented_seed():
    trainer = Trainer(_tiny(noise=0.5))
    # An oracle from the definition: the step's block draws what seeded(noise_seed) draws.
    with trainer.noise_rng(3, 1):
        got = torch.randn(5)
    with seeded(noise_seed(trainer.config.seed, 3, 0, 1)):
        assert torch.equal(got, torch.randn(5))
    seeds = {noise_seed(0, s, r, c) for s in (1, 2) for r in (0, 1) for c in (0, 1)}
    assert len(seeds) == 8  # steps, ranks and calls each get their own stream
