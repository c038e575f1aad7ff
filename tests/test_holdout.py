"""Held-out rows that training never saw: every generated Sudoku or Maze test split that
``rimppl eval`` can build (other sizes, seeds, blank counts, path lengths) shares no row, nor
a symmetric copy of one, with a run's training stream; checkpoints made before the rule keep
their stream and split and say so; the eval header names the split's provenance."""

import itertools
import json
from collections import Counter

import numpy as np
import pytest
import torch
from test_maze_generate import chi_square_z, enumerated_laws

from rimppl.checkpoint import load_checkpoint, save_checkpoint
from rimppl.cli import main
from rimppl.tasks import TASKS, TaskError
from rimppl.tasks import sudoku as sd
from rimppl.tasks.maze import generate as gen
from rimppl.tasks.maze.encoding import GOAL, START, WALL
from rimppl.tasks.sudoku.holdout import reserved, symmetry_hash
from rimppl.training.presets import PRESETS
from rimppl.training.trained import config_from_checkpoint
from rimppl.training.trainer import Trainer


def _cell_maps_4x4() -> np.ndarray:
    """All 128 cell maps of the 4x4 symmetry group (bands, rows in bands, stacks, columns in
    stacks, transpose), enumerated here independently of augment.py: (128, 16)."""
    pairs = list(itertools.permutations(range(2)))

    def lines(groups, within):
        return [g * 2 + within[g][i] for g in groups for i in range(2)]

    maps = set()
    for b, r0, r1, s, c0, c1 in itertools.product(pairs, repeat=6):
        rows, cols = lines(b, (r0, r1)), lines(s, (c0, c1))
        grid = np.array([[r * 4 + c for c in cols] for r in rows])
        maps |= {tuple(grid.ravel()), tuple(grid.T.ravel())}
    return np.array(sorted(maps))


MAPS_4X4 = _cell_maps_4x4()


def orbit_keys_4x4(puzzles) -> set[int]:
    """The exact symmetry class of each 4x4 puzzle (B, 16) digits: the least base-5 number
    over the 128 cell maps, digits relabelled by first appearance (the oracle)."""
    q = np.asarray(puzzles, dtype=np.int64)[:, MAPS_4X4]  # (B, 128, 16)
    onehot = q[..., None] == np.arange(1, 5)  # (B, 128, 16, 4)
    first = np.where(onehot.any(2), onehot.argmax(2), 99)  # (B, 128, 4)
    rank = np.argsort(np.argsort(first, -1), -1)  # digit -> its order of first appearance
    relabelled = np.where(q > 0, np.take_along_axis(rank, np.maximum(q - 1, 0), -1) + 1, 0)
    return set((relabelled @ 5 ** np.arange(15, -1, -1)).min(1).tolist())


def rows(tokens) -> set[tuple]:
    return {tuple(r) for r in torch.as_tensor(tokens).tolist()}


def test_the_symmetry_hash_is_one_value_per_symmetry_class():
    assert len(MAPS_4X4) == 128
    p, _ = sd.make_puzzles(600, 10, rng=0, spec=sd.SUDOKU_4, unique=True)
    h = symmetry_hash(p, sd.SUDOKU_4)
    by_class = {}
    for key, value in zip((orbit_keys_4x4(row[None]).pop() for row in p), h.tolist(), strict=True):
        by_class.setdefault(key, set()).add(value)
    assert all(len(v) == 1 for v in by_class.values())  # invariant on every class
    assert len(set(h.tolist())) >= 0.9 * len(by_class)  # and tells almost all classes apart
    for spec, blanks in ((sd.SUDOKU_6, 18), (sd.SUDOKU_9, 50)):
        p, _ = sd.make_puzzles(40, blanks, rng=1, spec=spec)
        for seed in range(4):
            moved = sd.augment(p, None, seed, spec)[0]
            assert (symmetry_hash(moved, spec) == symmetry_hash(p, spec)).all()
    share = reserved(sd.make_puzzles(2000, 10, rng=2, spec=sd.SUDOKU_4)[0], sd.SUDOKU_4)
    assert 0.15 < share.mean() < 0.35  # about one class in four is reserved


