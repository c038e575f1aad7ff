"""The ARC vote and its scores: a perfect predictor under random augmentations, majority and
q_halt tie-breaks, both aggregations by hand, a plain-Python vote as the oracle for random
predictions, and submission.json scored against the solutions."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rimppl.tasks.arc import augment
from rimppl.tasks.arc.build import ARCBuild
from rimppl.tasks.arc.dataset import AugmentedPuzzles
from rimppl.tasks.arc.encoding import PAD, decode, encode
from rimppl.tasks.arc.io import ARCFormatError, Pair, Puzzle
from rimppl.tasks.arc.submission import make_submission, score_submission
from rimppl.tasks.arc.testset import make_test_split
from rimppl.tasks.arc.vote import pass_at_k, vote
from rimppl.tasks.base import TaskError

S = 8


def _g(rows):
    return np.array(rows, dtype=np.uint8)


def _puzzle(task_id, tests, rng):
    demo = Pair(
        rng.integers(0, 10, (2, 3)).astype(np.uint8), rng.integers(0, 10, (3, 2)).astype(np.uint8)
    )
    return Puzzle(task_id, (demo,), tuple(tests), "-")


def _random_puzzles(rng, n, name, in_shape, out_shape, low=0):
    """n puzzles with 1 or 2 random test pairs each."""

    def pair():
        return Pair(_g(rng.integers(0, 10, in_shape)), _g(rng.integers(low, 10, out_shape)))

    return [_puzzle(f"{name}{i}", [pair() for _ in range(1 + i % 2)], rng) for i in range(n)]


def _split(puzzles, num_aug=6, seed=0):
    build = ARCBuild(tuple(puzzles), ("s",) * len(puzzles), (True,) * len(puzzles), "s", {})
    groups = AugmentedPuzzles.of(build, num_aug=num_aug, seed=seed)
    return make_test_split(build, groups, canvas=S)


def _predict(split, choose):
    """Rows predicting ``choose(row) -> original-frame grid`` (None: an empty crop), each put
    into its row's augmented frame by the per-grid path."""
    info = split.info
    out = np.zeros((len(split), S * S), dtype=np.int64)
    for r in range(len(split)):
        grid = choose(r)
        if grid is not None:
            k, perm = int(info["dihedral"][r]), info["perm"][r]
            out[r] = encode(augment.apply(grid, k, perm), S)
    return torch.as_tensor(out)


def _scores(split, predictions, q=None):
    info = split.info
    votes = vote(
        predictions, info["group"], info["dihedral"], info["perm"], q, len(info["answers"])
    )
    return votes, pass_at_k(votes, info["answers"], info["group_task"])


def test_perfect_predictor_under_random_augmentations():
    rng = np.random.default_rng(0)
    puzzles = _random_puzzles(rng, 6, "t", (2, 3), (3, 4), low=1)
    split = _split(puzzles, num_aug=12)
    assert len(np.unique(split.info["dihedral"])) > 4  # the augmentations are really mixed
    # labels equal the per-grid path: encode(apply(answer)) row by row
    answers = split.info["answers"]
    perfect = _predict(split, lambda r: answers[split.info["group"][r]])
    assert (perfect == split.labels).all()
    for q in (None, torch.randn(len(split))):
        _, scores = _scores(split, perfect, q)
        assert all(v == 1.0 for v in scores.values()), scores


def _one_task(n_aug):
    rng = np.random.default_rng(1)
    answer = _g([[1, 2, 3], [4, 5, 6]])
    p = _puzzle("t", [Pair(_g([[7, 8]]), answer)], rng)
    split = _split([p], num_aug=n_aug)
    assert len(split) == n_aug + 1
    return split, answer


WRONG = _g([[9, 9], [9, 1]])


def test_majority_answer_ranks_first():
    split, answer = _one_task(6)  # 7 rows
    for right, want_first in ((4, 1.0), (3, 0.0)):
        pred = _predict(split, lambda r, right=right: answer if r < right else WRONG)
        votes, s = _scores(split, pred, torch.randn(len(split)) * 5)
        assert s["pass@1"] == want_first and s["pass@2"] == 1.0
        assert sorted(votes.count.tolist(), reverse=True) == sorted(
            [right, 7 - right], reverse=True
        )


