"""What ``rimppl eval`` prints and writes: particle flags without --interpreter smc are refused
in one line; the particle table is narrow, with a legend, and results.json holds every field;
--plot under SMC writes its PNG; ARC's header counts tasks and test inputs, and an SMC eval
on ARC writes a submission.json whose score is the table's smc/vote row."""

from __future__ import annotations

import json

import pytest

from rimppl.cli import main
from rimppl.evaluation.compare import DIAGNOSTIC_FIELDS, ROW_FIELDS
from rimppl.tasks.arc.submission import score_submission

TINY = ["--preset", "tiny", "--set", "train_steps=1", "eval_every=0", "threads=1",
        "progress=false"]  # fmt: skip


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval-output") / "run"
    assert main(["train", "--out", str(out), *TINY]) == 0
    return str(out / "checkpoint.safetensors")


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    "extra, named",
    [
        (["--particles", "8"], "--particles"),
        (["--noise", "0.5", "--weight", "qhalt"], "--weight, --noise"),
        (["--interpreter", "unroll", "--baselines"], "--baselines"),
        (["--problems-per-batch", "2"], "--problems-per-batch"),
    ],
)
def test_particle_flags_without_smc_are_refused_by_name(ckpt, tmp_path, capsys, extra, named):
    capsys.readouterr()
    out = tmp_path / "ev"
    assert main(["eval", "--checkpoint", ckpt, "--no-progress", "--out", str(out), *extra]) == 2
    err = _one_line_error(capsys)
    assert err.startswith(f"rimppl eval: error: {named} ") and "particle option" in err, err
    assert "that the unroll ignores: add --interpreter smc" in err, err
    assert not (out / "results.json").exists()


def test_batch_size_under_smc_without_baselines_is_refused(ckpt, tmp_path, capsys):
    capsys.readouterr()
    args = ["eval", "--checkpoint", ckpt, "--no-progress", "--interpreter", "smc",
            "--particles", "2", "--batch-size", "4", "--out", str(tmp_path / "ev")]  # fmt: skip
    assert main(args) == 2
    assert "use --problems-per-batch" in _one_line_error(capsys)
    assert main([*args, "--baselines", "--test-size", "4"]) == 0  # read by the baselines


def test_the_particle_table_is_narrow_with_a_legend_and_a_plot(ckpt, tmp_path, capsys):
    out = tmp_path / "smc"
    capsys.readouterr()
    assert main(["eval", "--checkpoint", ckpt, "--no-progress", "--interpreter", "smc",
                 "--particles", "3", "--noise", "0.5", "--baselines", "--test-size", "6",
                 "--plot", "--out", str(out)]) == 0  # fmt: skip
    text = capsys.readouterr().out
    lines = text.splitlines()
    assert max(len(line) for line in lines if not line.startswith(("rimppl eval", "  "))) < 100
    head = next(line for line in lines if line.split()[:2] == ["method", "decoder"])
    assert len(head) < 100 and "blank" not in head and "mean_ess" not in head
    for key in ("method:", "decoder:", "K:", "some_particle_verified:", "results.json holds"):
        assert any(line.startswith(key) for line in lines), key
    assert text.count("EMA (rate") == 1  # the weights are named once, in the header
    rows = json.loads((out / "results.json").read_text())["results"]["ema"]
    metrics = {"exact", "cell", "blank"}
    for row in rows:
        assert set(ROW_FIELDS) | metrics <= set(row), row
        if row["method"] == "smc":  # independent runs are never weighed: no ESS
            assert set(DIAGNOSTIC_FIELDS) <= set(row), row
    at = lines.index(head)  # one printed line per row, then the legend
    for line, row in zip(lines[at + 1 :], rows, strict=False):
        assert line.split()[0] == row["method"] and f" {row['decoder']} " in line, (line, row)
    assert lines[at + 1 + len(rows)].startswith("method:")
    pytest.importorskip("matplotlib")
    assert (out / "particles.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _tiny_arc(root):
    """Two subsets of 1-row puzzles (a training one and the test one, with solutions)."""
    for sub, colours in (("train", (1, 2, 3)), ("test", (4, 5, 6))):
        (root / sub).mkdir(parents=True)
        for c in colours:
            task = {"train": [{"input": [[c, 0]], "output": [[0, c]]},
                              {"input": [[0, c, 1]], "output": [[1, c, 0]]}],
                    "test": [{"input": [[c, 7]], "output": [[7, c]]},
                             {"input": [[c]], "output": [[c]]}] if c == 4 else
                            [{"input": [[c, 7]], "output": [[7, c]]}]}  # fmt: skip
            (root / sub / f"{sub}{c}.json").write_text(json.dumps(task))
    return [f"task.subsets={root / 'train'},{root / 'test'}", f"task.test_subset={root / 'test'}"]


def test_arc_smc_writes_a_submission_and_the_header_counts_tasks(tmp_path, capsys):
    sets = _tiny_arc(tmp_path / "data")
    run = tmp_path / "run"
    assert main(["train", "--preset", "arc-cpu", "--out", str(run), "--set", "train_steps=1",
                 "eval_every=0", "dim=16", "heads=2", "task.num_aug=2", "task.canvas=4",
                 "eval_batch_size=64", "threads=1", "progress=false", *sets]) == 0  # fmt: skip
    capsys.readouterr()
    out = tmp_path / "smc"
    assert main(["eval", "--checkpoint", str(run), "--no-progress", "--sup-steps", "1",
                 "--interpreter", "smc", "--weight", "qhalt", "--particles", "3",
                 "--out", str(out)]) == 0  # fmt: skip
    text = capsys.readouterr().out
    # 3 test tasks, 4 test inputs, each under its puzzle's 3 augmentations (identity + 2)
    assert "12 held-out rows (3 tasks, 4 test inputs x their augmentations)" in text, text
    payload = json.loads((out / "results.json").read_text())
    assert payload["reports"]["ema"] == [str(out / "submission.json")]
    sub = json.loads((out / "submission.json").read_text())
    assert sorted(sub) == ["test4", "test5", "test6"] and len(sub["test4"]) == 2
    (vote,) = [r for r in payload["results"]["ema"] if r["decoder"] == payload["submitted_decoder"]]
    solutions = {f"test{c}": [[[7, c]], [[c]]] if c == 4 else [[[7, c]]] for c in (4, 5, 6)}
    assert score_submission(out / "submission.json", solutions)["pass@2"] == vote["pass@2"]
