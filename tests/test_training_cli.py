"""End to end: the CLI trains a tiny preset, writes metrics and a checkpoint, evaluates it;
a run resumed from a checkpoint ends exactly where the uninterrupted run ends."""

import json

import pytest
import torch

from rimppl.checkpoint import load_checkpoint
from rimppl.cli import main
from rimppl.training.metrics import read_records

VOLATILE = {"elapsed_s", "samples_per_s", "eval_s"}  # wall-clock figures differ run to run


def _stable(records):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in records]


def test_cli_train_writes_metrics_and_checkpoint_then_eval(tmp_path, capsys):
    out = tmp_path / "run"
    args = [
        "train",
        "--program",
        "trm",
        "--task",
        "sudoku",
        "--preset",
        "tiny",
        "--out",
        str(out),
        "--set",
        "train_steps=4",
        "eval_every=2",
        "checkpoint_every=2",
    ]
    assert main(args) == 0
    for name in (
        "metrics.jsonl",
        "train.csv",
        "eval.csv",
        "checkpoint.safetensors",
        "config.json",
        "run.json",
        "summary.json",
    ):
        assert (out / name).exists(), name
    records = read_records(out / "metrics.jsonl")
    assert [r["step"] for r in records if r["kind"] == "train"] == [1, 2, 3, 4]
    evals = [r for r in records if r["kind"] == "eval"]
    assert [r["step"] for r in evals] == [2, 4] and len(evals[0]["exact"]) == 3
    assert evals[0]["metrics"] == ["exact", "cell", "blank"] and evals[0]["weights"] == "ema"
    lines = (out / "eval.csv").read_text().splitlines()
    assert lines[0] == "step,sup_step,exact,cell,blank" and len(lines) == 1 + 2 * 3
    state, meta = load_checkpoint(out / "checkpoint.safetensors")
    assert state["step"] == 4 and meta["step"] == 4 and meta["task"] == "sudoku"
    run = json.loads((out / "run.json").read_text())["sessions"][0]
    assert run["rimppl_version"] and "git_revision" in run
    capsys.readouterr()
    ev = tmp_path / "ev"
    code = main(
        [
            "eval",
            "--checkpoint",
            str(out / "checkpoint.safetensors"),
            "--sup-steps",
            "5",
            "--cycles",
            "3",
            "--weights",
            "both",
            "--out",
            str(ev),
        ]
    )
    assert code == 0
    res = json.loads((ev / "results.json").read_text())
    assert len(res["results"]["ema"]["exact"]) == 5 and res["cycles"] == 3
    assert set(res["results"]) == {"ema", "raw"}
    text = capsys.readouterr().out
    assert "sup_step" in text and "step 4" in text and "16 held-out rows" in text
    assert "EMA (rate 0.9, warmed up)" in text and "raw (the trained weights)" in text

    # Particles: their own folder beside the unroll's; one seed, one table; never over a table.
    ckpt = str(out / "checkpoint.safetensors")
    assert main(["eval", "--checkpoint", ckpt, "--no-progress"]) == 0
    smc = ["eval", "--checkpoint", ckpt, "--no-progress", "--interpreter", "smc",
           "--particles", "3", "--noise", "0.5", "--baselines", "--test-size", "6"]  # fmt: skip
    assert main(smc) == 0
    first = out / "eval-step4-smc-K3-verifier" / "results.json"
    table = json.loads(first.read_text())["results"]
    assert (out / "eval-step4" / "results.json").exists()
    assert {r["method"] for r in table["ema"]} == {"unroll", "independent", "smc"}
    assert main(smc) == 2  # the table is there: refused, not overwritten
    assert json.loads(first.read_text())["results"] == table
    assert main([*smc, "--overwrite"]) == 0
    assert json.loads(first.read_text())["results"] == table

    # Plots: a run folder (per step and over training), an unroll and a particle results.json.
    pytest.importorskip("matplotlib")
    assert main(["plot", str(out)]) == 0
    assert main(["plot", str(out / "eval-step4" / "results.json")]) == 0
    assert main(["plot", str(first)]) == 0
    for name in ("accuracy_per_step.png", "accuracy_over_training.png"):
        assert (out / name).stat().st_size > 0
    assert (first.parent / "particles.png").stat().st_size > 0
    (tmp_path / "bogus.json").write_text('{"rows": 1}')
    assert main(["plot", str(tmp_path / "bogus.json")]) == 2


def test_rima_and_hrm_train_from_the_cli(tmp_path):
    for program, extra in (("rima", ["--reweighter", "gated_z"]), ("hrm", [])):
        code = main(
            [
                "train",
                "--program",
                program,
                "--preset",
                "tiny",
                "--out",
                str(tmp_path / program),
                *extra,
                "--set",
                "train_steps=2",
                "eval_every=0",
            ]
        )
        assert code == 0
        assert (tmp_path / program / "checkpoint.safetensors").exists()


def test_resume_continues_exactly_in_the_checkpoints_folder(tmp_path):
    common = ["--preset", "tiny", "--set", "eval_every=3", "checkpoint_every=3"]
    assert main(["train", "--out", str(tmp_path / "straight"), *common, "train_steps=6"]) == 0
    assert main(["train", "--out", str(tmp_path / "split"), *common, "train_steps=3"]) == 0
    ckpt = tmp_path / "split" / "checkpoint.safetensors"
    # no --out: the run continues in the checkpoint's own folder
    assert main(["train", "--resume", str(ckpt), "--set", "train_steps=6"]) == 0
    a, _ = load_checkpoint(tmp_path / "straight" / "checkpoint.safetensors")
    b, _ = load_checkpoint(ckpt)
    assert a["step"] == b["step"] == 6
    for part in ("model", "ema"):
        assert a[part].keys() == b[part].keys()
        for k in a[part]:
            assert torch.equal(a[part][k], b[part][k]), (part, k)
    for k in a["carry"]:
        assert torch.equal(a["carry"][k], b["carry"][k]), k
    straight = _stable(read_records(tmp_path / "straight" / "metrics.jsonl"))
    split = _stable(read_records(tmp_path / "split" / "metrics.jsonl"))
    assert straight == split and len(straight) == 6 + 2
    sessions = json.loads((tmp_path / "split" / "run.json").read_text())["sessions"]
    assert len(sessions) == 2 and sessions[1]["resumed_from"] == str(ckpt)


def test_resume_takes_the_run_folder_for_its_checkpoint(tmp_path):
    run = tmp_path / "run"
    common = ["--preset", "tiny", "--set", "eval_every=0", "checkpoint_every=2"]
    assert main(["train", "--out", str(run), *common, "train_steps=2"]) == 0
    assert main(["train", "--resume", str(run), "--set", "train_steps=4"]) == 0
    state, _ = load_checkpoint(run / "checkpoint.safetensors")
    assert state["step"] == 4  # continued in the folder, as with the checkpoint's own path
