"""What ``rimppl train`` shows and leaves: presets and their values, the start-of-run header,
plain log lines off a terminal, the interrupt message with its resume command, elapsed time
across resumes, the loss plot, early --out refusals, and --set suggestions for unknown flags."""

import io
import json
import os
import shlex
import signal
from dataclasses import replace
from pathlib import Path

import pytest

from rimppl.cli import main
from rimppl.tasks import TASKS
from rimppl.training import trainer as trainer_mod
from rimppl.training.config import TrainConfig
from rimppl.training.metrics import read_records
from rimppl.training.presets import PRESETS
from rimppl.training.trained import build_reasoner

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--preset", "tiny", "--set", "train_steps=2", "eval_every=0", "checkpoint_every=2"]


def _error(capsys, argv, status=2):
    capsys.readouterr()
    assert main(argv) == status
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def test_presets_lists_each_preset_and_shows_one_in_full(capsys):
    assert main(["presets"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for name in PRESETS.names():
        row = next(line for line in lines if line.split()[0] == name)
        assert PRESETS.build(name).task in row.split() and PRESETS.help(name) in row
    assert main(["presets", "maze-cpu"]) == 0
    lines = capsys.readouterr().out.splitlines()
    config, base = PRESETS.build("maze-cpu"), TrainConfig()
    shown = {line[2:].split()[0]: line for line in lines if line[:1] in "* " and line[2:3] != " "}
    for key in ("dim", "train_steps", "batch_size", "lr", "mixer", "log_every", "seed"):
        line, differs = shown[key], getattr(config, key) != getattr(base, key)
        assert line.startswith("*" if differs else " "), line
        assert repr(getattr(config, key)) in line.split()
    defaults = TASKS.get("maze").Options()
    assert shown["size"].startswith("*") and "8" in shown["size"].split()  # a task option
    assert shown["workers"].startswith(" ") and repr(defaults.workers) in shown["workers"]
    assert "unknown preset 'nope'" in _error(capsys, ["presets", "nope"])


def test_train_help_says_whose_defaults_it_shows(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "base config's" in text and "rimppl presets NAME" in text


def test_show_config_prints_the_resolved_config_and_trains_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "--preset", "sudoku4-cpu", "--out", str(out), "--no-progress",
            "--set", "lr=0.002", "--show-config"]  # fmt: skip
    assert main(argv) == 0
    shown = json.loads(capsys.readouterr().out)
    want = replace(PRESETS.build("sudoku4-cpu"), lr=0.002, progress=False)
    assert shown == want.to_dict() and not out.exists()


def test_the_header_names_what_the_run_trains(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *TINY]) == 0
    text = capsys.readouterr().out
    header = text.split("\nstep ")[0]
    rows = dict(line.strip().split(None, 1) for line in header.splitlines()[1:])
    config = replace(PRESETS.build("tiny"), train_steps=2, eval_every=0, checkpoint_every=2)
    params = sum(p.numel() for p in build_reasoner(config).parameters())
    assert rows["task"].startswith("sudoku") and "grid=4x4" in rows["task"]
    assert f"{config.task_options['test_size']} held-out rows" in rows["data"]
    assert rows["config"].startswith("preset tiny") and "train_steps=2" in rows["config"]
    assert rows["parameters"].startswith(f"{params:,} ")
    assert rows["device"] == "cpu, 1 thread" and rows["precision"].startswith("float32")
    assert rows["compile"].startswith("off (auto: 2 steps < ") and rows["steps"].startswith(
        "2 of batch 8, from scratch"
    )
    assert rows["out"] == str(out)
    ckpt = str(out / "checkpoint.safetensors")
    assert main(["train", "--resume", ckpt, "--set", "train_steps=3"]) == 0
    header = capsys.readouterr().out.split("\nstep ")[0]
    assert f"the checkpoint {ckpt}" in header and "3 of batch 8, from step 2" in header
    # A setting that is the whole reason is said once ('off (bf16=off) (bf16=off)' before).
    sets = ["--set", "bf16=off", "compile=off"]
    assert main(["train", "--out", str(tmp_path / "off"), *TINY, *sets]) == 0
    header = capsys.readouterr().out.split("\nstep ")[0]
    rows = dict(line.strip().split(None, 1) for line in header.splitlines()[1:])
    assert rows["precision"] == "float32, bf16 off (bf16=off)"
    assert rows["compile"] == "off (compile=off)"


def test_off_a_terminal_each_log_interval_and_eval_is_one_plain_line(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "--out", str(out), "--preset", "tiny", "--set", "train_steps=4",
            "log_every=2", "eval_every=2", "progress=true"]  # fmt: skip
    assert main(argv) == 0  # progress on, but capsys's stdout is no terminal
    text = capsys.readouterr()
    assert "\r" not in text.out + text.err  # no bar
    records = read_records(out / "metrics.jsonl")
    train_lines = [x for x in text.out.splitlines() if x.startswith("step ") and " loss " in x]
    eval_lines = [x for x in text.out.splitlines() if x.startswith("step ") and " eval " in x]
    trains = [r for r in records if r["kind"] == "train"]
    assert [x.split()[1] for x in train_lines] == [f"{r['step']}/4" for r in trains] == [
        "2/4", "4/4"]  # fmt: skip
    for line, r in zip(train_lines, trains, strict=True):
        assert f"loss {r['loss']:.4f}" in line and f"lr {r['lr']:.1e}" in line
        assert "steps/s" in line
    evals = [r for r in records if r["kind"] == "eval"]
    assert len(eval_lines) == len(evals) == 2
    assert f"exact {evals[-1]['exact'][-1]:.3f}" in eval_lines[-1]


def test_on_a_terminal_the_bar_replaces_the_lines():
    from rimppl.training.logline import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    for progress, plain in ((True, False), (False, True)):
        echo = Terminal()
        p = Progress(4, 0, progress=progress, echo=echo)
        p.update(2)
        p.train({"step": 2, "loss": 1.0, "lr": 1e-3})
        p.close()
        assert p.plain is plain and (echo.getvalue() != "") is plain


def test_an_interrupt_names_the_last_checkpoint_and_the_resume_command(
    tmp_path, capsys, monkeypatch
):
    out = tmp_path / "run"
    real = trainer_mod.Trainer.train_step

    def interrupted_at_5(self):
        if self.step == 4:  # after the checkpoint of step 4: Ctrl-C during step 5
            os.kill(os.getpid(), signal.SIGINT)
        return real(self)

    monkeypatch.setattr(trainer_mod.Trainer, "train_step", interrupted_at_5)
    argv = ["train", "--out", str(out), "--preset", "tiny", "--set", "train_steps=8",
            "checkpoint_every=2", "eval_every=0"]  # fmt: skip
    # Ctrl-C's own handler: a test run started in the background inherits SIGINT ignored, and
    # the kill above would then do nothing (the run finished with status 0).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        err = _error(capsys, argv, status=130)
    finally:
        signal.signal(signal.SIGINT, previous)
    ckpt = out / "checkpoint.safetensors"
    assert "interrupted" in err and "step 4" in err
    command = err.split("continue with: ")[1]
    assert command == f"rimppl train --resume {shlex.quote(str(ckpt))}"
    monkeypatch.setattr(trainer_mod.Trainer, "train_step", real)
    assert main(shlex.split(command)[1:]) == 0  # the exact command continues the run
    steps = [r["step"] for r in read_records(out / "metrics.jsonl") if r["kind"] == "train"]
    assert steps == list(range(1, 9))


def test_an_interrupt_before_any_checkpoint_says_so(tmp_path, capsys, monkeypatch):
    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(trainer_mod.Trainer, "train_step", interrupted)
    err = _error(capsys, ["train", "--out", str(tmp_path / "r"), *TINY], status=130)
    assert "no checkpoint was saved yet" in err and "--overwrite" in err


def test_elapsed_time_is_cumulative_across_resumes(tmp_path):
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *TINY]) == 0
    first = [r["elapsed_s"] for r in read_records(out / "metrics.jsonl") if r["kind"] == "train"]
    ckpt = str(out / "checkpoint.safetensors")
    assert main(["train", "--resume", ckpt, "--set", "train_steps=4"]) == 0
    records = [r for r in read_records(out / "metrics.jsonl") if r["kind"] == "train"]
    assert [r["step"] for r in records] == [1, 2, 3, 4]
    elapsed = [r["elapsed_s"] for r in records]
    assert elapsed[:2] == first and all(b >= a for a, b in zip(elapsed, elapsed[1:], strict=False))
    assert elapsed[2] > first[-1]  # the second session starts where the first ended


