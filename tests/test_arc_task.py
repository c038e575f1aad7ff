"""ARCTask on the real data: the reference compositions and their refusals, CPU cuts, the
protocol (meta, stream, test split, score, report), and a stream that is deterministic and
never yields a held-out test output (every drawn row, decoded and un-augmented by the
per-grid path, is one of its own puzzle's training pairs)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from rimppl.tasks import TASKS
from rimppl.tasks.arc import augment, build
from rimppl.tasks.arc.build import ARCLeakError, compose, load_subset
from rimppl.tasks.arc.encoding import COLOUR_OFFSET, EOS, PAD, encode
from rimppl.tasks.arc.submission import score_submission
from rimppl.tasks.arc.task import ARCTask
from rimppl.tasks.base import TaskError

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SMALL = dict(canvas=10, num_aug=8, max_tasks=25)  # a CPU cut: tasks whose grids fit 10x10


def _need_data():
    if not (DATA / "arc-agi-1").is_dir():
        pytest.skip(f"{DATA / 'arc-agi-1'} not found (the shared ARC copies are not here)")


@pytest.fixture(scope="module")
def subsets():
    _need_data()
    return {name: load_subset(name, DATA) for name in build.SUBSETS}


@pytest.fixture(scope="module")
def small():
    _need_data()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        task = TASKS.build("arc", data_root=str(DATA), **SMALL)
        task.training_set  # noqa: B018 - build everything once
        task.test_split()
    return task


# ---------------------------------------------------------------- compositions


def test_reference_compositions(subsets):
    with pytest.warns(UserWarning, match=r"training/40853293 = 070dd51e"):
        arc1 = compose([subsets[n] for n in ("training", "evaluation", "concept")], "evaluation")
    assert arc1.counts() == {
        "training": (400, 1302, 416),
        "evaluation": (400, 1363, 419),
        "concept": (160, 427, 480),
    }
    assert len(arc1.excluded) == 1  # the one test pair ARC-AGI-1 repeats across subsets
    # training data: demonstrations of all, test pairs of non-test subsets, less that pair
    assert sum(len(arc1.training_pairs(i)) for i in range(len(arc1.puzzles))) == (
        1302 + 416 + 1363 + 427 + 480 - 1
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        arc2 = compose([subsets[n] for n in ("training2", "evaluation2", "concept")], "evaluation2")
    assert arc2.counts()["evaluation2"] == (120, 359, 167) and not arc2.excluded
    with pytest.raises(ARCLeakError, match=r"task\(s\) equal|equal a held-out"):
        compose([subsets[n] for n in ("training", "evaluation")], "evaluation", leaks="error")
    with pytest.warns(UserWarning, match="kept"):
        kept = compose([subsets[n] for n in ("training", "evaluation")], "evaluation", leaks="keep")
    assert not kept.excluded


def test_mixing_versions_is_refused_with_the_ids(subsets):
    with pytest.raises(ARCLeakError) as err:
        compose([subsets[n] for n in ("training2", "evaluation")], "evaluation")
    assert "376 test task(s)" in str(err.value) and "'00576224'" in str(err.value)
    with pytest.raises(ARCLeakError) as err:
        compose([subsets[n] for n in ("training2", "evaluation", "evaluation2")], "evaluation2")
    assert "6 test task(s)" in str(err.value)
    for tid in ("0934a4d8", "136b0064", "16b78196", "981571dc", "aa4ec2a5", "da515329"):
        assert tid in str(err.value)
    with pytest.warns(UserWarning, match="391 ARC task id"):  # trained twice, no leak
        compose([subsets[n] for n in ("training", "training2", "evaluation2")], "evaluation2")


def test_cpu_cuts_are_deterministic_and_fit(subsets):
    names = ("training", "evaluation", "concept")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cut = compose([subsets[n] for n in names], "evaluation", max_size=10)
        again = compose([subsets[n] for n in names], "evaluation", max_size=10, max_tasks=30)
        same = compose([subsets[n] for n in names], "evaluation", max_size=10, max_tasks=30)
    assert all(max(g.shape) <= 10 for p in cut.puzzles for g in p.grids())
    whole = {n: sum(build.fits(p, 10) for p in subsets[n].puzzles) for n in names}
    assert {n: c[0] for n, c in cut.counts().items()} == whole
    assert cut.dropped == {n: len(subsets[n]) - whole[n] for n in names}
    assert [p.id for p in again.puzzles] == [p.id for p in same.puzzles]
    assert all(c[0] == 30 for c in again.counts().values())
    assert {p.id for p in again.puzzles} < {p.id for p in cut.puzzles}
    concept = [p.id for p, s in zip(again.puzzles, again.subset_of, strict=True) if s == "concept"]
    assert len({c.rstrip("0123456789") for c in concept}) > 5  # hash order, not alphabetical


# ---------------------------------------------------------------- the task protocol


def test_meta_and_identifiers(small):
    meta = small.meta
    assert (meta.vocab_size, meta.seq_len, meta.ignore_label) == (12, 100, PAD)
    sizes = small.groups.sizes
    assert meta.num_puzzle_identifiers == 1 + int(sizes.sum())
    assert (sizes <= SMALL["num_aug"] + 1).all() and (sizes >= 2).all()
    assert len(small.build.puzzles) == 75 and not small.has_verifier
    with pytest.raises(TaskError, match="no verifier"):
        small.verify(torch.zeros(1, 100), torch.zeros(1, 100))
    assert small.options_dict()["canvas"] == 10


def test_stream_is_deterministic(small):
    s = small.stream(seed=3)
    a, b = s.draw(64, step=5), s.draw(64, step=5)
    assert all((x == y).all() for x, y in zip(a, b, strict=True))
    assert not (a.inputs == s.draw(64, step=6).inputs).all()
    assert not (a.inputs == s.draw(64, step=5, rank=1).inputs).all()
    assert not (a.inputs == small.stream(seed=4).draw(64, step=5).inputs).all()
    for t in a:
        assert t.dtype == torch.long
    assert a.inputs.shape == (64, 100) and a.puzzle_ids.shape == (64,)
    assert (
        int(a.puzzle_ids.min()) >= 1 and int(a.puzzle_ids.max()) < small.meta.num_puzzle_identifiers
    )
    assert int(a.inputs.max()) < 12 and int(a.labels.max()) < 12


def _decode_translated(row, side):
    """The grid of a row placed anywhere: from its first colour cell to its EOS border."""
    board = row.reshape(side, side)
    colour = board >= COLOUR_OFFSET
    rows, cols = np.nonzero(colour)
    r0, c0, r1, c1 = rows.min(), cols.min(), rows.max() + 1, cols.max() + 1
    assert colour[r0:r1, c0:c1].all()
    if r1 < side:
        assert (board[r1, c0:c1] == EOS).all()
    if c1 < side:
        assert (board[r0:r1, c1] == EOS).all()
    assert ((board == PAD) | (board == EOS) | colour).all()
    return (board[r0:r1, c0:c1] - COLOUR_OFFSET).astype(np.uint8), (int(r0), int(c0))


def _key(a, b):
    a, b = a.astype(np.uint8), b.astype(np.uint8)
    return a.shape, a.tobytes(), b.shape, b.tobytes()


def test_stream_never_yields_a_held_out_test_output(small):
    b, groups = small.build, small.groups
    held = {_key(t.input, t.output) for i in b.test_indices for t in b.puzzles[i].test}
    own = {i: {_key(p.input, p.output) for p in b.training_pairs(i)} for i in range(len(b.puzzles))}
    stream, shifted, seen = small.stream(seed=0), 0, set()
    for step in range(20):
        batch = stream.draw(128, step=step)
        for x, y, pid in zip(
            batch.inputs.numpy(), batch.labels.numpy(), batch.puzzle_ids.numpy(), strict=True
        ):
            g = int(pid) - 1
            k, perm, puzzle = int(groups.k[g]), groups.perm[g], int(groups.puzzle[g])
            (gx, ox), (gy, oy) = _decode_translated(x, 10), _decode_translated(y, 10)
            assert ox == oy  # input and output share the offset
            shifted += ox != (0, 0)
            pair = _key(augment.invert(gx, k, perm), augment.invert(gy, k, perm))
            assert pair in own[puzzle] and pair not in held
            seen.add(puzzle)
    assert shifted > 0 and len(seen) > 40  # translation on, and most puzzles visited


def test_training_rows_are_the_fixed_augmented_set(small):
    ds, groups = small.training_set, small.groups
    b = small.build
    per_puzzle = [len(b.training_pairs(i)) for i in range(len(b.puzzles))]
    assert len(ds) == int((np.array(per_puzzle) * groups.sizes).sum())
    rows = ds.rows(np.arange(len(ds)))
    # one example of every augmented puzzle sits at (0, 0); the identity copy of it is the
    # raw pair
    first = ds.row_start[:-1]
    for p in range(len(b.puzzles)):
        g = groups.start[p] + np.arange(groups.sizes[p])
        anchor = augment.anchors(ds.seed, g, np.full(len(g), per_puzzle[p]))
        r = first[p] + (g - groups.start[p]) * per_puzzle[p] + anchor
        assert (rows.inputs[r, 0] >= COLOUR_OFFSET).all()
        assert (rows.puzzle_ids[r].numpy() == g + 1).all()
        pair = b.training_pairs(p)[anchor[0]]
        assert (rows.inputs[r[0]].numpy() == encode(pair.input, 10)).all()
        assert (rows.labels[r[0]].numpy() == encode(pair.output, 10)).all()
    # a drawn row is one of these rows
    drawn = small.stream(seed=1).draw(32, step=0)
    table = {
        bytes(x.numpy().astype(np.uint8)) + bytes(y.numpy().astype(np.uint8))
        for x, y in zip(rows.inputs, rows.labels, strict=True)
    }
    assert all(
        bytes(x.numpy().astype(np.uint8)) + bytes(y.numpy().astype(np.uint8)) in table
        for x, y in zip(drawn.inputs, drawn.labels, strict=True)
    )
    with pytest.raises(IndexError):
        ds.rows(np.array([len(ds)]))


def test_test_split_holds_every_test_input_under_every_augmentation(small):
    split, b, groups = small.test_split(), small.build, small.groups
    tests = b.test_indices
    assert len(split) == sum(len(b.puzzles[i].test) * groups.sizes[i] for i in tests)
    info = split.info
    assert info["task_ids"] == [b.puzzles[i].id for i in tests]
    for r in range(0, len(split), 7):
        p = tests[info["task"][r]]
        t = b.puzzles[p].test[info["test_index"][r]]
        k, perm = int(info["dihedral"][r]), info["perm"][r]
        assert (split.inputs[r].numpy() == encode(augment.apply(t.input, k, perm), 10)).all()
        assert (split.labels[r].numpy() == encode(augment.apply(t.output, k, perm), 10)).all()
        g = int(split.puzzle_ids[r]) - 1  # the identifier its demonstrations train
        assert groups.puzzle[g] == p and groups.k[g] == k and (groups.perm[g] == perm).all()


def test_score_and_report(small, tmp_path):
    split = small.test_split()
    scores = small.score(split, split.labels, torch.randn(len(split)))
    assert set(scores) == {
        "pass@1",
        "pass@2",
        "pass@5",
        "pass@10",
        "all_pass@1",
        "all_pass@2",
        "output_pass@1",
        "output_pass@2",
        "cell",
    }
    assert all(v == 1.0 for v in scores.values()) and small.headline == "pass@2"
    # half the tasks answered with their first demonstration output: a partial score
    info, b = split.info, small.build
    wrong = split.labels.clone()
    for r in range(len(split)):
        p = b.test_indices[info["task"][r]]
        if p % 2:
            demo = b.puzzles[p].train[0].output
            wrong[r] = torch.as_tensor(
                encode(augment.apply(demo, int(info["dihedral"][r]), info["perm"][r]), 10)
            )
    partial = small.score(split, wrong, None)
    assert 0 < partial["pass@2"] < 1 and partial["cell"] < 1
    (path,) = small.report(split, wrong, None, tmp_path / "out")
    assert path == tmp_path / "out" / "submission.json"
    sub = json.loads(path.read_text())
    assert list(sub) == info["task_ids"]
    assert score_submission(path, small.solutions())["pass@2"] == pytest.approx(partial["pass@2"])
    with pytest.raises(TaskError, match="must match"):
        small.score(split, split.labels[:3], None)


def test_options_are_checked_and_parsed_from_strings(tmp_path, monkeypatch):
    with pytest.raises(TaskError, match="version"):
        ARCTask(version="arc3")
    with pytest.raises(TaskError, match="canvas"):
        ARCTask(canvas=31)
    with pytest.raises(TaskError, match="max_size"):
        ARCTask(canvas=10, max_size=12)
    with pytest.raises(TaskError, match="num_aug"):
        ARCTask(num_aug=-1)
    with pytest.raises(TaskError, match="leaks"):
        ARCTask(leaks="ignore")
    with pytest.raises(TaskError, match="test_subset 'evaluation' must be one of"):
        ARCTask(subsets="training,concept")
    task = TASKS.build("arc", subsets="training,concept", test_subset="concept", num_aug="4",
                       translate="false")  # fmt: skip
    assert task.options.subsets == ("training", "concept") and task.options.num_aug == 4
    assert task.options.translate is False
    monkeypatch.setattr(build, "default_data_root", lambda: None)
    with pytest.raises(TaskError, match="pass data_root=PATH"):
        ARCTask(num_aug=1).meta  # noqa: B018


def test_a_test_subset_without_solutions_reports_but_does_not_score(tmp_path):
    task = {"train": [{"input": [[1, 2]], "output": [[2, 1]]}], "test": [{"input": [[3, 4]]}]}
    (tmp_path / "c_challenges.json").write_text(json.dumps({"q1": task}))
    train = tmp_path / "train"
    train.mkdir()
    (train / "t1.json").write_text(
        json.dumps({**task, "test": [{"input": [[5]], "output": [[6]]}]})
    )
    arc = ARCTask(subsets=(str(train), str(tmp_path / "c_challenges.json")),
                  test_subset=str(tmp_path / "c_challenges.json"), num_aug=2, canvas=4)  # fmt: skip
    split = arc.test_split()
    assert (split.labels == PAD).all()
    with pytest.raises(TaskError, match="no solutions file"):
        arc.score(split, split.labels, None)
    answer, info = np.array([[4, 3]], np.uint8), split.info
    pred = torch.stack([torch.as_tensor(encode(augment.apply(answer, int(k), p), 4))
                        for k, p in zip(info["dihedral"], info["perm"], strict=True)])  # fmt: skip
    (path,) = arc.report(split, pred, None, tmp_path)
    assert json.loads(path.read_text()) == {"q1": [{"attempt_1": [[4, 3]], "attempt_2": [[4, 3]]}]}


def test_augmentations_are_fixed_by_aug_seed_and_test_aug_cuts_the_split(small):
    _need_data()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        same = ARCTask(data_root=str(DATA), **SMALL)
        other = ARCTask(data_root=str(DATA), aug_seed=1, **SMALL)
        cut = ARCTask(data_root=str(DATA), test_aug=3, **SMALL)
    g, h, o = small.groups, same.groups, other.groups
    assert (g.k == h.k).all() and (g.perm == h.perm).all() and (g.start == h.start).all()
    assert len(o.k) != len(g.k) or not ((g.k == o.k).all() and (g.perm == o.perm).all())
    a, b = small.stream(0).draw(16, step=2), same.stream(0).draw(16, step=2)
    assert (a.inputs == b.inputs).all() and (a.puzzle_ids == b.puzzle_ids).all()
    split, short = small.test_split(), cut.test_split()
    tests = small.build.test_indices
    assert len(short) == sum(len(small.build.puzzles[i].test) * 3 for i in tests)
    keep = np.isin(split.puzzle_ids.numpy(), short.puzzle_ids.numpy())
    assert (split.inputs[torch.as_tensor(keep)] == short.inputs).all()
    assert cut.score(short, short.labels, None)["pass@1"] == 1.0
