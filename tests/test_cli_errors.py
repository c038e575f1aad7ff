"""A user's mistakes on the command line end in one line naming the problem and the fix, with
exit status 2 and no traceback; runs never overwrite, mix or lose each other's files."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

from rimppl.checkpoint import load_checkpoint, save_checkpoint
from rimppl.cli import main
from rimppl.cli.app import build_parser
from rimppl.training import trainer as trainer_mod
from rimppl.training.rundir import RunDir

TINY = ["--preset", "tiny", "--set", "train_steps=2", "eval_every=0", "checkpoint_every=2"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    assert main(["train", "--out", str(out), *TINY]) == 0
    return out


def _fails(capsys, argv, *needles):
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def test_checkpoint_mistakes(run_dir, tmp_path, capsys):
    _fails(capsys, ["eval", "--checkpoint", str(tmp_path / "nope.safetensors")], "does not exist")
    (tmp_path / "empty").mkdir()
    _fails(capsys, ["eval", "--checkpoint", str(tmp_path / "empty")],
           "is a folder without a checkpoint.safetensors")  # fmt: skip
    plain = tmp_path / "plain.safetensors"
    save_file({"w": torch.zeros(2)}, str(plain))
    _fails(capsys, ["eval", "--checkpoint", str(plain)], "without rimppl's training metadata")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x05\x00\x00\x00\x00\x00\x00\x00hello")
    _fails(capsys, ["eval", "--checkpoint", str(junk)], "not a safetensors file")
    state, meta = load_checkpoint(run_dir / "checkpoint.safetensors")
    broken = tmp_path / "broken.safetensors"
    save_checkpoint(str(broken), {**state, "config": "{not json"}, meta)
    _fails(capsys, ["eval", "--checkpoint", str(broken)], "no readable config")
    wrong = tmp_path / "wrong.safetensors"
    save_checkpoint(str(wrong), {**state, "ema": {"nope": torch.zeros(1)}}, meta)
    _fails(capsys, ["eval", "--checkpoint", str(wrong)], "ema weights do not fit")
    # two values of the held-out size: which one? (--test-size used to win silently)
    both = ["--test-size", "8", "--set", "task.test_size=4"]
    _fails(capsys, ["eval", "--checkpoint", str(run_dir), *both], "--test-size or --set task.")


def test_configuration_mistakes(tmp_path, capsys):
    out = ["--out", str(tmp_path / "r")]
    _fails(capsys, ["train", *out, "--preset", "tiny", "--set", "lr=fast"], "lr must be a number")
    _fails(capsys, ["train", *out, "--preset", "tiny", "--set", "speed=3"], "unknown key 'speed'")
    _fails(
        capsys,
        ["train", *out, "--preset", "tiny", "--set", "lr=-1"],
        "lr: must be",
        ">= 0, got -1.0",
    )
    # n's old key: one line naming its new one
    _fails(capsys, ["train", *out, "--preset", "tiny", "--set", "steps=3"], "latent_steps=3")
    _fails(capsys, ["train", *out, "--preset", "tiny", "--set", "lr=nan"], "finite")
    _fails(capsys, ["train", *out, "--preset", "tiny", "--set", "task.grid=7x7"], "grid")
    _fails(capsys, ["train", *out, "--preset", "tiny", "--set", "task.size=3"], "no option 'size'")
    # two --set flags add up: the second does not drop the first's values
    capsys.readouterr()
    argv = ["train", *out, "--preset", "tiny", "--show-config", "--set", "lr=1e-3", "cycles=3"]
    assert main([*argv, "--set", "dim=32", "--set", "task.grid=6x6"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert (shown["lr"], shown["cycles"], shown["dim"]) == (1e-3, 3, 32)
    assert shown["task_options"]["grid"] == "6x6"
    ev = build_parser().parse_args(
        ["eval", "--checkpoint", "c", "--set", "task.a=1", "--set", "task.b=2"]
    )
    assert ev.set == ["task.a=1", "task.b=2"]
    # a key given twice with two values: which one was meant? (not silently the last)
    _fails(capsys, ["train", *out, "--preset", "tiny", "--set", "lr=1e-3", "--set", "lr=2e-3"],
           "--set lr is given twice (1e-3, then 2e-3)")  # fmt: skip
    _fails(capsys, ["train", *out, "--preset", "tiny", "--set", "task.grid=4x4", "task.grid=6x6"],
           "--set task.grid is given twice")  # fmt: skip
    _fails(capsys, ["train", *out, "--preset", "tiny", "--interpreter", "smc"], "rimppl eval")
    lookback = ["--program", "trm", "--reweighter", "lookback"]
    _fails(capsys, ["train", *out, "--preset", "tiny", *lookback],
           "program 'trm' does not keep", "['rimformer']", "identity")  # fmt: skip
    _fails(capsys, ["train", *out, "--preset", "tiny", "--task", "nosuch"], "nosuch")
    # the network's own rules are one line too (RoPE rotates attention queries)
    _fails(capsys, ["train", *out, "--preset", "arc-cpu", "--set", "mixer=mlp_t"],
           "pos_encoding='rope'", "use mixer='attention'")  # fmt: skip
    # these two were tracebacks from building the network (status 1)
    _fails(capsys, ["train", *out, "--preset", "arc-cpu", "--set", "dim=18", "heads=2"],
           "dim=18, heads=2", "head_dim must be even, got 9")  # fmt: skip
    _fails(capsys, ["train", *out, "--preset", "tiny", "--set", "expansion=0"],
           "expansion: must be a finite number > 0, got 0")  # fmt: skip
    _fails(capsys, ["train", *out, "--preset", "tiny", "--set", "expansion=0.01"],
           "expansion 0.01 x dim 16 rounds the MLP's inner width to 0")  # fmt: skip
    if not torch.cuda.is_available():
        _fails(capsys, ["train", *out, "--preset", "tiny", "--device", "cuda"], "no CUDA")
    _fails(capsys, ["train", *out, "--preset", "tiny", "--device", "gpu"], "not a device")
    bad = tmp_path / "config.json"
    bad.write_text("{oops")
    _fails(capsys, ["train", *out, "--config", str(bad)], "not valid JSON")
    bad.write_text(json.dumps({"grid": "4x4"}))
    _fails(capsys, ["train", *out, "--config", str(bad)], "unknown config key")
    _fails(capsys, ["train", *out, "--config", str(tmp_path / "none.json")], "no such file")
    # a folder: was "no such file" for a folder that exists; one without a config.json
    (tmp_path / "empty").mkdir()
    _fails(capsys, ["train", *out, "--config", str(tmp_path / "empty")],
           "is a folder without a config.json")  # fmt: skip
    assert not (tmp_path / "r" / "config.json").exists()  # nothing was started


def test_eval_of_a_run_folder_uses_the_checkpoint_inside_and_says_so(run_dir, tmp_path, capsys):
    capsys.readouterr()
    assert main(["eval", "--checkpoint", str(run_dir), "--no-progress", "--out",
                 str(tmp_path / "ev")]) == 0  # fmt: skip
    header = capsys.readouterr().out.splitlines()[1]
    assert f"checkpoint {run_dir / 'checkpoint.safetensors'} (step 2" in header
    assert f"run folder {run_dir}" in header
    results = json.loads((tmp_path / "ev" / "results.json").read_text())
    assert results["checkpoint"] == str(run_dir / "checkpoint.safetensors")


def test_eval_refuses_non_positive_compute(run_dir, capsys):
    ckpt = str(run_dir / "checkpoint.safetensors")
    for flag in ("--sup-steps", "--cycles", "--latent-steps"):
        _fails(capsys, ["eval", "--checkpoint", ckpt, flag, "0"], flag, "must be an integer >= 1")
    _fails(capsys, ["eval", "--checkpoint", ckpt, "--sup-steps", "-3"], "must be an integer >= 1")
    # the old name of --sup-steps: one line naming the new ones
    _fails(capsys, ["eval", "--checkpoint", ckpt, "--steps", "3"], "--sup-steps", "--latent-steps")
    _fails(capsys, ["eval", "--checkpoint", ckpt, "--set", "lr=1"], "only task.<key>")


def test_a_new_run_never_replaces_an_old_one(run_dir, tmp_path, capsys):
    before = (run_dir / "checkpoint.safetensors").read_bytes()
    _fails(capsys, ["train", "--out", str(run_dir), *TINY], "already holds a run", "--overwrite")
    assert (run_dir / "checkpoint.safetensors").read_bytes() == before
    copy = tmp_path / "copy"
    assert main(["train", "--out", str(copy), *TINY]) == 0
    (copy / "notes.txt").write_text("mine")
    assert main(["train", "--out", str(copy), *TINY, "seed=1", "--overwrite"]) == 0
    assert (copy / "notes.txt").read_text() == "mine"  # --overwrite removes run files only
    assert json.loads((copy / "config.json").read_text())["seed"] == 1


def test_two_runs_into_one_folder_at_once(tmp_path, capsys):
    out = tmp_path / "busy"
    with RunDir(out):  # a run still going
        _fails(capsys, ["train", "--out", str(out), *TINY], "in use by a run", "pid")
    assert main(["train", "--out", str(out), *TINY]) == 0  # the lock died with its holder


def test_resume_refuses_changes_to_what_it_trains(run_dir, capsys):
    ckpt = str(run_dir / "checkpoint.safetensors")
    _fails(capsys, ["train", "--resume", ckpt, "--set", "lr=0.5"], "cannot change", "lr")
    _fails(capsys, ["train", "--resume", ckpt, "--program", "hrm"], "program")
    _fails(capsys, ["train", "--resume", ckpt, "--set", "task.num_blanks=5"], "task_options")


def test_resume_with_nothing_left_to_train_is_refused_and_writes_nothing(run_dir, capsys):
    # The run is at step 2 of train_steps=2: resuming it as it is, or to fewer steps, used to
    # print "step 2/1", append a second evaluation of step 2 to eval.csv and metrics.jsonl
    # and end 0, as though it had trained.
    ckpt = str(run_dir / "checkpoint.safetensors")
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    for argv in ([], ["--set", "train_steps=1"]):
        _fails(capsys, ["train", "--resume", ckpt, *argv], "at step 2 already",
               "train_steps=N with N > 2")  # fmt: skip
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()} == before


def test_a_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path, capsys, monkeypatch):
    out = tmp_path / "nan"
    assert main(["train", "--out", str(out), *TINY]) == 0
    ckpt = out / "checkpoint.safetensors"
    before = ckpt.read_bytes()
    real = trainer_mod.deep_supervision_loss

    def poisoned(*args, **kwargs):
        res = real(*args, **kwargs)
        return res._replace(loss=res.loss * float("nan"))

    monkeypatch.setattr(trainer_mod, "deep_supervision_loss", poisoned)
    _fails(capsys, ["train", "--resume", str(ckpt), "--set", "train_steps=4"], "not finite",
           "last good")  # fmt: skip
    assert ckpt.read_bytes() == before


def test_metrics_rewrite_tolerates_a_torn_last_line(tmp_path):
    out = tmp_path / "torn"
    assert main(["train", "--out", str(out), *TINY]) == 0
    with open(out / "metrics.jsonl", "a") as f:
        f.write('{"kind": "train", "st')  # killed mid-write
    with pytest.warns(UserWarning, match="torn last line"):
        assert main(["train", "--resume", str(out / "checkpoint.safetensors"),
                     "--set", "train_steps=3"]) == 0  # fmt: skip
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert all(json.loads(line) for line in lines)
    assert [json.loads(line)["step"] for line in lines if '"train"' in line] == [1, 2, 3]


def test_python_dash_m_rimppl_works():
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-m", "rimppl", "--help"], cwd=root,
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0 and "train" in out.stdout and "eval" in out.stdout


def test_asking_for_tensorboard_without_it_is_one_line(tmp_path, capsys, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_tensorboard(name, *args, **kwargs):
        if name.startswith("torch.utils.tensorboard"):
            raise ImportError("No module named 'tensorboard'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tensorboard)
    _fails(capsys, ["train", "--out", str(tmp_path / "tb"), *TINY, "tensorboard=true"],
           "pip install 'rimppl[tensorboard]'")  # fmt: skip
    assert not (tmp_path / "tb" / "config.json").exists()  # refused before any work


def test_a_puzzle_file_without_puzzles_is_one_line(run_dir, tmp_path, capsys):
    """A Sudoku CSV with only its header: as training data it ended in a traceback (a reshape
    of 0 rows); as the test file, training and eval scored 0 rows as exact NaN, cell NaN and
    blank 0.000 and wrote them to results.json as if evaluated. A tdoku list of comments
    only is the same mistake."""
    empty = tmp_path / "empty.csv"
    empty.write_text("source,question,answer,rating\n")
    comments = tmp_path / "comments.txt"
    comments.write_text("# no puzzles here\n\n")
    out = ["--out", str(tmp_path / "r"), *TINY]
    needles = ("empty.csv: no puzzles after the header", "at least one")
    _fails(capsys, ["train", *out, "--set", f"task.data_path={empty}"], *needles)
    _fails(capsys, ["train", *out, "--set", f"task.test_path={empty}"], *needles)
    evaluation = ["eval", "--checkpoint", str(run_dir), "--out", str(tmp_path / "e")]
    _fails(capsys, [*evaluation, "--set", f"task.test_path={empty}"], *needles)
    assert not (tmp_path / "r").exists() and not (tmp_path / "e").exists()
    from rimppl.tasks import sudoku as sd

    with pytest.raises(sd.SudokuFormatError, match="comments.txt: no puzzles"):
        sd.read_tdoku(comments, sd.SUDOKU_4)
    with pytest.raises(sd.SudokuFormatError, match="comments.txt: no puzzles"):
        sd.read_tdoku_tests(comments, sd.SUDOKU_4)


def test_config_takes_a_run_folder_for_its_config_json(run_dir, capsys):
    capsys.readouterr()
    assert main(["train", "--config", str(run_dir / "config.json"), "--show-config"]) == 0
    from_file = capsys.readouterr().out
    assert main(["train", "--config", str(run_dir), "--show-config"]) == 0
    assert capsys.readouterr().out == from_file and '"train_steps": 2' in from_file
