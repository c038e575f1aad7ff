"""A folder belongs to the command that wrote it: no command writes into (or --overwrite-s)
another's output; a maze data set is one unit whose manifest readers check; two processes
never write one folder at once; a full disk is one line that keeps what was saved."""

import errno
import json
import shlex
import shutil

import pytest

from rimppl import checkpoint as checkpoint_mod
from rimppl import files
from rimppl.cli import main
from rimppl.files import FolderError, FolderLock, RunFolder, RunFolderError
from rimppl.folderkind import MARKER, kind_of
from rimppl.tasks.maze.folder import MazeFolderError, check_folder
from rimppl.tasks.maze.task import MazeTask
from rimppl.training.rundir import RunDir

TINY = ["--preset", "tiny", "--set", "train_steps=2", "eval_every=0", "checkpoint_every=2"]
MAZE = ["--size", "5", "--min-path", "7", "--train", "3", "--test", "2"]


def _fails(capsys, argv, *needles):
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    err = err.splitlines()[-1]  # after any progress bars: the error is one line
    assert err.startswith(f"rimppl {argv[0]}: error: "), err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def _snapshot(folder):
    # every file but hidden ones (the locks; temporaries are checked apart)
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file() and p.name[0] != "."}


def _maze_data(folder, seed=0):
    assert main(["data", "maze", *MAZE, "--seed", str(seed), "--out", str(folder)]) == 0
    return folder


def _read(folder):
    task = MazeTask(size=5, min_path=7, train_size=0, test_size=0, data_dir=str(folder))
    return task.test_split(), task._data[0]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("folders") / "run"
    assert main(["train", "--out", str(out), *TINY]) == 0
    return out


# -- 2. a folder is one command's ---------------------------------------------------------------


def test_train_never_replaces_maze_data(tmp_path, capsys):
    data = _maze_data(tmp_path / "maze")
    before = _snapshot(data)
    for extra in ([], ["--overwrite"]):
        _fails(capsys, ["train", "--out", str(data), *TINY, *extra], "holds maze data",
               "rimppl data maze", "choose another --out")  # fmt: skip
    (data / MARKER).unlink(
        missing_ok=True
    )  # a folder from before marks: known by train.csv's maze header
    before.pop(MARKER, None)
    _fails(capsys, ["train", "--out", str(data), *TINY, "--overwrite"], "holds maze data")
    assert _snapshot(data) == before
    _read(data)  # still a data set


def test_data_and_eval_never_write_into_a_run(run_dir, tmp_path, capsys):
    legacy = tmp_path / "legacy"
    shutil.copytree(run_dir, legacy)
    (legacy / MARKER).unlink(missing_ok=True)  # a run from before marks: known by its files
    for run in (run_dir, legacy):
        before = _snapshot(run)
        _fails(capsys, ["data", "maze", *MAZE, "--out", str(run), "--overwrite"],
               "holds a training run", "choose another --out")  # fmt: skip
        ckpt = str(run / "checkpoint.safetensors")
        for extra in ([], ["--overwrite"]):
            _fails(capsys, ["eval", "--checkpoint", ckpt, "--out", str(run), "--no-progress",
                            *extra], "holds a training run")  # fmt: skip
        assert _snapshot(run) == before
    out = tmp_path / "eval"
    ckpt = str(run_dir / "checkpoint.safetensors")
    assert main(["eval", "--checkpoint", ckpt, "--out", str(out), "--no-progress"]) == 0
    assert kind_of(out) == "eval"
    _fails(capsys, ["train", "--out", str(out), *TINY, "--overwrite"], "holds evaluation results")


def test_tabular_and_training_runs_keep_apart(run_dir, tmp_path):
    before = _snapshot(run_dir)
    with pytest.raises(FolderError, match="holds a training run"):
        RunFolder(run_dir, {"seeds": 1}, overwrite=True).open()
    assert _snapshot(run_dir) == before
    tab = tmp_path / "tab"
    with RunFolder(tab, {"seeds": 1}) as folder:
        folder.write_text("summary.json", "{}")
    for marked in (True, False):  # marked, and from before marks (its config.json)
        if not marked:
            (tab / MARKER).unlink()
        with pytest.raises(FolderError, match="holds a tabular run"):
            RunDir(tab, overwrite=True).__enter__()
        assert (tab / "summary.json").exists() and (tab / "config.json").exists()