def _draws(task, seed, steps, batch):
    """Every row a stream gives for steps 1..steps, at the batch size and a smaller refill."""
    stream = task.stream(seed)
    out = [stream.draw(n, s).inputs for s in range(1, steps + 1) for n in (batch, 3)]
    return torch.cat(out)


@pytest.mark.parametrize(
    "preset, steps, splits",
    [
        ("tiny", None, [{}, {"test_size": 300}, {"num_blanks": 6}, {"test_seed": 5}]),
        pytest.param(
            "sudoku4-cpu",
            None,
            [{}, {"test_size": 2000}, {"test_size": 5000}, {"num_blanks": 8}, {"test_seed": 5}],
            marks=pytest.mark.slow,  # all 500 steps: about a minute
        ),
        ("sudoku4-cpu", 10, [{}, {"num_blanks": 8, "test_size": 64}]),
    ],
)
def test_no_test_split_eval_can_build_shares_a_puzzle_or_its_class_with_training(
    preset, steps, splits
):
    config = PRESETS.build(preset)
    task = config.build_task()
    drawn = _draws(task, config.seed, steps or config.train_steps, config.batch_size)
    digits = sd.as_digits(sd.decode(drawn, sd.SUDOKU_4), sd.SUDOKU_4)
    trained_rows, trained_classes = rows(drawn), orbit_keys_4x4(digits)
    own = task.test_split()
    for change in splits:
        split = TASKS.build("sudoku", **{**config.task_options, **change}).test_split()
        assert not rows(split.inputs) & trained_rows
        test_digits = sd.as_digits(sd.decode(split.inputs, sd.SUDOKU_4), sd.SUDOKU_4)
        assert not orbit_keys_4x4(test_digits) & trained_classes  # no symmetric copy either
        if set(change) <= {"test_size"}:  # the run's own split is the start of a larger one
            assert torch.equal(split.inputs[: len(own)], own.inputs)


def test_checkpoints_made_before_the_rule_keep_their_stream_and_split():
    """holdout=1 is what older runs drew: their own split was excluded and nothing else, so a
    larger split then does share puzzles with the stream (what the new rule prevents)."""
    options = dict(PRESETS.build("tiny").task_options, holdout=1)
    old = TASKS.build("sudoku", **options)
    drawn = rows(_draws(old, 0, 30, 8))
    assert not rows(old.test_split().inputs) & drawn
    assert rows(TASKS.build("sudoku", **{**options, "test_size": 1000}).test_split().inputs) & drawn
    state = {"format": "rimppl-train-2", "config": json.dumps(PRESETS.build("tiny").to_dict())}
    assert config_from_checkpoint(state, "x").task_options["holdout"] == 1
    new = config_from_checkpoint({**state, "format": "rimppl-train-3"}, "x")
    assert "holdout" not in new.task_options and new.build_task().options.holdout == 2


def test_the_tiny_runs_actual_draws_are_all_train_side():
    config = PRESETS.build("tiny")
    trainer = Trainer(config)
    seen = []
    inner = trainer.stream

    class Recording:
        def draw(self, n, step, rank=0):
            batch = inner.draw(n, step, rank)
            seen.append(batch.inputs)
            return batch

    trainer.stream = Recording()
    trainer.fit()
    drawn = torch.cat(seen)
    assert len(drawn) >= config.batch_size  # the first batch, then refills of halted rows
    digits = sd.as_digits(sd.decode(drawn, sd.SUDOKU_4), sd.SUDOKU_4)
    assert not reserved(digits, sd.SUDOKU_4).any()
    big = TASKS.build("sudoku", **{**config.task_options, "test_size": 200}).test_split()
    assert not rows(big.inputs) & rows(drawn)


def _layout_orbits(tokens, size) -> set[bytes]:
    """Every wall layout of the rows and of their 8 turned and mirrored copies (numpy)."""
    walls = (np.asarray(tokens) == WALL).reshape(-1, size, size)
    out = set()
    for k in range(4):
        for grid in (np.rot90(walls, k, (1, 2)), np.rot90(walls, k, (1, 2))[:, :, ::-1]):
            out |= {g.tobytes() for g in np.ascontiguousarray(grid)}
    return out


