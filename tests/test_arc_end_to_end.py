"""ARC end to end against oracles outside rimppl: the dihedral group written with numpy's
rot90 / flips (every augmentation and its inverse, at the canvas edge, 1x1 to 30x30, and the
inverse applied to each row's answer with that row's augmentation), malformed predictions, the
Kaggle challenges/solutions split and submission.json read back against the raw task files
with ``json``, the selection's counts against the raw files, atomic writes, and an eval that
never writes over a submission it did not make."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from rimppl import files
from rimppl.cli import main
from rimppl.tasks.arc import io
from rimppl.tasks.arc.build import ARCBuild
from rimppl.tasks.arc.dataset import AugmentedPuzzles
from rimppl.tasks.arc.encoding import EOS, PAD, decode, encode
from rimppl.tasks.arc.render import BLANK, render, unrender
from rimppl.tasks.arc.submission import write_submission
from rimppl.tasks.arc.task import ARCTask
from rimppl.tasks.arc.testset import make_test_split
from rimppl.tasks.arc.vote import pass_at_k, vote

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
EVALUATION = DATA / "arc-agi-1" / "data" / "evaluation"


def _need_data():
    if not EVALUATION.is_dir():
        pytest.skip(f"{EVALUATION} not found (the shared ARC copies are not here)")


def dihedral(g: np.ndarray, k: int) -> np.ndarray:
    """The reference's numbering, by hand (TRM's dataset/common.py)."""
    return [g, np.rot90(g, 1), np.rot90(g, 2), np.rot90(g, 3), np.fliplr(g), np.flipud(g), g.T,
            np.fliplr(np.rot90(g, 1))][k]  # fmt: skip


def augmented(g: np.ndarray, k: int, perm: np.ndarray) -> np.ndarray:
    return np.asarray(perm)[dihedral(g, k)].astype(np.uint8)


def _perm(rng) -> np.ndarray:
    return np.concatenate([[0], 1 + rng.permutation(9)])


EDGE_SHAPES = lambda s: sorted({(1, 1), (s, s), (1, s), (s, 1), (max(1, s - 1), s)})  # noqa: E731


@pytest.mark.parametrize("side", [1, 2, 10, 30])
def test_every_augmentation_round_trips_at_the_canvas_edge(side):
    """apply/render/encode agree with numpy's transform; unrender/decode undo it, for grids
    that fill the canvas (no EOS on that side), single rows and columns, and 1x1."""
    from rimppl.tasks.arc import augment

    rng = np.random.default_rng(side)
    for h, w in EDGE_SHAPES(side):
        g = rng.integers(0, 10, (h, w)).astype(np.uint8)
        board = np.full((1, side, side), BLANK, np.uint8)
        board[0, :h, :w] = g
        for k in range(8):
            perm = _perm(rng)
            want = augmented(g, k, perm)
            a = augment.apply(g, k, perm)
            assert a.shape == want.shape and (a == want).all(), (h, w, k)
            assert (augment.invert(want, k, perm) == g).all()
            tokens = render(board, np.array([[h, w]]), np.array([k]), perm[None], np.zeros((1, 2)))
            assert (tokens[0] == encode(want, side)).all()
            # the canvas holds exactly h*w colours and EOS only where the grid leaves room
            wh, ww = want.shape
            assert (tokens[0] >= 2).sum() == h * w
            assert (tokens[0] == EOS).sum() == ww * (wh < side) + wh * (ww < side)
            assert (decode(tokens[0]) == want).all()
            back, shape = unrender(tokens, np.array([k]), perm[None])
            assert tuple(shape[0]) == (h, w) and (back[0, :h, :w] == g).all()


def _g(rows) -> np.ndarray:
    return np.array(rows, dtype=np.uint8)


def _split_of(puzzles, num_aug, canvas):
    n = len(puzzles)
    build = ARCBuild(tuple(puzzles), ("s",) * n, (True,) * n, "s", {})
    groups = AugmentedPuzzles.of(build, num_aug=num_aug, seed=1)
    return make_test_split(build, groups, canvas=canvas)


def _score(split, predictions, q=None):
    info = split.info
    votes = vote(
        predictions, info["group"], info["dihedral"], info["perm"], q, len(info["answers"])
    )
    return votes, pass_at_k(votes, info["answers"], info["group_task"], ks=(1, 2))


def test_the_inverse_is_that_of_the_rows_own_augmentation():
    """Each row's answer, put into its frame by the numpy oracle, scores 1; the same answer
    put into the frame of another row's transform does not count for the row (a mismatch
    between a row and its augmentation would silently score 0, or count a wrong answer)."""
    answer = _g([[1, 2, 3], [4, 5, 0]])  # asymmetric: all 8 transforms differ
    p = io.Puzzle("p", (io.Pair(_g([[1, 0]]), _g([[0, 1]])),), (io.Pair(_g([[7]]), answer),), "-")
    split = _split_of([p], num_aug=40, canvas=6)
    k, perm = split.info["dihedral"], split.info["perm"]
    assert len(set(k.tolist())) == 8
    rows = [encode(augmented(answer, int(k[r]), perm[r]), 6) for r in range(len(split))]
    right = torch.as_tensor(np.stack(rows)).long()
    assert (right == split.labels).all()
    assert _score(split, right)[1]["pass@1"] == 1.0
    # every row predicts the answer in the frame of a transform other than its own (the
    # right colours): no row decodes to the answer
    other = (k + 1) % 8
    wrong = [encode(augmented(answer, int(other[r]), perm[r]), 6) for r in range(len(split))]
    votes, s = _score(split, torch.as_tensor(np.stack(wrong)).long())
    assert s["pass@2"] == 0.0 and all(not (g.shape == answer.shape and (g == answer).all())
                                      for g in votes.ranked(0))  # fmt: skip


def test_a_malformed_prediction_gives_a_defined_answer_never_a_wrong_shape_accepted():
    """Canvas 5, answer 2x3, identity augmentation: what each malformed row decodes to (the
    reference's crop), and whether it counts; none crashes."""
    answer = _g([[1, 2, 3], [4, 5, 6]])
    p = io.Puzzle("p", (io.Pair(_g([[1]]), _g([[2]])),), (io.Pair(_g([[7]]), answer),), "-")
    split = _split_of([p], num_aug=0, canvas=5)
    good = encode(answer, 5).reshape(5, 5)
    cases = {}
    cases["well formed"] = (good, (2, 3), True)
    no_boundary = good.copy()
    no_boundary[no_boundary == EOS] = PAD
    cases["no EOS at all"] = (no_boundary, (2, 3), True)  # the crop stops at PAD as well
    wide = good.copy()
    wide[:2, 3] = 2  # colour 0 where EOS belongs: a 2x4 grid
    cases["a colour column for the EOS column"] = (wide, (2, 4), False)
    tall = good.copy()
    tall[2, :3] = 3  # a third row of colours
    cases["a colour row for the EOS row"] = (tall, (3, 3), False)
    ragged = good.copy()
    ragged[1, 1] = EOS  # row 1 ends early: 1x3 or 2x1; the larger is 1x3
    cases["ragged"] = (ragged, (1, 3), False)
    cases["all PAD"] = (np.zeros((5, 5), np.int64), (0, 0), False)
    cases["EOS first"] = (np.ones((5, 5), np.int64), (0, 0), False)
    out_of_vocab = good.copy().astype(np.int64)
    out_of_vocab[0, 2] = 12  # not a token: ends row 0 like EOS
    cases["a token outside the vocabulary"] = (out_of_vocab, (2, 2), False)
    for name, (canvas, shape, counts) in cases.items():
        row = torch.as_tensor(canvas.reshape(1, -1)).long()
        assert decode(row[0]).shape == shape, name
        votes, s = _score(split, row)
        assert s["pass@1"] == float(counts), name
        if shape != (0, 0):
            (got,) = votes.ranked(0)
            assert got.shape == shape and got.dtype == np.uint8 and got.max() <= 9, name
        else:
            assert votes.ranked(0) == [], name


# ---------------------------------------------------------------- real files, json as oracle

MULTI = ["31d5ba1a", "3b4c2228", "6ea4a07e"]  # evaluation tasks with 2 test inputs, <= 8x8


def test_kaggle_split_pairs_each_solution_with_its_test_input_and_task(tmp_path):
    """Evaluation tasks with two test inputs, rewritten as a challenges file (test outputs
    removed, tasks in reverse order) and a solutions file (tasks in another order): the loader
    gives every test input the output the raw task file has for it."""
    _need_data()
    raw = {t: json.loads((EVALUATION / f"{t}.json").read_text()) for t in MULTI}
    challenges = {t: {"train": raw[t]["train"], "test": [{"input": p["input"]}
                                                         for p in raw[t]["test"]]}
                  for t in reversed(MULTI)}  # fmt: skip
    solutions = {t: [p["output"] for p in raw[t]["test"]] for t in sorted(MULTI, key=hash)}
    (tmp_path / "e_challenges.json").write_text(json.dumps(challenges))
    (tmp_path / "e_solutions.json").write_text(json.dumps(solutions))
    subset = io.load_challenges(tmp_path / "e_challenges.json")
    assert [p.id for p in subset.puzzles] == sorted(MULTI)
    for p in subset.puzzles:
        tests = raw[p.id]["test"]
        assert len(p.test) == len(tests) == 2
        assert tests[0]["output"] != tests[1]["output"]  # so an order swap would show
        for pair, want in zip(p.test, tests, strict=True):
            assert pair.input.tolist() == want["input"] and pair.output.tolist() == want["output"]
        assert [q.output.tolist() for q in p.train] == [q["output"] for q in raw[p.id]["train"]]


def test_submission_json_is_the_kaggle_layout_in_test_input_order(tmp_path):
    """A predictor that answers test input 0 right everywhere and test input 1 right in all
    rows but one (which gives input 0's answer): submission.json, read with json, holds for
    each task one entry per test input, in the raw file's order, attempt_1 the raw output,
    attempt_2 the runner-up, as lists of lists of ints 0-9."""
    _need_data()
    folder = tmp_path / "ev"
    folder.mkdir()
    for t in MULTI:
        shutil.copy(EVALUATION / f"{t}.json", folder)
    arc = ARCTask(subsets=(str(folder),), test_subset=str(folder), num_aug=3, canvas=8)
    split = arc.test_split()
    info = split.info
    raw = {t: json.loads((folder / f"{t}.json").read_text()) for t in info["task_ids"]}
    rows = []
    for r in range(len(split)):
        task, j = info["task_ids"][info["task"][r]], int(info["test_index"][r])
        tests = raw[task]["test"]
        first_row_of_input_1 = (
            j == 1 and info["dihedral"][r] == 0 and (info["perm"][r] == np.arange(10)).all()
        )
        grid = np.array(tests[0 if first_row_of_input_1 else j]["output"], dtype=np.uint8)
        rows.append(encode(augmented(grid, int(info["dihedral"][r]), info["perm"][r]), 8))
    (path,) = arc.report(split, torch.as_tensor(np.stack(rows)).long(), None, tmp_path / "out")
    sub = json.loads(path.read_text())
    assert sorted(sub) == sorted(MULTI)
    for task, entries in sub.items():
        tests = raw[task]["test"]
        assert isinstance(entries, list) and len(entries) == len(tests)
        for j, entry in enumerate(entries):
            assert set(entry) == {"attempt_1", "attempt_2"}
            for grid in entry.values():
                assert isinstance(grid, list) and all(isinstance(row, list) for row in grid)
                assert all(type(c) is int and 0 <= c <= 9 for row in grid for c in row)
                assert len({len(row) for row in grid}) == 1
            assert entry["attempt_1"] == tests[j]["output"]
            assert entry["attempt_2"] == (tests[0]["output"] if j == 1 else tests[j]["output"])


def _disk_dies_halfway(f, data):
    f.write(data[: len(data) // 2])
    raise OSError("simulated crash mid-write")


def test_a_crash_while_writing_a_submission_leaves_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "submission.json"
    old = {"t": [{"attempt_1": [[1]], "attempt_2": [[2]]}]}
    write_submission(old, path)
    new = {"t": [{"attempt_1": [[3] * 30] * 30, "attempt_2": [[4] * 30] * 30}]}
    monkeypatch.setattr(files, "_write_all", _disk_dies_halfway)
    with pytest.raises(OSError, match="simulated crash"):
        write_submission(new, path)
    assert json.loads(path.read_text()) == old
    assert [p.name for p in tmp_path.iterdir()] == ["submission.json"]  # no temporary left
    monkeypatch.undo()
    write_submission(new, path)
    assert json.loads(path.read_text()) == new


def _fit_count(folder: Path, size: int) -> tuple[int, int]:
    """(tasks, tasks whose every grid fits size x size) of a folder, by json alone."""
    fit = total = 0
    for f in folder.glob("*.json"):
        task = json.loads(f.read_text())
        grids = [g for p in task["train"] + task["test"] for g in (p["input"], p["output"])]
        fit += all(len(g) <= size and len(g[0]) <= size for g in grids)
        total += 1
    return total, fit


def test_the_tasks_left_out_for_size_are_counted_and_said():
    """arc-cpu's cut (canvas 10, max_tasks 5): the note names, per subset, the tasks kept,
    those with a grid over 10x10 and those cut by max_tasks, as counted from the raw files."""
    _need_data()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arc = ARCTask(data_root=str(DATA), canvas=10, max_tasks=5, num_aug=1)
        note = arc.data_note()
    parts = []
    for name, folder in (("training", "training"), ("evaluation", "evaluation")):
        total, fit = _fit_count(DATA / "arc-agi-1" / "data" / folder, 10)
        parts.append(f"{name} 5 of {total} ({total - fit} have a grid over 10x10, "
                     f"{fit - 5} cut by max_tasks=5)")  # fmt: skip
    assert note.startswith("tasks kept: " + ", ".join(parts) + ", concept 5 of 160 ("), note
    assert ARCTask(data_root=str(DATA), canvas=30, num_aug=1,
                   subsets=("evaluation",), test_subset="evaluation").data_note() == ""  # fmt: skip


def test_a_missing_solutions_file_or_key_names_where_it_belongs(tmp_path):
    task = {"train": [{"input": [[1]], "output": [[2]]}], "test": [{"input": [[3]]}]}
    (tmp_path / "x_challenges.json").write_text(json.dumps({"t1": task}))
    with pytest.raises(io.ARCFormatError) as err:
        io.load_challenges(tmp_path / "x_challenges.json")
    assert "task t1: test input 0 has no output" in str(err.value)
    assert "put its solutions file beside it as x_solutions.json" in str(err.value)
    (tmp_path / "plain.json").write_text(json.dumps({"t1": task}))
    with pytest.raises(io.ARCFormatError, match="name it <set>_challenges.json and put"):
        io.load_challenges(tmp_path / "plain.json")
    (tmp_path / "t2.json").write_text(json.dumps(task))
    with pytest.raises(io.ARCFormatError, match="add the output to the test pair in the file"):
        io.load_task_file(tmp_path / "t2.json")
    (tmp_path / "t3.json").write_text(json.dumps({"train": task["train"]}))
    with pytest.raises(io.ARCFormatError, match=r"t3.json: task t3: .* got no 'test' key"):
        io.load_task_file(tmp_path / "t3.json")


# ---------------------------------------------------------------- the command line


def _tiny_data(root: Path) -> list[str]:
    """A training and a test folder of 1-row tasks; one training task has a 5-wide grid, too
    large for the 4x4 canvas."""
    for sub, colours in (("train", (1, 2, 3)), ("test", (4, 5))):
        (root / sub).mkdir(parents=True)
        for c in colours:
            wide = [[c] * 5] if c == 3 else [[c, 0]]
            task = {"train": [{"input": wide, "output": [[0, c]]}],
                    "test": [{"input": [[c, 7]], "output": [[7, c]]}]}  # fmt: skip
            (root / sub / f"{sub}{c}.json").write_text(json.dumps(task))
    return [f"task.subsets={root / 'train'},{root / 'test'}", f"task.test_subset={root / 'test'}"]


def test_eval_never_writes_over_a_submission_it_did_not_make(tmp_path, capsys):
    sets = _tiny_data(tmp_path / "data")
    run = tmp_path / "run"
    assert main(["train", "--preset", "arc-cpu", "--out", str(run), "--set", "train_steps=1",
                 "eval_every=0", "dim=16", "heads=2", "task.num_aug=1", "task.canvas=4",
                 "threads=1", "progress=false", "bf16=false", *sets]) == 0  # fmt: skip
    header = capsys.readouterr().out
    assert (
        f"selection   tasks kept: {tmp_path / 'data' / 'train'} 2 of 3 (1 has a grid over 4x4), "
        in header
    )
    out = tmp_path / "mine"
    out.mkdir()
    theirs = '{"test4": [{"attempt_1": [[1]], "attempt_2": [[1]]}]}'
    (out / "submission.json").write_text(theirs)
    args = ["eval", "--checkpoint", str(run), "--no-progress", "--sup-steps", "1",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    want = f"{out / 'submission.json'} exists: pass --overwrite or another --out"
    assert err == f"rimppl eval: error: {want}", err
    assert (out / "submission.json").read_text() == theirs
    assert sorted(p.name for p in out.iterdir()) == [".rimppl.lock", "submission.json"]
    assert main([*args, "--overwrite"]) == 0
    assert "tasks kept: " in capsys.readouterr().out  # the eval header says it too
    assert sorted(json.loads((out / "submission.json").read_text())) == ["test4", "test5"]
