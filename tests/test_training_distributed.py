"""Two CPU ranks under torchrun train exactly what one process trains on the same global batch."""

from __future__ import annotations

import os
import subprocess
import sys

import torch

from rimppl.checkpoint import load_checkpoint
from rimppl.cli import main
from rimppl.training.metrics import read_records

# AdamW, not AdamATan2: atan2(m, sqrt(v)) is scale-free, so on weights whose gradient is ~0 it
# turns float summation-order noise into a full-size step; AdamW's eps damps that.
SETTINGS = ["train_steps=5", "eval_every=5", "checkpoint_every=5", "batch_size=8",
            "exploration_prob=0.5", "optimizer=adamw"]  # fmt: skip


def test_two_gloo_ranks_match_one_process(tmp_path):
    single, double = tmp_path / "one", tmp_path / "two"
    main(["train", "--preset", "tiny", "--out", str(single), "--set", *SETTINGS])
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RANK", "WORLD_SIZE"))}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node",
           "2", "-m", "rimppl.cli", "train", "--preset", "tiny", "--out", str(double),
           "--set", *SETTINGS]  # fmt: skip
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    one, _ = load_checkpoint(single / "checkpoint.safetensors")
    two, _ = load_checkpoint(double / "checkpoint.safetensors")
    assert one["step"] == two["step"] == 5
    # same rows on both sides: the carried puzzles and ACT state of the whole batch agree
    for name in ("inputs", "labels", "steps", "min_steps", "halted"):
        assert torch.equal(one["carry"][name], two["carry"][name]), name
    losses = [
        [r["loss"] for r in read_records(d / "metrics.jsonl") if r["kind"] == "train"]
        for d in (single, double)
    ]
    assert len(losses[0]) == 5 and torch.allclose(
        torch.tensor(losses[0]), torch.tensor(losses[1]), atol=1e-5
    )
    # Parameters agree to float summation order; Adam's normalised first steps turn that
    # rounding into visible differences only on the rare weights whose gradient is ~0.
    for name, p in one["model"].items():
        diff = (p - two["model"][name]).abs()
        assert diff.mean() < 1e-5 and (diff > 1e-5).float().mean() < 1e-3, name
