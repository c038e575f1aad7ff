"""Tasks as a layer: the training stack runs any task through the protocol alone, and puzzle
identifiers flow from the task's stream through the ACT carry into the sparse puzzle
embedding (updated on the batch's rows only) and into evaluation."""

import ast
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
import torch

from rimppl.tasks import TASKS
from rimppl.tasks.base import Batch, Split, Task, TaskMeta
from rimppl.training.presets import PRESETS
from rimppl.training.trainer import Trainer

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


@dataclass(frozen=True)
class ShiftOptions:
    identifiers: int = 6
    test_size: int = 12


class ShiftTask(Task):
    """label = (input + puzzle id) mod V: unlearnable without the puzzle embedding."""

    name = "shift"
    Options = ShiftOptions

    @property
    def meta(self):
        return TaskMeta(vocab_size=5, seq_len=4, num_puzzle_identifiers=self.options.identifiers)

    def _rows(self, rng, n):
        x = torch.as_tensor(rng.integers(0, 5, (n, 4)))
        ids = torch.as_tensor(rng.integers(1, self.options.identifiers, n))
        return Batch(x, (x + ids[:, None]) % 5, ids)

    def stream(self, seed):
        task = self

        class _S:
            def draw(self, n, step, rank=0):
                return task._rows(np.random.default_rng([seed, step, rank]), n)

        return _S()

    def test_split(self):
        b = self._rows(np.random.default_rng(99), self.options.test_size)
        return Split("test", *b)

    def score(self, split, predictions, q_halt=None):
        return {"exact": (predictions == split.labels).all(-1).double().mean().item()}


@pytest.fixture
def shift_task():
    TASKS.register("shift", ShiftTask)
    yield
    TASKS._entries.pop("shift")


def _config(task, **kw):
    base = PRESETS.build("tiny")
    return replace(base, task=task, task_options={}, sparse_puzzle_emb=True, ema_rate=0.0,
                   warmup=0, emb_lr=0.1, emb_weight_decay=0.0, **kw)  # fmt: skip


def test_identifiers_reach_the_embedding_and_only_batch_rows_move(shift_task):
    tr = Trainer(_config("shift", batch_size=4))
    emb = tr.model.trm.puzzle_emb.weight
    before = emb.detach().clone()
    tr.train_step()
    ids = tr.carry.puzzle_ids
    drawn = tr.stream.draw(4, 1).puzzle_ids
    assert torch.equal(ids, drawn)  # the refill carried the stream's identifiers
    moved = (emb.detach() != before).any(-1)
    assert moved[ids].all() and not moved[[i for i in range(6) if i not in ids.tolist()]].any()
    if len(set(ids.tolist())) > 1:
        a, b = sorted(set(ids.tolist()))[:2]
        assert not torch.equal(emb[a], emb[b])  # different puzzles, different embeddings


def test_evaluation_passes_the_splits_identifiers(shift_task, monkeypatch):
    tr = Trainer(_config("shift"))
    seen = []
    real = tr.model.trm.embed

    def spy(tokens, puzzle_ids):
        seen.append(puzzle_ids.clone())
        return real(tokens, puzzle_ids)

    monkeypatch.setattr(tr.model.trm, "embed", spy)
    res = tr.evaluate(sup_steps=1)
    assert torch.equal(torch.cat(seen), tr.test.puzzle_ids) and res["metrics"] == ["exact"]


def test_the_embedding_learns_what_only_the_identifier_tells(shift_task, monkeypatch):
    # 150 steps sat on a knife edge (1 of 12 rows right on this machine, above 0.2 on another);
    # at 300 steps seeds 0-3 reach 0.75-1.0 with the identifier and stay at 0.0 without it
    cfg = _config("shift", batch_size=32, train_steps=300, lr=3e-3, max_sup_steps=2,
                  exploration_prob=0.0)  # fmt: skip
    learned = Trainer(cfg).fit()["eval"]["exact"][-1]
    # control: the same run with every identifier hidden (all rows get id 0)
    blind = Trainer(cfg)
    real = blind.model.trm.embed
    monkeypatch.setattr(blind.model.trm, "embed", lambda t, ids: real(t, torch.zeros_like(ids)))
    hidden = blind.fit()["eval"]["exact"][-1]
    # without the identifier a row is right by chance, (1/5)^4 of the time
    assert learned > 0.2 and hidden < 0.05, (learned, hidden)


def test_training_imports_no_particular_task():
    for path in (ROOT / "rimppl" / "training").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for name in names:
                assert not name.startswith("rimppl.tasks.") or name == "rimppl.tasks.base", (
                    f"{path.name} imports {name}"
                )


def test_maze_trains_and_scores_through_the_protocol(tmp_path):
    cfg = replace(PRESETS.build("tiny"), task="maze",
                  task_options={"size": 6, "min_path": 4, "train_size": 32, "test_size": 8,
                                "cache": False},
                  train_steps=2, eval_every=0)  # fmt: skip
    summary = Trainer(cfg, tmp_path / "maze").fit()
    assert {"exact", "valid_optimal", "valid"} <= set(summary["eval"]["metrics"])


@pytest.mark.skipif(not (DATA / "arc-agi-1").exists(), reason=f"{DATA / 'arc-agi-1'} absent")
def test_arc_trains_and_writes_a_submission(tmp_path, capsys):
    from rimppl.cli import main

    out = tmp_path / "arc"
    code = main(["train", "--preset", "arc-cpu", "--out", str(out), "--set", "train_steps=2",
                 "eval_every=0", "dim=16", "heads=2", "task.num_aug=1", "task.max_tasks=8",
                 "eval_batch_size=64", "threads=1", "progress=false"])  # fmt: skip
    assert code == 0
    code = main(["eval", "--checkpoint", str(out / "checkpoint.safetensors"), "--no-progress",
                 "--sup-steps", "1"])  # fmt: skip
    assert code == 0
    assert (out / "eval-step2" / "submission.json").exists()
    capsys.readouterr()  # ARC's held-out rows are its test tasks: a count is refused, by name
    code = main(["eval", "--checkpoint", str(out / "checkpoint.safetensors"), "--test-size", "4",
                 "--out", str(tmp_path / "ev")])  # fmt: skip
    assert code == 2 and "--test-size: task 'arc'" in capsys.readouterr().err
