"""``rimppl data maze``: the files it writes, and every user mistake as one line, exit 2,
before any work and without touching existing files."""

import numpy as np
import pytest

from rimppl.cli import main
from rimppl.tasks.maze.generate import generate_dataset
from rimppl.tasks.maze.io import read_maze_csv


def run(capsys, *argv):
    code = main(["data", "maze", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_writes_the_generator_output_as_csv(tmp_path, capsys):
    out = tmp_path / "new" / "m6"  # created, parents too
    code, text, _ = run(
        capsys,
        "--size",
        "6",
        "--min-path",
        "9",
        "--train",
        "5",
        "--test",
        "3",
        "--seed",
        "2",
        "--out",
        str(out),
    )
    assert code == 0 and "5 mazes" in text and "3 mazes" in text
    test, train = generate_dataset(6, 9, train=5, test=3, seed=2)
    for name, want in (("train.csv", train), ("test.csv", test)):
        got = read_maze_csv(out / name)
        assert np.array_equal(got.inputs, want.inputs) and np.array_equal(got.labels, want.labels)
    names = sorted(p.name for p in out.iterdir())  # no leftovers: the lock, the manifest, data
    assert names == [".rimppl.lock", "rimppl-folder.json", "test.csv", "train.csv"]


def test_existing_files_are_kept_unless_overwrite(tmp_path, capsys):
    (tmp_path / "test.csv").write_text("mine")
    args = ("--size", "5", "--min-path", "7", "--train", "2", "--test", "2", "--out", str(tmp_path))
    code, _, err = run(capsys, *args)
    assert code == 2 and "test.csv already exist" in err and "--overwrite" in err
    assert err.count("\n") == 1 and (tmp_path / "test.csv").read_text() == "mine"
    assert not (tmp_path / "train.csv").exists()
    code, _, _ = run(capsys, *args, "--overwrite")
    assert code == 0 and len(read_maze_csv(tmp_path / "test.csv")) == 2


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--size", "1"], "--size must be >= 2, got 1"),
        (["--size", "5", "--min-path", "-1"], "--min-path must be >= 0"),
        (["--size", "5", "--min-path", "7", "--train", "-3"], "--train must be >= 0, got -3"),
        (["--size", "5", "--min-path", "7", "--test", "-1"], "--test must be >= 0"),
        (["--size", "5", "--min-path", "7", "--workers", "0"], "--workers must be >= 1"),
        (["--size", "10"], "--min-path 110: no 10x10 maze has a shortest path longer than 110"),
        (["--size", "4", "--min-path", "10"], "paths have at most 10 moves"),
    ],
)
def test_bad_flags_fail_in_one_line_before_any_work(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    code, _, err = run(capsys, *argv, "--out", str(out))
    assert code == 2 and message in err and err.count("\n") == 1
    assert not out.exists()  # nothing was created


def test_an_unusable_output_folder_fails_before_generating(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    small = ("--size", "5", "--min-path", "7", "--train", "1", "--test", "1")
    code, _, err = run(capsys, *small, "--out", str(blocker))
    assert code == 2 and "is a file, not a folder" in err
    code, _, err = run(capsys, *small, "--out", str(blocker / "sub"))
    assert code == 2 and "not writable" in err and err.count("\n") == 1


def test_help_names_the_filter_exactly(capsys):
    with pytest.raises(SystemExit):
        main(["data", "maze", "--help"])
    assert "LONGER than this many moves" in " ".join(capsys.readouterr().out.split())