def test_q_halt_breaks_a_tie_and_first_occurrence_breaks_the_rest():
    split, answer = _one_task(3)  # 4 rows: 2 right, 2 wrong
    pred = _predict(split, lambda r: answer if r in (1, 2) else WRONG)
    confident_right = torch.tensor([-1.0, 2.0, 2.0, -1.0])
    assert _scores(split, pred, confident_right)[1]["pass@1"] == 1.0
    assert _scores(split, pred, -confident_right)[1]["pass@1"] == 0.0
    # mean, not sum or max: right = (3, -3) -> 0.5; wrong = (0.1, 0.1) -> 0.525
    assert _scores(split, pred, torch.tensor([0.1, 3.0, -3.0, 0.1]))[1]["pass@1"] == 0.0
    # no q_halt: the answer of the earliest row (row 0: the identity) wins
    assert _scores(split, pred, None)[1]["pass@1"] == 0.0
    pred2 = _predict(split, lambda r: answer if r in (0, 3) else WRONG)
    assert _scores(split, pred2, None)[1]["pass@1"] == 1.0


def test_both_aggregations_by_hand():
    rng = np.random.default_rng(2)
    a, b, c = _g([[1]]), _g([[2, 2]]), _g([[3], [3]])
    two = _puzzle("two", [Pair(_g([[5]]), a), Pair(_g([[6]]), b)], rng)
    one = _puzzle("one", [Pair(_g([[7]]), c)], rng)
    split = _split([two, one], num_aug=2)
    info = split.info
    # "two": input 0 right, input 1 wrong; "one": right -> pass = (1/2 + 1) / 2, all_pass = 1/2
    solve = {0: a, 1: WRONG, 2: c}
    _, s = _scores(split, _predict(split, lambda r: solve[int(info["group"][r])]))
    assert s["pass@1"] == pytest.approx(0.75) and s["all_pass@1"] == pytest.approx(0.5)
    assert s["output_pass@1"] == pytest.approx(2 / 3)  # the Kaggle rule: 2 of 3 test inputs
    assert s["pass@10"] == pytest.approx(0.75)


def test_empty_crops_take_no_rank():
    split, answer = _one_task(4)  # 5 rows: 3 empty, 2 right
    pred = _predict(split, lambda r: answer if r >= 3 else None)
    assert (pred[:3] == PAD).all()
    votes, s = _scores(split, pred)
    assert s["pass@1"] == 1.0 and votes.count.tolist() == [2]
    votes, s = _scores(split, _predict(split, lambda r: None))
    assert s["pass@10"] == 0.0 and len(votes.group) == 0
    sub = make_submission(votes, split.info["task_ids"], split.info["group_task"])
    assert sub == {"t": [{"attempt_1": [[0]], "attempt_2": [[0]]}]}


def oracle_vote(split, predictions, q, ks=(1, 2, 5, 10)):
    """Plain Python: decode, invert, count, rank by (count, mean confidence, first row)."""
    info = split.info
    conf = [0.5] * len(split) if q is None else (1 / (1 + np.exp(-q.numpy()))).tolist()
    table = {}
    for r in range(len(split)):
        grid = decode(predictions[r])
        if grid.size == 0:
            continue
        original = augment.invert(grid, int(info["dihedral"][r]), info["perm"][r])
        key = (int(info["group"][r]), original.shape, original.tobytes())
        entry = table.setdefault(key, [0, 0.0, r, original])
        entry[0] += 1
        entry[1] += conf[r]
    solved = {K: [False] * len(info["answers"]) for K in ks}
    for g, answer in enumerate(info["answers"]):
        cands = [v for key, v in table.items() if key[0] == g]
        cands.sort(key=lambda v: (-v[0], -v[1] / v[0], v[2]))
        for K in ks:
            solved[K][g] = any(
                v[3].shape == answer.shape and (v[3] == answer).all() for v in cands[:K]
            )
    out = {}
    for K in ks:
        per_task = {}
        for g, t in enumerate(info["group_task"]):
            per_task.setdefault(int(t), []).append(solved[K][g])
        out[f"pass@{K}"] = float(np.mean([np.mean(v) for v in per_task.values()]))
        out[f"all_pass@{K}"] = float(np.mean([all(v) for v in per_task.values()]))
        out[f"output_pass@{K}"] = float(np.mean([x for v in per_task.values() for x in v]))
    return out