def test_folders_from_before_marks_are_recognised(tmp_path):
    def folder(name, **contents):
        d = tmp_path / name
        d.mkdir()
        for file, text in contents.items():
            (d / file.replace("_", ".")).write_text(text)
        return kind_of(d)

    assert folder("maze", train_csv="source,q,a,rating\n") == "maze data"
    assert folder("sudoku", train_csv="source,question,answer,rating\n") == "data set"
    assert folder("run", config_json=json.dumps({"program": "trm", "task": "sudoku",
                                                 "task_options": {}})) == "train run"  # fmt: skip
    assert folder("tab", config_json=json.dumps({"seeds": 3})) == "tabular"
    assert folder("eval", results_json="{}") == "eval"
    assert folder("mine", notes_txt="mine") is None
    assert folder("empty", **{"rimppl-folder_json": '{"kind": "eval"}'}) is None


# -- 3. a data set is one unit -----------------------------------------------------------------


def test_a_split_from_another_data_set_is_refused(tmp_path, capsys):
    a, b = _maze_data(tmp_path / "a", seed=0), _maze_data(tmp_path / "b", seed=1)
    shutil.copy(b / "test.csv", a / "test.csv")  # same header, same sizes: only the sha tells
    with pytest.raises(MazeFolderError, match="test.csv does not belong to this data set"):
        _read(a)
    train = ["train", "--task", "maze", "--out", str(tmp_path / "run"), "--set",
             f"task.data_dir={a}", "task.size=5", "task.min_path=7", "train_steps=1"]  # fmt: skip
    _fails(capsys, train, "test.csv does not belong", "--overwrite")
    manifest = json.loads((b / MARKER).read_text())
    manifest["files"]["train.csv"]["min_path"] = 6  # checksums fine, parameters disagree
    (b / MARKER).write_text(json.dumps(manifest))
    with pytest.raises(MazeFolderError, match="made with min_path 7.*train.csv with 6"):
        check_folder(b)
    (b / MARKER).unlink()  # a published copy has no manifest: read as before
    assert check_folder(b) is None and len(_read(b)[0]) == 2


def test_an_overwrite_killed_between_the_two_files_is_refused(tmp_path, monkeypatch, capsys):
    data = _maze_data(tmp_path / "maze", seed=0)
    real = files.os.replace

    def killed_at_train_csv(src, dst):
        if str(dst).endswith("train.csv"):
            raise KeyboardInterrupt
        real(src, dst)

    monkeypatch.setattr(files.os, "replace", killed_at_train_csv)
    assert main(["data", "maze", *MAZE, "--seed", "1", "--out", str(data), "--overwrite"]) == 130
    monkeypatch.undo()
    with pytest.raises(MazeFolderError, match="unfinished data set"):
        _read(data)
    assert not [p for p in data.iterdir() if p.name.endswith(".tmp")]


# -- 4. one writer per folder ------------------------------------------------------------------


def test_a_second_eval_or_data_generation_into_a_busy_folder_is_refused(tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "run"), *TINY]) == 0
    ckpt = str(tmp_path / "run" / "checkpoint.safetensors")
    out = tmp_path / "busy"
    out.mkdir()
    with FolderLock(out):  # another eval, or data generation, still writing
        _fails(capsys, ["eval", "--checkpoint", ckpt, "--out", str(out), "--no-progress"],
               str(out), "in use")  # fmt: skip
        _fails(capsys, ["data", "maze", *MAZE, "--out", str(out)], str(out), "in use")
    assert not (out / "results.json").exists() and not (out / "train.csv").exists()
    assert main(["eval", "--checkpoint", ckpt, "--out", str(out), "--no-progress"]) == 0


# -- 7. a full disk ----------------------------------------------------------------------------


