"""The value weight under SMC, against oracles computed from the value head by hand: the
increment form's weights telescope to the final potential log sigmoid(v(y_T)) (up to a
constant per problem), the potential form's are the sum of every step's potential, and both
hold when the initial solution state y0 is itself drawn with noise."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

import rimppl as rim
from rimppl.evaluation.particles import ParticleConfig, episode_machine
from rimppl.models.trm import TRMConfig
from rimppl.programs import PROGRAMS
from rimppl.tasks import TASKS
from rimppl.training.reasoner import Reasoner

S, K = 3, 6


def _value_reasoner():
    """(task, reasoner): a 4x4 Sudoku and a tiny TRM whose value head reads y (it starts
    at w = 0, a constant; here its weights are drawn)."""
    torch.manual_seed(0)
    task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=3)
    meta = task.meta
    net = TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16, layers=1,
                    puzzle_emb_len=1, value_head=True)  # fmt: skip
    r = Reasoner("trm", net, cycles=1, steps=1).eval()
    with torch.no_grad():
        r.trm.value_head.weight.normal_()
    return task, r


def _run(form: str, init_on: str, init_noise: float):
    task, r = _value_reasoner()
    cfg = ParticleConfig(particles=K, weight="value", form=form, resample="never",
                         noise=0.4, init_on=init_on, init_noise=init_noise)  # fmt: skip
    cfg.validate(task)
    split = task.test_split()
    record: dict = {}
    machine = episode_machine(r, task, cfg, record=record, weighted_steps=S)
    with torch.no_grad():
        x = r.trm.embed(split.inputs, split.puzzle_ids)
        y0, z0 = r.initial_carry(len(split))
        res = machine.run(cfg.interpreter(), x, y0, z0, split.inputs,
                          inner=PROGRAMS.build("trm").program, sup_steps=S, cycles=1,
                          steps=1)  # fmt: skip
        b = len(split)
        y_last = res.values[0].reshape(b * K, *res.values[0].shape[2:])
        final = F.logsigmoid(r.trm.value_logits(y_last)).view(b, K)
    per_step = F.logsigmoid(torch.stack(record["value"]).view(S, b, K))  # resample never
    return res, final, per_step


@pytest.mark.parametrize("init_on", ["latent", "solution", "both"])
def test_increments_telescope_to_the_final_value_potential(init_on):
    res, final, per_step = _run("increment", init_on, 0.4)
    assert torch.allclose(per_step[-1], final, atol=1e-6)  # the recording saw y_T
    assert final.std(1).min() > 1e-3  # the particles differ: the check has teeth
    want = final.log_softmax(1)  # target exp(phi(y_T)), whatever y0 was
    assert torch.allclose(res.log_weights, want, atol=1e-5)


@pytest.mark.parametrize("init_on", ["latent", "solution"])
def test_potential_form_weights_are_the_sum_of_every_steps_potential(init_on):
    res, _, per_step = _run("potential", init_on, 0.4)
    assert torch.allclose(res.log_weights, per_step.sum(0).log_softmax(1), atol=1e-5)


def test_after_resampling_each_particles_state_is_its_ancestors():
    """Oracle: the last step's recording (before its resampling) indexed by that step's
    ancestors equals the value head read off the final y of every particle."""
    task, r = _value_reasoner()
    cfg = ParticleConfig(particles=K, weight="value", resample="always", noise=0.4)
    record: dict = {}
    machine = episode_machine(r, task, cfg, record=record, weighted_steps=S)
    smc = rim.SMC(particles=K, resample="always", record_ancestry=True)
    split = task.test_split()
    b = len(split)
    with torch.no_grad():
        x = r.trm.embed(split.inputs, split.puzzle_ids)
        y0, z0 = r.initial_carry(b)
        res = machine.run(smc, x, y0, z0, split.inputs, inner=PROGRAMS.build("trm").program,
                          sup_steps=S, cycles=1, steps=1)  # fmt: skip
        y_last = res.values[0].reshape(b * K, *res.values[0].shape[2:])
        final = r.trm.value_logits(y_last).view(b, K)
    last = torch.stack(record["value"])[-1].view(b, K)  # before the last resampling
    anc = res.ancestry[-1]  # (b, K)
    assert (anc != torch.arange(K)).any()
    assert torch.allclose(final, last.gather(1, anc), atol=1e-5, rtol=0)  # misaligned: ~1
