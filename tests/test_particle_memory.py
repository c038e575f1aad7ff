"""rimppl eval --interpreter smc sizes its particle batch to the free memory up front: it
shrinks --problems-per-batch (one line says so) or refuses in one line, before any batch
is allocated. The free-memory figure is monkeypatched, so no test allocates much."""

from __future__ import annotations

import os

import pytest
import torch

from rimppl.cli import main
from rimppl.evaluation import compare as compare_module
from rimppl.evaluation import memory
from rimppl.evaluation import particles as particles_module
from rimppl.training.trained import load_trained

TINY = ["--preset", "tiny", "--set", "train_steps=1", "eval_every=0"]


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    out = tmp_path_factory.mktemp("mem") / "run"
    assert main(["train", "--out", str(out), *TINY]) == 0
    return out / "checkpoint.safetensors"


def _smc(ckpt, out, *extra):
    return ["eval", "--checkpoint", str(ckpt), "--no-progress", "--interpreter", "smc",
            "--particles", "4", "--test-size", "6", "--out", str(out), *extra]  # fmt: skip


@pytest.fixture
def batches(monkeypatch):
    """The batch_size of every run_particles call."""
    seen = []
    real = particles_module.run_particles

    def spy(*args, batch_size=16, **kwargs):
        seen.append(batch_size)
        return real(*args, batch_size=batch_size, **kwargs)

    monkeypatch.setattr(particles_module, "run_particles", spy)
    monkeypatch.setattr(compare_module, "run_particles", spy)  # eval runs them through compare
    return seen


def test_a_batch_too_big_for_the_free_memory_shrinks_and_says_so(ckpt, tmp_path, monkeypatch,
                                                                  capsys, batches):  # fmt: skip
    per_problem = 4 * memory.particle_bytes(load_trained(ckpt).reasoner("ema"))
    free = int(2.5 * per_problem / memory.BUDGET)  # room for 2 problems' particles, not 3
    monkeypatch.setattr(memory, "available_bytes", lambda device: free)
    capsys.readouterr()
    assert main(_smc(ckpt, tmp_path / "a", "--problems-per-batch", "16")) == 0
    notes = [line for line in capsys.readouterr().out.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and "--problems-per-batch 6 x 4 particles" in notes[0], notes
    assert "running 2 problems at a time" in notes[0] and batches == [2]


def test_particles_of_one_problem_that_cannot_fit_are_refused_in_one_line(ckpt, tmp_path,
                                                                          monkeypatch, capsys,
                                                                          batches):  # fmt: skip
    per_particle = memory.particle_bytes(load_trained(ckpt).reasoner("ema"))
    monkeypatch.setattr(memory, "available_bytes", lambda device: 3 * per_particle)
    capsys.readouterr()
    assert main(_smc(ckpt, tmp_path / "b")) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    assert "--particles 4" in err and "lower --particles (about 2 fit)" in err, err
    assert batches == [] and not (tmp_path / "b" / "results.json").exists()


def test_unknown_free_memory_checks_nothing(ckpt, tmp_path, monkeypatch, capsys, batches):
    monkeypatch.setattr(memory, "available_bytes", lambda device: None)
    capsys.readouterr()
    assert main(_smc(ckpt, tmp_path / "c", "--problems-per-batch", "4")) == 0
    assert "note:" not in capsys.readouterr().out and batches == [4]


def test_the_estimate_grows_with_the_state_and_the_free_memory_is_read():
    from rimppl.models.trm import TRMConfig
    from rimppl.training.reasoner import Reasoner

    small = Reasoner("trm", TRMConfig(vocab_size=6, seq_len=16, dim=16, puzzle_emb_len=1))
    wide = Reasoner("trm", TRMConfig(vocab_size=6, seq_len=16, dim=32, puzzle_emb_len=1))
    history = Reasoner("rimformer", TRMConfig(vocab_size=6, seq_len=16, dim=16, puzzle_emb_len=1))
    assert memory.particle_bytes(wide) == 2 * memory.particle_bytes(small)
    assert memory.particle_bytes(history) > memory.particle_bytes(small)
    assert memory.problems_that_fit(10, wanted=5, available=None) == 5
    assert memory.problems_that_fit(10, wanted=5, available=25) == 2  # 0.8 x 25 = 20 bytes
    if not os.path.exists("/proc/meminfo"):
        return  # not Linux: the CPU's free memory is unknown, and nothing is checked
    free = memory.available_bytes(torch.device("cpu"))
    with open("/proc/meminfo") as f:
        total = int(next(line for line in f if line.startswith("MemTotal:")).split()[1]) * 1024
    assert free is not None and 0 < free <= total