def _disk_full(f, data):
    f.write(data[: len(data) // 2])
    raise OSError(errno.ENOSPC, "No space left on device")


def _temporaries(folder):
    return [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]


def test_a_full_disk_during_a_checkpoint_keeps_the_last_one(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *TINY]) == 0
    ckpt = out / "checkpoint.safetensors"
    before = ckpt.read_bytes()
    real = files.atomic_write

    def checkpoint_on_a_full_disk(path, data):
        with monkeypatch.context() as m:
            m.setattr(files, "_write_all", _disk_full)
            real(path, data)

    monkeypatch.setattr(checkpoint_mod, "atomic_write", checkpoint_on_a_full_disk)
    resume = ["train", "--resume", str(ckpt), "--set", "train_steps=4"]
    err = _fails(capsys, resume, str(out), "disk is full", "step 2",
                 f"rimppl train --resume {ckpt} --set train_steps=4")  # fmt: skip
    assert ckpt.read_bytes() == before and not _temporaries(out)
    assert (out / "metrics.jsonl").exists()
    fresh = tmp_path / "fresh"
    _fails(capsys, ["train", "--out", str(fresh), *TINY], "disk is full",
           "no checkpoint was saved", "--overwrite")  # fmt: skip
    assert not _temporaries(fresh)
    monkeypatch.undo()
    # The command the message gave: the checkpoint on disk is the one the session resumed,
    # whose config still says train_steps=2, so the command names the session's 4 (without
    # it the run stayed at step 2; now that would be refused as nothing to train).
    assert main(shlex.split(err.split("free space, then ")[1])[1:]) == 0
    steps = [json.loads(line)["step"] for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert max(steps) == 4
    assert main(["train", "--out", str(fresh), *TINY, "--overwrite"]) == 0


def test_a_full_disk_during_data_generation_replaces_nothing(tmp_path, monkeypatch, capsys):
    data = _maze_data(tmp_path / "maze", seed=0)
    before = _snapshot(data)
    calls = []

    def second_file_hits_a_full_disk(f, payload):  # test.csv fits, train.csv does not
        calls.append(len(payload))
        if len(calls) == 2:
            _disk_full(f, payload)
        f.write(payload)

    monkeypatch.setattr(files, "_write_all", second_file_hits_a_full_disk)
    _fails(capsys, ["data", "maze", *MAZE, "--seed", "1", "--out", str(data), "--overwrite"],
           str(data), "disk is full", "train.csv", "nothing was replaced")  # fmt: skip
    monkeypatch.undo()
    assert _snapshot(data) == before and not _temporaries(data)
    assert check_folder(data) is not None and len(_read(data)[0]) == 2


def test_a_full_disk_during_eval_is_one_line(run_dir, tmp_path, monkeypatch, capsys):
    ckpt = str(run_dir / "checkpoint.safetensors")
    out = tmp_path / "eval"
    monkeypatch.setattr(files, "_write_all", _disk_full)
    _fails(capsys, ["eval", "--checkpoint", ckpt, "--out", str(out), "--no-progress"],
           "disk is full", "free space")  # fmt: skip
    assert not out.exists() or not _temporaries(out)


def test_a_refused_configuration_names_the_nested_key_that_differs(tmp_path):
    """The recorded and the new configuration differ deep inside a nested value (the CSV spec
    of a tabular run): the refusal names that key and both values, not the first 37
    characters of the whole enclosing dict (which agree)."""
    source = {"data": "good.csv", "format": "auto", "spec": {"target": "y>0", "numeric": ["a"]}}
    with RunFolder(tmp_path / "t", {"source": source, "seeds": 1}):
        pass
    other = {**source, "spec": {"target": "y>0", "numeric": ["a", "c"]}}
    with pytest.raises(
        RunFolderError, match=r'source\.spec\.numeric: \["a"\] there, \["a", "c"\] here'
    ):
        RunFolder(tmp_path / "t", {"source": other, "seeds": 1}).open()
    with pytest.raises(
        RunFolderError, match=r"seeds: 1 there, 2 here; source\.data: \"good.csv\" there"
    ):
        RunFolder(tmp_path / "t", {"source": {**source, "data": "b.csv"}, "seeds": 2}).open()