def test_plot_draws_the_training_loss(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *TINY]) == 0
    capsys.readouterr()
    assert main(["plot", str(out)]) == 0
    png = out / "loss_over_training.png"
    assert f"wrote {png}" in capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    empty = tmp_path / "empty"
    empty.mkdir()
    err = _error(capsys, ["plot", str(empty)])
    assert "holds no metrics.jsonl" in err and str(empty / "metrics.jsonl") not in err


def test_plot_of_a_path_that_does_not_exist_says_so(tmp_path, capsys):
    missing = tmp_path / "no-such-run"
    err = _error(capsys, ["plot", str(missing)])
    assert f"rimppl plot: error: {missing} does not exist: pass a run folder" in err, err
    assert "neither" not in err


def test_a_refused_out_fails_before_the_data_is_built(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *TINY]) == 0

    def no_data(self):
        raise AssertionError("the task's data was built before --out was checked")

    monkeypatch.setattr(TrainConfig, "build_task", no_data)
    assert "already holds a run" in _error(capsys, ["train", "--out", str(out), *TINY])
    maze = tmp_path / "maze"
    maze.mkdir()
    (maze / "train.csv").write_text("source,q,a,rating\n")  # what rimppl data maze writes
    assert "holds maze data" in _error(capsys, ["train", "--out", str(maze), *TINY])


def test_an_unknown_flag_suggests_the_set_key(capsys):
    err = _error(capsys, ["train", "--lr", "1e-3"])
    assert err == "rimppl train: error: unknown flag --lr: did you mean --set lr=1e-3?"
    err = _error(capsys, ["train", "--preset", "tiny", "--train-steps=50", "--num-blanks", "3"])
    assert err.endswith("did you mean --set train_steps=50 task.num_blanks=3?")
    assert "unrecognized arguments: --qqq" in _error(capsys, ["train", "--qqq"])
    # --steps could mean two settings: both are named, with the value typed
    assert _error(capsys, ["train", "--preset", "tiny", "--steps", "50"]) == (
        "rimppl train: error: --steps is not a train flag: --set train_steps=50 (optimizer "
        "steps) or --set latent_steps=50 (n)"
    )
    assert _error(capsys, ["train", "--steps"]).endswith("or --set latent_steps=N (n)")


def test_every_subcommand_help_says_what_it_does_and_what_each_option_means():
    """A newcomer's `rimppl CMD --help`: a description (plain text, no rst markup) and a help
    line for every option."""
    import argparse

    from rimppl.cli.app import build_parser

    def parsers(p, name="rimppl"):
        yield name, p
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    yield from parsers(sub, f"{name} {sub_name}")

    for name, p in list(parsers(build_parser()))[1:]:
        assert p.description and "``" not in p.description, name
        for action in p._actions:
            if not isinstance(action, argparse._SubParsersAction):
                assert action.help, (name, action.option_strings or action.dest)