def test_vote_equals_a_plain_python_vote_on_random_predictions():
    rng = np.random.default_rng(3)
    puzzles = []
    for i in range(8):
        tests = [Pair(_g(rng.integers(0, 10, (2, 2))), _g(rng.integers(0, 4, (2, 2))))
                 for _ in range(1 + i % 3)]  # fmt: skip
        puzzles.append(_puzzle(f"p{i}", tests, rng))
    split = _split(puzzles, num_aug=15)
    answers, group = split.info["answers"], split.info["group"]
    # answers from a small pool (many collisions, hence real votes), plus token noise rows
    pool = [_g(rng.integers(0, 4, (2, 2))) for _ in range(3)]

    def choose(r):
        u = rng.random()
        return answers[group[r]] if u < 0.3 else None if u < 0.4 else pool[rng.integers(3)]

    pred = _predict(split, choose)
    noise = rng.random(len(split)) < 0.1
    pred[noise] = torch.as_tensor(rng.integers(0, 12, (int(noise.sum()), S * S)))
    for q in (None, torch.as_tensor(rng.normal(size=len(split)))):
        _, got = _scores(split, pred, q)
        assert got == pytest.approx(oracle_vote(split, pred, q))


def test_vote_refuses_mismatched_inputs():
    split, _ = _one_task(2)
    info = split.info
    with pytest.raises(TaskError, match="q_halt has 2 values for 3 rows"):
        vote(split.labels, info["group"], info["dihedral"], info["perm"], torch.zeros(2), 1)
    with pytest.raises(TaskError, match="one group"):
        vote(split.labels, info["group"][:2], info["dihedral"], info["perm"], None, 1)


# ---------------------------------------------------------------- submissions


def test_submission_scores_like_the_vote():
    rng = np.random.default_rng(4)
    puzzles = _random_puzzles(rng, 10, "s", (1, 2), (2, 2))
    split = _split(puzzles, num_aug=5)
    answers, group = split.info["answers"], split.info["group"]
    wrong = _g([[0]])
    pred = _predict(split, lambda r: answers[group[r]] if rng.random() < 0.35 else wrong)
    q = torch.as_tensor(rng.normal(size=len(split)))
    votes, s = _scores(split, pred, q)
    sub = make_submission(votes, split.info["task_ids"], split.info["group_task"])
    solutions = {p.id: [t.output.tolist() for t in p.test] for p in puzzles}
    assert list(sub) == list(solutions)
    assert [len(v) for v in sub.values()] == [len(v) for v in solutions.values()]
    got = score_submission(json.loads(json.dumps(sub)), solutions)
    assert got["pass@2"] == pytest.approx(s["pass@2"])
    assert got["all_pass@2"] == pytest.approx(s["all_pass@2"])
    assert got["output_pass@2"] == pytest.approx(s["output_pass@2"])
    assert got["tasks"] == 10
    assert 0 < s["pass@2"] < 1  # a test that can fail both ways
    # a single candidate is repeated as the second attempt
    for entries in sub.values():
        for e in entries:
            assert isinstance(e["attempt_1"], list) and isinstance(e["attempt_2"], list)


def test_score_submission_by_hand_and_its_errors(tmp_path):
    solutions = {"a": [[[1]], [[2, 2]]], "b": [[[3]]]}
    sub = {
        "a": [{"attempt_1": [[0]], "attempt_2": [[1]]}, {"attempt_1": [[2]], "attempt_2": [[2]]}],
        "b": [{"attempt_1": [[3]], "attempt_2": [[0]]}],
    }
    # per task (1/2 + 1) / 2, all of a task 1 of 2, per output 2 of 3 inputs
    assert score_submission(sub, solutions) == {
        "pass@2": 0.75, "all_pass@2": 0.5, "output_pass@2": 2 / 3, "tasks": 2}  # fmt: skip
    assert score_submission({"b": sub["b"]}, solutions)["pass@2"] == 0.5  # "a" missing: 0
    path = tmp_path / "submission.json"
    path.write_text(json.dumps(sub))
    sol_path = tmp_path / "solutions.json"
    sol_path.write_text(json.dumps(solutions))
    assert score_submission(path, sol_path)["pass@2"] == 0.75
    with pytest.raises(ARCFormatError, match="task c: not in the solutions"):
        score_submission({**sub, "c": []}, solutions)
    with pytest.raises(ARCFormatError, match="task b: 2 entries for 1 test inputs"):
        score_submission({"b": sub["b"] * 2}, solutions)
    with pytest.raises(ARCFormatError, match="task b: entry 0 needs 'attempt_1' and 'attempt_2'"):
        score_submission({"b": [{"attempt_1": [[3]]}]}, solutions)
