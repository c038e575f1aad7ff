"""The noisy-table protocol and ``rimppl tabular`` on small synthetic files: reproducible and
level-independent seeding, per-seed results that resume, refusals (another configuration, a
busy folder, an unwritable one), a feature with no training value, lost seeds, flags checked
before any loading, optional dependencies as one line, and the summary's statistics against
hand computation."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from rimppl.cli import main
from rimppl.files import FolderError, RunFolder, RunFolderError
from rimppl.tabrim.data import sources
from rimppl.tabrim.data.sources import Source
from rimppl.tabrim.data.table import Table, corrupt
from rimppl.tabrim.protocol import Config, run, runner, stream, summarise
from rimppl.tasks.base import TaskError

FAST = dict(chains=1, burn_in=1, samples=2, levels=(0.25,), plot=False)


def write_csv(path, n=90, seed=0, empty_column=False):
    """A learnable table: y drives a 3-code categorical and a numeric; one noise column."""
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 2, n)
    cp = np.where(rng.random(n) < 0.7, y + rng.integers(0, 2, n), rng.integers(0, 3, n))
    chol = np.round(200 + 30 * y + rng.normal(0, 15, n))
    lines = ["cp,chol,other,num"]
    for i in range(n):
        other = "?" if empty_column and i < n - 1 else str(int(rng.integers(0, 2)))
        lines.append(f"{['a', 'b', 'c'][cp[i]]},{chol[i]:g},{other},{2 * y[i]}")
    path.write_text("\n".join(lines) + "\n")
    return path


def stable(rows):
    """Rows without wall-clock times, NaN as None (so equal rows compare equal)."""
    return [
        {
            k: (None if isinstance(v, float) and v != v else v)
            for k, v in r.items()
            if k != "seconds"
        }
        for r in rows
    ]


def csv_config(path, out, **kw):
    spec = {"target": "num>0", "categorical": ["cp", "other"], "numeric": ["chol"]}
    opts = dict(FAST, seeds=2) | kw
    return Config(source=Source(data=str(path), spec=spec), out=str(out), **opts)


def test_same_configuration_same_numbers_and_a_rerun_resumes(tmp_path, monkeypatch):
    data = write_csv(tmp_path / "t.csv")
    first = run(csv_config(data, tmp_path / "a"))
    second = run(csv_config(data, tmp_path / "b"))
    assert stable(first.rows) == stable(second.rows)  # split, noise, chains, baselines: seeded
    methods = {r["method"] for r in first.rows}
    assert methods == {"clean", "direct", "tabrim", "logreg", "logreg-aug", "impute-mask"}
    for name in ("seed-000.csv", "seed-001.csv", "results.csv", "summary.md", "summary.json"):
        assert (tmp_path / "a" / name).is_file()
    recorded = json.loads((tmp_path / "a" / "config.json").read_text())
    assert recorded["chains"] == 1 and recorded["form"] == "folded"
    assert recorded["rimppl_version"] and len(recorded["data_sha256"]) == 64

    def no_work(*args, **kwargs):
        raise AssertionError("a finished seed was run again")

    monkeypatch.setattr(runner, "run_seed", no_work)
    again = run(csv_config(data, tmp_path / "a"))  # resumes both seeds from their files
    assert again.rows == first.rows or stable(again.rows) == stable(first.rows)


def test_more_seeds_extend_the_run_and_other_options_are_refused(tmp_path, monkeypatch):
    data = write_csv(tmp_path / "t.csv")
    run(csv_config(data, tmp_path / "a", seeds=1))
    calls = []
    real = runner.run_seed
    monkeypatch.setattr(
        runner, "run_seed", lambda cfg, t, b, s, **kw: calls.append(s) or real(cfg, t, b, s, **kw)
    )
    run(csv_config(data, tmp_path / "a", seeds=2))
    assert calls == [1]  # seed 0 came from its file
    with pytest.raises(RunFolderError, match="another configuration .*chains: 1 there, 2 here"):
        run(csv_config(data, tmp_path / "a", chains=2))
    res = run(csv_config(data, tmp_path / "a", chains=2, seeds=1, overwrite=True))
    assert not (tmp_path / "a" / "seed-001.csv").exists() and len(res.summary["methods"]) == 6


def test_a_busy_folder_is_refused(tmp_path):
    data = write_csv(tmp_path / "t.csv")
    cfg = csv_config(data, tmp_path / "a")
    with RunFolder(tmp_path / "a", cfg.record()):  # another process holds the lock
        with pytest.raises(FolderError, match="in use by a run"):
            run(cfg)


def test_noise_of_a_level_does_not_depend_on_the_other_levels(tmp_path):
    data = write_csv(tmp_path / "t.csv")
    one = run(csv_config(data, tmp_path / "a", levels=(0.25,), baselines=()))
    many = run(csv_config(data, tmp_path / "b", levels=(0.1, 0.25, 0.4), baselines=()))
    pick = lambda rows: [r for r in stable(rows) if r["noise"] == 0.25 and r["method"] != "clean"]  # noqa: E731
    assert pick(one.rows) == pick(many.rows)
    # the draws themselves: the stream of (seed, level) alone decides them
    t = Table(
        ("a",), ("categorical",), (("0", "1", "2"),), np.zeros((50, 1)), np.zeros(50), "y", ("n",)
    )
    a, _ = corrupt(t, 0.25, rng=np.random.default_rng(stream(0, 0.25, 0)), domain=t.domain())
    b, _ = corrupt(t, 0.25, rng=np.random.default_rng(stream(0, 0.25, 0)), domain=t.domain())
    c, _ = corrupt(t, 0.25, rng=np.random.default_rng(stream(1, 0.25, 0)), domain=t.domain())
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_a_feature_without_training_values_is_dropped_and_said(tmp_path):
    data = write_csv(tmp_path / "t.csv", empty_column=True)  # "other" observed in one row
    res = run(csv_config(data, tmp_path / "a", seeds=4))
    assert not res.lost
    dropped = {r["seed"] for r in res.rows if r["dropped"] == "other"}
    assert dropped and dropped != {0, 1, 2, 3}  # where that row went to the test split
    assert any("dropped ['other']" in n for n in res.notes)
    assert "dropped ['other']" in (tmp_path / "a" / "summary.md").read_text()
    assert any(
        "dropped" in n for n in json.loads((tmp_path / "a" / "summary.json").read_text())["notes"]
    )


def test_a_failing_seed_is_lost_reported_and_retried(tmp_path, monkeypatch):
    data = write_csv(tmp_path / "t.csv")
    real = runner.run_seed

    def flaky(cfg, table, backend, seed, **kw):
        if seed == 1:
            raise ValueError("singular matrix in seed 1")
        return real(cfg, table, backend, seed, **kw)

    monkeypatch.setattr(runner, "run_seed", flaky)
    res = run(csv_config(data, tmp_path / "a"))
    assert res.lost == {1: "ValueError: singular matrix in seed 1"}
    assert "1 lost: 1" in (tmp_path / "a" / "summary.md").read_text()
    assert (tmp_path / "a" / "seed-001.lost").is_file()
    monkeypatch.setattr(runner, "run_seed", real)
    res = run(csv_config(data, tmp_path / "a"))
    assert not res.lost and not (tmp_path / "a" / "seed-001.lost").exists()


def test_summary_statistics_against_hand_computation():
    cfg = Config(source=Source(dataset="cleveland"), seeds=3, levels=(0.25,), baselines=())
    rows = []
    for seed, (clean, direct, tabrim) in enumerate(
        [(0.9, 0.7, 0.8), (0.8, 0.6, 0.65), (0.85, 0.75, 0.8)]
    ):
        for method, auc, level in (
            ("clean", clean, 0.0),
            ("direct", direct, 0.25),
            ("tabrim", tabrim, 0.25),
        ):
            rows.append(dict(seed=seed, noise=level, method=method, auc_roc=auc, auc_pr=auc / 2,
                             rate=0.25, seconds=1.0, ess=float("nan"), dropped=""))  # fmt: skip
    s = summarise(cfg, "cleveland", rows, {}, [], cfg.record())
    diff = np.array([0.1, 0.05, 0.05])
    assert s["paired"]["auc_roc"]["mean"] == pytest.approx(diff.mean())
    assert s["paired"]["auc_roc"]["se"] == pytest.approx(diff.std(ddof=1) / np.sqrt(3))
    gap = (np.mean([0.8, 0.65, 0.8]) - np.mean([0.7, 0.6, 0.75])) / (
        0.85 - np.mean([0.7, 0.6, 0.75])
    )
    assert s["methods"]["tabrim"]["gap_recovered"]["auc_roc"] == pytest.approx(gap)
    assert s["methods"]["direct"]["auc_roc"]["std"] == pytest.approx(
        np.std([0.7, 0.6, 0.75], ddof=1)
    )


# -- the command line -------------------------------------------------------------------------
def _fail_if_loaded(monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("data was loaded before the flags were checked")

    monkeypatch.setattr(sources, "load", boom)
    monkeypatch.setattr(runner, "load", boom)


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--noise", "1.5"], "--noise: must be a finite number in [0, 1], got 1.5"),
        (["--noise", "lots"], "--noise: 'lots' is not a number"),
        (["--levels", "0,0.1,abc"], "--levels: 'abc' is not a number"),
        (["--levels", "0,-0.1"], "--levels: must be a finite number in [0, 1], got -0.1"),
        (["--rate", "1"], "--rate: 1 is outside (0, 1)"),
        (["--rate", "sometimes"], "--rate: 'sometimes' is not a number"),
        (["--seeds", "0"], "--seeds: must be an integer >= 1, got 0"),
        (["--seeds", "two"], "--seeds: 'two' is not an integer"),
        (["--chains", "0"], "--chains: must be an integer >= 1"),
        # the folded form has no weights: --resample used to run and be recorded, doing nothing
        (["--resample", "always"], "--resample: 'always' acts only on the weighted form"),
        (["--backend-options", "{'model': 1}"], "--backend-options: malformed JSON"),
        (["--backend-options", "[1, 2]"], "--backend-options: must be a dict (JSON object)"),
        (["--backend", "xgb"], "--backend: 'xgb' is not one of pfn, sklearn, tabpfn"),
        (["--form", "sideways"], "--form: 'sideways' is not one of folded, weighted"),
        (["--dataset", "iris"], "--dataset: 'iris' is not one of cleveland, ljubljana"),
        (["--baselines", "logreg,svm"], "unknown baseline(s) ['svm']"),
        (["--missing", "chol"], "--missing 'chol': write COLUMN=VALUE"),
        (["--categorical", "a"], "--categorical / --numeric need --target"),
        (["--target", "y", "--drop", "a,y"], "the target column 'y' is also in the CSV spec's"),
        (["--target", "y>0", "--numeric", "y"], "'numeric' (--numeric): the target is a class"),
        (["--spec", "{not json"], "--spec: the JSON spec is not valid JSON"),
    ],
)
def test_bad_flags_are_one_line_before_anything_is_loaded(flags, message, capsys, monkeypatch):
    _fail_if_loaded(monkeypatch)
    assert main(["tabular", *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err, err


def test_an_unwritable_output_folder_is_refused_first(tmp_path, capsys, monkeypatch):
    _fail_if_loaded(monkeypatch)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["tabular", "--out", str(blocker / "sub"), "--no-plot"]) == 2
    assert "not writable" in capsys.readouterr().err


def test_a_missing_optional_dependency_is_one_line_naming_the_extra(capsys, monkeypatch, tmp_path):
    _fail_if_loaded(monkeypatch)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    assert main(["tabular", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "needs matplotlib" in err and "pip install 'rimppl[plot]'" in err and "--no-plot" in err


def test_cli_runs_a_csv_file_end_to_end(tmp_path, capsys):
    data = write_csv(tmp_path / "t.csv")
    out = tmp_path / "run"
    args = ["tabular", "--data", str(data), "--target", "num>0", "--categorical", "cp,other",
            "--seeds", "1", "--levels", "0.25", "--burn-in", "1", "--samples", "2", "--out",
            str(out), "--no-plot", "--no-progress", "--baselines", "logreg"]  # fmt: skip
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "| TabRIM |" in text and "| logistic regression |" in text
    # one seed: no spread to show, said so (not "± 0.000" as if there were none, nor "± nan")
    assert "± 0.000" not in text and "nan" not in text and "(1 seed)" in text, text

    def strict(word):  # json.loads takes NaN / Infinity unless told not to; JSON has neither
        raise AssertionError(f"summary.json holds {word}, which is not JSON")

    summary = json.loads((out / "summary.json").read_text(), parse_constant=strict)
    assert summary["dataset"] == "t" and summary["config"]["source"]["spec"]["target"] == "num>0"
    assert "chol" in " ".join(summary["notes"])  # its kind was inferred, and said so


def test_source_requires_a_spec_for_csv_and_knows_layouts(tmp_path):
    data = write_csv(tmp_path / "t.csv")
    with pytest.raises(TaskError, match="is a CSV: give its target"):
        sources.load(Source(data=str(data)))
    assert Source(data=str(tmp_path / "processed.va.data")).layout() == "heart"
    odd = tmp_path / "table.txt"
    odd.write_text("1,2\n")
    with pytest.raises(TaskError, match="--format heart|breast-cancer|csv"):
        Source(data=str(odd)).layout()


def test_degenerate_weights_stop_the_run_instead_of_losing_every_seed(tmp_path):
    from rimppl.tabrim.machine import DegenerateWeightsError

    data = write_csv(tmp_path / "t.csv")
    with pytest.raises(DegenerateWeightsError, match="use the folded form"):
        run(csv_config(data, tmp_path / "w", form="weighted", min_ess=1e9))
    assert not (tmp_path / "w" / "seed-000.lost").exists()
    res = run(csv_config(data, tmp_path / "w", form="weighted", min_ess=0))  # resumes: same run
    assert not res.lost and res.summary["tabrim_median_ess"]["mean"] > 1
    assert "median ESS" in (tmp_path / "w" / "summary.md").read_text()


# -- progress within a seed -------------------------------------------------------------------
def test_a_seed_reports_monotone_progress_through_fit_sweeps_and_baselines(tmp_path):
    from rimppl.models.tabular.conditionals import get_backend
    from rimppl.tabrim.data.sources import load
    from rimppl.tabrim.protocol import run_seed

    data = write_csv(tmp_path / "t.csv")
    cfg = csv_config(data, tmp_path / "a", levels=(0.1, 0.25), baselines=("logreg",))
    table = load(cfg.source)[0]
    events = []
    run_seed(cfg, table, get_backend("sklearn"), 0, progress=lambda *e: events.append(e))
    done = [d for d, _, _ in events]
    # 3 features + the target fitted; per level: direct, 1 + 2 sweeps, one baseline
    total = (3 + 1) + 2 * (1 + 3 + 1)
    assert {t for _, t, _ in events} == {total} and done[-1] == total
    assert all(a < b for a, b in zip(done, done[1:], strict=False))  # strictly growing
    assert done[:4] == [1, 2, 3, 4] and all(s == "fit" for _, _, s in events[:4])
    gibbs = [d for d, _, s in events if s == "noise 0.25: gibbs"]
    assert gibbs == [11, 12, 13]  # after fit (4) + level 0.1 (5) + its direct: each sweep


def test_the_selection_reports_progress_fold_by_fold_and_sweep_by_sweep(tmp_path):
    from rimppl.models.tabular.conditionals import get_backend
    from rimppl.tabrim.data.sources import load
    from rimppl.tabrim.protocol import run_seed

    data = write_csv(tmp_path / "t.csv")
    cfg = csv_config(data, tmp_path / "a", levels=(), baselines=(), select=True)
    table = load(cfg.source)[0]
    events = []
    run_seed(cfg, table, get_backend("sklearn"), 0, progress=lambda *e: events.append(e))
    done = [d for d, _, _ in events]
    assert all(a < b for a, b in zip(done, done[1:], strict=False)) and done[-1] == events[0][1]
    chose = [d for d, _, s in events if s.endswith("selection")]
    # after the fit (3 features + the target) and direct: 3 inner folds x (1 fit + 3 sweeps)
    assert chose == list(range(6, 6 + 3 * (1 + 3)))


def test_the_run_tells_every_seed_and_the_command_line_prints_lines_without_a_tty(tmp_path):
    import io

    from rimppl.cli.tabular import Display

    data = write_csv(tmp_path / "t.csv")
    events = []
    run(csv_config(data, tmp_path / "a", baselines=()), progress=events.append)
    ends = [e for e in events if e.total == 0]
    assert [(e.seed, e.finished) for e in ends] == [(0, 1), (1, 2)]
    fractions = [e.fraction for e in events]
    assert fractions == sorted(fractions) and fractions[-1] == 2 and 0 < fractions[1] < 1
    out = io.StringIO()  # not a terminal: one line per seed, and at most one per `every`
    show = Display(stream=out, every=3600)
    for e in events:
        show(e)
    lines = out.getvalue().splitlines()
    assert len(lines) == 3 and lines[0].startswith("t/sklearn/folded: seed 0 (0/2 done): fit")
    assert lines[-1].startswith("t/sklearn/folded: seed 1 (2/2 done): done in")


def test_the_backend_choice_is_recorded_said_and_a_fixed_C_is_the_old_run(tmp_path):
    """The default sklearn backend chooses its target model's C per seed from the training
    rows: the config records the backend's settings, each TabRIM row and a note say the C."""
    from rimppl.models.tabular.conditionals import get_backend
    from rimppl.tabrim.protocol.seed import split

    data = write_csv(tmp_path / "t.csv")
    res = run(csv_config(data, tmp_path / "a"))
    record = json.loads((tmp_path / "a" / "config.json").read_text())
    assert record["backend_settings"]["target_C"] == "cv"
    table, *_ = sources.load(Source(data=str(data), spec=csv_config(data, tmp_path).source.spec))
    for seed in (0, 1):  # the oracle: the backend fitted on the seed's own training split
        chosen = get_backend("sklearn").fit(split(table, seed)[0]).chosen["target_C"]
        (row,) = [r for r in res.rows if r["seed"] == seed and r["method"] == "tabrim"]
        assert row["choice"] == f"target_C={chosen:g}"
        assert f"seed {seed}: the backend chose target_C={chosen:g} from the training rows" in (
            res.notes
        )
    old = run(csv_config(data, tmp_path / "b", backend_options={"target_C": 1.0}))
    assert all(r["choice"] == "" for r in old.rows)
    assert not any("the backend chose" in n for n in old.notes)
