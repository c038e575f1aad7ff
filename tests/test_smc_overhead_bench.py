"""benchmarks/smc_reasoner.py --overhead runs end to end on a tiny reasoner (it once read a
config field that had been renamed, and no test ran it), and its plain loop does the work
the tuned SMC does: with the verifier weight, both pairs are timed and printed."""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import torch
from benchmark_modules import load

from rimppl.models.trm import TRMConfig
from rimppl.tasks import TASKS
from rimppl.training.reasoner import Reasoner


def test_overhead_times_both_pairs_on_a_tiny_reasoner(capsys):
    bench = load("smc_reasoner")
    task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=4)
    torch.manual_seed(0)
    meta = task.meta
    net = TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16, layers=1,
                    heads=2, puzzle_emb_len=1)  # fmt: skip
    model = Reasoner("trm", net, cycles=2, steps=2).eval()
    config = SimpleNamespace(program="trm", test_time=lambda: (2, 2, 2))
    args = argparse.Namespace(particles=[4], problems_per_batch=3, weights=["verifier"],
                              noise=0.3, lam=1.0, form="increment", soft=0.5,
                              repeats=1)  # fmt: skip
    bench.overhead(args, config, task, task.test_split(), model)
    out = capsys.readouterr().out
    assert "3 problems x 4 particles x 2 supervision steps = 144 network calls" in out
    assert out.count("ratio") == 2 and "SMC verifier, increment, soft 0.5" in out