def test_maze_test_splits_of_other_sizes_and_options_share_no_layout_with_training():
    base = dict(size=4, min_path=6, train_size=100, test_size=20, cache=False)
    others = [{"test_size": 100}, {"min_path": 5, "test_size": 60}, {"data_seed": 1}]
    for holdout in (2, 1):
        task = TASKS.build("maze", **base, holdout=holdout, augment=True)
        trained = _layout_orbits(_draws(task, 0, 60, 16), 4)
        shared = 0
        for change in others:
            split = TASKS.build("maze", **{**base, **change, "holdout": holdout}).test_split()
            shared += len(trained & _layout_orbits(split.inputs, 4))
        if holdout == 2:
            assert shared == 0
        else:
            assert shared > 0  # before the rule: 4x4 layouts repeat across splits


@pytest.mark.parametrize("split, walls", [("train", 3), ("test", 4)])
def test_the_held_out_maze_sampler_draws_the_exact_law_of_its_wall_parity(split, walls):
    target, _ = enumerated_laws(3, 0)
    law = {k: p for k, p in target.items() if len(k[0]) == walls}
    total = sum(law.values())
    law = {k: p / total for k, p in law.items()}
    counts, n = Counter(), 0
    for i in range(6):
        x, _, _, _ = gen.sample_chunk(3, 0, 0, split, i, holdout=True)
        for row in x:
            where = tuple(np.nonzero(row == WALL)[0].tolist())
            counts[where, int(np.argmax(row == START)), int(np.argmax(row == GOAL))] += 1
        n += len(x)
    assert n > 3000 and set(counts) <= set(law)
    assert abs(chi_square_z(counts, law, n)) < 4


def test_a_maze_size_with_one_wall_count_cannot_be_split():
    with pytest.raises(TaskError, match="every 2x2 maze has 2 walls"):
        gen.generate_split(2, 0, 1, split="train", holdout=True)
    assert len(gen.generate_split(2, 0, 4, split="test", holdout=True)) == 4


def test_the_eval_header_says_where_the_split_comes_from(tmp_path, capsys):
    out = tmp_path / "run"
    train = ["train", "--preset", "tiny", "--out", str(out), "--set", "train_steps=2"]
    assert main([*train, "eval_every=0", "checkpoint_every=2"]) == 0
    ckpt = str(out / "checkpoint.safetensors")

    def header(*extra):
        capsys.readouterr()
        args = ["eval", "--checkpoint", ckpt, "--no-progress", "--overwrite", *extra]
        assert main([*args, "--out", str(tmp_path / "ev")]) == 0
        return [x for x in capsys.readouterr().out.splitlines() if "held-out split:" in x][0]

    assert "reserved puzzles (holdout rule 2), the run's own split" in header()
    line = header("--test-size", "40")
    assert "not the run's own split (test_size 16 -> 40)" in line and "WARNING" not in line
    assert "can be drawn by the run's training stream" in line
    state, meta = load_checkpoint(ckpt)
    old = {"format": "rimppl-train-2"}  # a checkpoint made before the rule says so twice
    save_checkpoint(ckpt, {**state, **old}, {**meta, **old})
    assert "holdout=1, before the rule), the run's own split" in header()
    line = header("--test-size", "40")
    assert line.startswith("  held-out split: WARNING") and "only its own 16-row split" in line
    csv = tmp_path / "test.csv"
    split = TASKS.build("sudoku", grid="4x4", num_blanks=4, test_size=5).test_split()
    text = ["source,question,answer,rating"] + [
        f"t,{sd.format_grid(q, sd.SUDOKU_4)},{sd.format_grid(a, sd.SUDOKU_4)},0"
        for q, a in zip(
            sd.as_digits(sd.decode(split.inputs, sd.SUDOKU_4), sd.SUDOKU_4),
            sd.as_digits(sd.decode(split.labels, sd.SUDOKU_4), sd.SUDOKU_4),
            strict=True,
        )
    ]
    csv.write_text("\n".join(text) + "\n")
    line = header("--set", f"task.test_path={csv}")
    assert f"WARNING: from the file {csv}, not the run's own split" in line
