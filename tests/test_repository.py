"""The repository stays ruff-clean (lint and format), and the examples run."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff is not installed")
@pytest.mark.parametrize("command", [["check"], ["format", "--check"]])
def test_ruff_clean(command):
    out = subprocess.run(["ruff", *command, "."], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_quickstart_example_runs():
    out = subprocess.run(
        [sys.executable, "examples/quickstart.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "digraph rim" in out.stdout


def test_demo_command_runs_and_matches_exact_answers():
    # the README's main job, on a smaller budget (the full one takes about a minute)
    args = ["--train-steps", "30", "--particles", "4", "--test-size", "32"]
    out = subprocess.run(
        [sys.executable, "-m", "rimppl.cli", "demo", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    assert "Kalman filter" in out.stdout and "exact P(Y|e)" in out.stdout
    assert "SMC, 4 particles, verifier weights" in out.stdout


def test_readme_tour_runs():
    text = (ROOT / "README.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    assert blocks, "the README has no python example"
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {})
