"""benchmarks/smc_tune.py on Maze: the validation and first-N test slices keep each row's
shortest distance (the scores crashed on the whole split's), every row carries the puzzles the
verifier accepts (any shortest path: Maze's ``valid_optimal``), and ``--metric verified``
tunes and reports by them."""

from __future__ import annotations

import json

import pytest
from benchmark_modules import load

from rimppl.cli import main
from rimppl.tasks import TASKS

tune = load("smc_tune")

MAZE = ["task=maze", "task.size=5", "task.min_path=7", "task.train_size=8", "task.test_size=6",
        "task.cache=false", "task.data_dir="]  # fmt: skip


@pytest.fixture(scope="module")
def maze_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smc-tune-maze") / "run"
    args = ["train", "--out", str(out), "--preset", "tiny", "--set", *MAZE, "train_steps=1",
            "eval_every=0", "threads=1", "progress=false"]  # fmt: skip
    assert main(args) == 0
    return str(out)


def test_verified_bits_are_the_verifiers_any_shortest_path():
    task = TASKS.build("maze", size=5, min_path=7, train_size=8, test_size=4, data_dir="",
                       cache=False)  # fmt: skip
    split = task.test_split()
    assert tune._verified(task, split, split.labels) == {"verified": "1111"}
    assert tune._verified(task, split, split.inputs) == {"verified": "0000"}  # no path
    # a path cell dropped from row 2: that row alone fails, as valid_optimal says
    broken = split.labels.clone()
    cell = int((broken[2] == split.labels.max()).nonzero()[0])
    broken[2, cell] = split.inputs[2, cell]
    assert tune._verified(task, split, broken) == {"verified": "1101"}
    assert task.score(split, broken)["valid_optimal"] == 0.75


def _run(maze_run, tmp_path, *extra):
    results, table = tmp_path / "r.jsonl", tmp_path / "t.jsonl"
    tune.main(["--checkpoints", maze_run, "--validation", "3", "--test-rows", "4",
               "--particles", "2", "--independent-grid", "noise=0.3", "--grid",
               "weight=verifier", "noise=0.3", "--results", str(results), "--table",
               str(table), *extra])  # fmt: skip
    runs = [json.loads(line) for line in results.read_text().splitlines()]
    return runs, [json.loads(line) for line in table.read_text().splitlines()]


def test_maze_tunes_on_sliced_splits_and_scores_by_the_chosen_metric(maze_run, tmp_path):
    runs, rows = _run(maze_run, tmp_path, "--metric", "verified")
    splits = {json.loads(r["key"])[2]: json.loads(r["key"])[3] for r in runs}
    assert splits == {"validation": 3, "test": 4}
    for rec in runs:
        for r in rec["rows"]:
            share = r["verified"].count("1") / len(r["verified"])
            assert share == pytest.approx(r["valid_optimal"])  # the task's own score
            if "covered" in r:  # a verified final answer was found at some step
                pairs = zip(r["verified"], r["covered"], strict=True)
                assert all(c == "1" for v, c in pairs if v == "1")
    for r in rows:
        assert r["headline"] == "verified" and r["correct"] == r["verified"]
        assert r["test"] == r["correct"].count("1") / 4
    # K=4 at these settings must score by the same metric: another one is refused by name
    with pytest.raises(SystemExit, match="pass the same --metric"):
        tune.main(["--checkpoints", maze_run, "--test-rows", "4", "--particles", "2",
                   "--settings-from", str(tmp_path / "t.jsonl"), "--results",
                   str(tmp_path / "r.jsonl"), "--table", str(tmp_path / "t2.jsonl")])  # fmt: skip


def test_the_headline_metric_stays_exact_match(maze_run, tmp_path):
    _, rows = _run(maze_run, tmp_path)
    for r in rows:
        assert r["headline"] == "exact" and r["test"] == pytest.approx(r["exact"])
        assert r["test"] == r["correct"].count("1") / 4


def test_a_results_file_never_hands_runs_on_other_puzzles_to_another_test_size(maze_run, tmp_path):
    """The validation rows lie past --test-size, so the same key (split name and length)
    names other puzzles under another --test-size: reusing those runs would tune on rows
    that are now test rows. The rerun of the same command reuses every run."""
    runs, rows = _run(maze_run, tmp_path)  # the trained task's 6 test rows: validation 6..8
    assert all(r["setup"] == dict(task_set=[], test_size=None, test_rows=4, sup_steps=None)
               for r in rows)  # fmt: skip
    again, _ = _run(maze_run, tmp_path)
    assert len(again) == len(runs)  # nothing ran twice
    with pytest.raises(SystemExit, match="ran on other puzzles than these"):
        _run(maze_run, tmp_path, "--test-size", "8")
