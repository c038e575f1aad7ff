"""``rimppl data maze``: the files it writes, and every user mistake as one line, exit 2,
before any work and without touching existing files."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rimppl.cli import main
from rimppl.files import LOCK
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


OK = ["--size", "5", "--min-path", "7"]  # a data set that can be made


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--size", "1"], "argument --size: must be an integer >= 2, got 1"),
        (
            ["--size", "5", "--min-path", "-1"],
            "argument --min-path: must be an integer >= 0, got -1",
        ),
        ([*OK, "--train", "-3"], "argument --train: must be an integer >= 0, got -3"),
        ([*OK, "--test", "-1"], "argument --test: must be an integer >= 0, got -1"),
        # the maze task refuses an empty train.csv or test.csv: refuse to write one
        ([*OK, "--train", "0"], "--train 0: a data set needs at least 1 training maze"),
        ([*OK, "--test", "0"], "--test 0: a data set needs at least 1 test maze"),
        ([*OK, "--train", "0", "--test", "0"], "--train 0: a data set needs at least 1"),
        ([*OK, "--workers", "0"], "argument --workers: must be an integer >= 1, got 0"),
        ([*OK, "--max-minutes", "-1"], "argument --max-minutes: must be a finite number >= 0"),
        ([*OK, "--max-minutes", "nan"], "argument --max-minutes: must be a finite number >= 0"),
        ([*OK, "--seed", "-1"], "argument --seed: must be an integer >= 0, got -1"),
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


@pytest.mark.parametrize("size, min_path", [(10, 68), (6, 23)])  # one below the cell bound
def test_a_request_that_cannot_finish_in_time_stops_in_one_line(tmp_path, capsys, size, min_path):
    began = time.monotonic()
    code, _, err = run(
        capsys, "--size", str(size), "--min-path", str(min_path), "--max-minutes", "1",
        "--out", str(tmp_path),
    )  # fmt: skip
    assert time.monotonic() - began < 30  # 2 s of warm-up, then the estimate
    last = err.strip().replace("\r", "\n").splitlines()[-1]
    assert code == 2 and last.startswith(
        f"rimppl data: error: no {size}x{size} mazes with paths longer than {min_path} moves "
        "kept among "
    )
    assert "so all 2,000 would take at least" in last and "over the bound of 60 seconds" in last
    assert last.endswith("or pass --max-minutes 0 to wait anyway") and "Traceback" not in err
    assert [p.name for p in tmp_path.iterdir()] in ([], [LOCK])  # nothing written but the lock


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    kids = []
    for entry in Path("/proc").iterdir():
        try:
            stat = (entry / "stat").read_text()
        except (OSError, ValueError):
            continue  # not a process, or gone
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            kids.append(int(entry.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_ctrl_c_with_workers_is_one_line_exit_130_and_ends_the_workers(tmp_path):
    # Ctrl-C as a terminal sends it: SIGINT to the whole process group, here while the
    # workers are still starting (importing torch), where each used to print a traceback.
    # The child restores Python's SIGINT handler in case this test runs with SIGINT ignored.
    code = (
        "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "from rimppl.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    argv = ["data", "maze", "--size", "10", "--min-path", "26", "--train", "100000"]
    argv += ["--workers", "3", "--out", str(tmp_path / "out")]
    err = (tmp_path / "stderr").open("w+")
    proc = subprocess.Popen([sys.executable, "-c", code, *argv], stderr=err, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        workers = []
        while len(workers) < 3 and time.monotonic() < deadline and proc.poll() is None:
            workers = [p for p in _children(proc.pid) if _alive(p)]
            workers = [p for p in workers if "spawn_main" in Path(f"/proc/{p}/cmdline").read_text()]
            time.sleep(0.05)
        assert len(workers) == 3, "the workers did not start"
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGINT)
        status = proc.wait(30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    text = (tmp_path / "stderr").read_text()
    assert status == 130 and "Traceback" not in text and "KeyboardInterrupt" not in text
    assert text.replace("\r", "\n").strip().splitlines()[-1] == "rimppl data: interrupted"
    assert not (tmp_path / "out" / "train.csv").exists()
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in workers)  # ended by the parent, not left running
