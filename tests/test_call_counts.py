"""Each result row's network calls are the calls it made: a forward hook counts the rows the
reasoning network(s) f (and HRM's f_H) process, per problem, for the unroll, the unroll of
K x the steps, K independent runs, SMC, SMC with resample-move and SMC weighed per
recursion, and the row's ``calls`` must equal that count."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from rimppl.evaluation import compare as C
from rimppl.evaluation import particles as P
from rimppl.evaluation.unroll import predict
from rimppl.models.trm import TRMConfig
from rimppl.tasks import TASKS
from rimppl.training.reasoner import Reasoner

TASK = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=3)


def _reasoner(program: str) -> Reasoner:
    torch.manual_seed(0)
    meta = TASK.meta
    net = TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16, layers=1, heads=2,
                    puzzle_emb_len=1)  # fmt: skip
    return Reasoner(program, net, cycles=2, steps=1).eval()


class Counter:
    """Rows through every reasoning network of ``r``, since the last ``take``."""

    def __init__(self, r: Reasoner):
        self.rows = 0
        nets = [r.trm.net] + ([r.net_h] if r.net_h is not None else [])
        for net in nets:
            net.register_forward_hook(self._hook)

    def _hook(self, module, args, out) -> None:
        self.rows += args[0].shape[0]

    def take(self, problems: int) -> float:
        rows, self.rows = self.rows, 0
        return rows / problems


@pytest.mark.parametrize("program", ["trm", "hrm"])
def test_the_unroll_and_particle_runs_cost_the_calls_they_report(program):
    r, split = _reasoner(program), TASK.test_split()
    n, count = len(split), Counter(r)
    for sup in (1, 3):
        predict(r, split, sup_steps=sup, batch_size=2)
        assert count.take(n) == P.network_calls(sup, 2, 1, 1)
    configs = [
        P.ParticleConfig(particles=3, weight="none", resample="never"),  # independent runs
        P.ParticleConfig(particles=3, weight="verifier"),
        P.ParticleConfig(particles=3, weight="verifier", resample="always", move_steps=2),
        P.ParticleConfig(
            particles=2, weight="qhalt", every="recursion", move_steps=1, resample="always"
        ),  # fmt: skip
    ]
    for cfg in configs:
        res = P.run_particles(r, TASK, split, cfg, sup_steps=2, batch_size=2)
        assert count.take(n) == res.calls_per_problem, cfg


def test_every_compare_row_says_the_calls_its_run_made():
    """compare's rows, one run at a time: the unroll rows, then the independent runs, then
    SMC (with moves: K extra calls per move per weighted step)."""
    r, split = _reasoner("trm"), TASK.test_split()
    count = Counter(r)
    cfg = P.ParticleConfig(particles=3, resample="always", move_steps=1)
    rows = C.compare(r, TASK, split, cfg, sup_steps=2, batch_size=2, eval_batch_size=2)
    total = count.take(len(split))
    by_method: dict[str, set] = {}
    for row in rows:
        by_method.setdefault(row["method"], set()).add((row["decoder"], row["calls"]))
    unroll = sorted(c for _, c in by_method["unroll"])
    indep = {c for _, c in by_method["independent"]}
    smc = {c for _, c in by_method["smc"]}
    assert len(indep) == len(smc) == 1
    assert unroll == [P.network_calls(2, 2, 1, 1), P.network_calls(6, 2, 1, 1)]
    assert sum(unroll) + indep.pop() + smc.pop() == total
    # and each run alone, counted the same way
    for method, c in (("independent", replace(cfg, weight="none", resample="never",
                                                move_steps=0)), ("smc", cfg)):  # fmt: skip
        res = P.run_particles(r, TASK, split, c, sup_steps=2, batch_size=2)
        assert count.take(len(split)) == res.calls_per_problem
        assert res.calls_per_problem == next(row["calls"] for row in rows
                                             if row["method"] == method)  # fmt: skip
