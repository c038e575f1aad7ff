"""benchmarks/variant_quality.py on fake run records (no training): the paired statistics
against closed forms and scipy, resuming skips finished runs, and slices merge into the table
of one run."""

from __future__ import annotations

import argparse
import json
import math
import random
import shutil
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import variant_quality as vq  # noqa: E402
from _paired_stats import (  # noqa: E402
    paired,
    seeds_needed,
    t_power,
    t_quantile,
    t_two_sided_p,
)
from _variant_report import RecordError, curves, report  # noqa: E402
from _variant_runs import (  # noqa: E402
    base_config,
    load_records,
    record_path,
    resolve,
    run_one,
    store,
)

from rimppl.training.trained import load_trained

stats = pytest.importorskip("scipy.stats")


def test_t_p_value_matches_closed_forms_and_tables():
    assert t_two_sided_p(1.0, 1) == pytest.approx(0.5, abs=1e-12)  # Cauchy: P(|T| > 1) = 1/2
    for t in (0.3, 1.7, 6.0):  # 2 d.o.f.: P(|T| > t) = 1 - t / sqrt(2 + t^2)
        assert t_two_sided_p(t, 2) == pytest.approx(1 - t / math.sqrt(2 + t * t), abs=1e-12)
    assert t_two_sided_p(2.776445, 4) == pytest.approx(0.05, abs=1e-6)  # printed t tables
    assert t_two_sided_p(2.228139, 10) == pytest.approx(0.05, abs=1e-6)
    assert t_two_sided_p(0.0, 7) == 1.0


def test_t_p_value_and_quantile_match_scipy():
    for df in (1, 2, 3, 4, 9, 30, 200):
        for t in (0.05, 0.5, 1.0, 2.0, 3.5, 8.0, 40.0):
            assert t_two_sided_p(t, df) == pytest.approx(2 * stats.t.sf(t, df), rel=1e-9)
            assert t_two_sided_p(-t, df) == t_two_sided_p(t, df)
        assert t_quantile(0.975, df) == pytest.approx(stats.t.ppf(0.975, df), rel=1e-9)


def test_paired_matches_scipy_ttest_rel():
    rng = random.Random(3)
    for n in (2, 3, 5, 8):
        a = [rng.random() for _ in range(n)]
        b = [x - 0.05 + 0.1 * rng.random() for x in a]
        d, ref = paired(a, b), stats.ttest_rel(a, b)
        assert d.t == pytest.approx(ref.statistic, rel=1e-9)
        assert d.p == pytest.approx(ref.pvalue, rel=1e-9)
        diffs = [x - y for x, y in zip(a, b, strict=True)]
        assert d.se == pytest.approx(stats.sem(diffs), rel=1e-9)
    assert paired([0.5], [0.4]).p is None  # one pair: no test
    assert paired([0.5, 0.6], [0.4, 0.5]).p == 0.0  # the same difference on every seed
    assert paired([0.5, 0.6], [0.5, 0.6]).p == 1.0
    with pytest.raises(ValueError, match="equally many"):
        paired([0.5, 0.6], [0.5])


@pytest.mark.parametrize("effect", [1.0, 0.5])
def test_seeds_needed_gives_about_80_percent_power(effect):
    """The exact power of the paired t-test (noncentral t) at the returned n is about 80%,
    and below 80% one seed fewer."""

    def power(n):
        crit = stats.t.ppf(0.975, n - 1)
        nc = effect * math.sqrt(n)
        return stats.nct.sf(crit, n - 1, nc) + stats.nct.cdf(-crit, n - 1, nc)

    n = seeds_needed(0.02 * effect, 0.02)
    assert 0.77 < power(n) < 0.85
    assert power(n - 1) < 0.8
    assert seeds_needed(0.0, 0.02) is None


def _scipy_power(effect: float, n: int) -> float:
    crit = stats.t.ppf(0.975, n - 1)
    nc = effect * math.sqrt(n)
    return stats.nct.sf(crit, n - 1, nc) + stats.nct.cdf(-crit, n - 1, nc)


def test_t_power_is_scipys_noncentral_t():
    for effect in (0.0, 0.1, 0.5, 1.0, 2.0, 3.0):
        for n in (2, 3, 5, 12, 40):
            want = _scipy_power(effect, n)
            if math.isfinite(want):
                assert t_power(effect, n) == pytest.approx(want, abs=1e-6), (effect, n)
    assert t_power(0.0, 7) == pytest.approx(0.05, abs=1e-6)  # no effect: the test's size


@pytest.mark.parametrize("effect", [0.3, 0.8, 1.5, 2.5, 3.0, 4.0])
def test_seeds_needed_is_the_fewest_seeds_with_80_percent_exact_power(effect):
    """The table's "seeds" figure: the smallest n whose exact power (noncentral t) is >= 80%
    (the normal approximation said 3 for an effect of 3 sds, where 3 seeds have 74.5%)."""
    n = seeds_needed(0.02 * effect, 0.02)
    assert _scipy_power(effect, n) >= 0.8
    assert n == 2 or _scipy_power(effect, n - 1) < 0.8
    assert seeds_needed(-0.02 * effect, 0.02) == n  # the sign of the difference is no matter


def test_seeds_needed_edge_cases_answer_at_once():
    assert seeds_needed(0.01, 0.0) == 2  # no spread: the fewest a t-test takes
    assert seeds_needed(0.0, 0.0) is None
    start = time.perf_counter()
    assert seeds_needed(1e-6, 0.02) is None  # beyond the limit: said, not searched seed by seed
    assert seeds_needed(0.02, 0.02 * math.sqrt(50_000)) is None
    assert time.perf_counter() - start < 2.0


def test_runs_evaluate_six_times_unless_eval_every_is_set():
    assert base_config("sudoku6-cpu", 450, []).eval_every == 75
    cfg = base_config("sudoku6-cpu", 450, ["eval_every=150"])
    assert (cfg.eval_every, cfg.train_steps, cfg.threads, cfg.checkpoint_every) == (150, 450, 1, 0)
    assert resolve("rimformer-kall", cfg, seed=2).k == cfg.cycles * cfg.latent_steps


def _record(variant: str, seed: int, exact: float, steps: int = 12) -> dict:
    """A run record as run_one writes it, with made-up results."""
    cfg = resolve(variant, base_config("tiny", steps, []), seed)
    final = {"exact": exact, "cell": 0.5 + exact / 2}
    curve = [{"step": s, "eval_s": 0.1, "weights": "ema", "exact": exact * s / steps,
              "cell": 0.5} for s in (6, 12)]  # fmt: skip
    return {"key": dict(preset="tiny", variant=variant, seed=seed, steps=steps, set=[]),
            "config": cfg.to_dict(), "metrics": ["exact", "cell"], "final": final,
            "weights": "ema", "curve": curve, "wall_s": 3.0, "eval_s": 0.2,
            "train_s": 2.0 + seed * 0.1 + (0.5 if variant == "rima" else 0.0)}  # fmt: skip


RUNS = [("trm", 0, 0.80), ("rima", 0, 0.83), ("trm", 1, 0.70), ("rima", 1, 0.74),
        ("trm", 2, 0.90), ("rima", 2, 0.91)]  # fmt: skip


def _store_all(root: Path, runs) -> None:
    for variant, seed, exact in runs:
        store(record_path(root, "tiny", 12, [], variant, seed), _record(variant, seed, exact))


def test_the_table_holds_the_paired_test(tmp_path):
    _store_all(tmp_path, RUNS)
    text = report(load_records([tmp_path]))
    rima = next(line for line in text.splitlines() if line.startswith("| rima "))
    d = paired([0.83, 0.74, 0.91], [0.80, 0.70, 0.90])
    assert f"{100 * d.mean:+.1f} ± {100 * d.se:.1f} (n=3)" in rima
    assert f"| {d.p:.3f} |" in rima
    assert f"{(2.0 + 2.1 + 2.2 + 1.5) / (2.0 + 2.1 + 2.2):.2f}" in rima  # time x TRM


def test_one_seed_shows_no_spread(tmp_path):
    _store_all(tmp_path, RUNS[:2])
    rima = next(line for line in report(load_records([tmp_path])).splitlines()
                if line.startswith("| rima "))  # fmt: skip
    assert "| 83.0 |" in rima and "| +3.0 (n=1) |" in rima and "±" not in rima
    assert curves(load_records([tmp_path]))[0]["exact_se"] == ""


def test_lookbacks_are_paired_with_each_other_for_q3(tmp_path):
    """Q3 compares lookbacks: the longer is paired against the shorter on their shared seeds,
    beside (not instead of) each against TRM; a lookback without a partner adds no rows."""
    k1 = [0.60, 0.70, 0.65]
    kall = [0.55, 0.72, 0.50]
    runs = [("trm", s, 0.8) for s in range(3)]
    runs += [("rimformer-k1", s, e) for s, e in enumerate(k1)]
    _store_all(tmp_path, runs + [("rimformer-kall", s, e) for s, e in enumerate(kall[:2])])
    text = report(load_records([tmp_path]))
    row = next(line for line in text.splitlines() if line.startswith("| rimformer-kall − "))
    d = paired(kall[:2], k1[:2])  # the seeds both have
    assert row.startswith("| rimformer-kall − rimformer-k1 |")
    assert f"| {100 * d.mean:+.1f} ± {100 * d.se:.1f} (n=2) | {d.p:.3f} |" in row
    assert d.p == pytest.approx(stats.ttest_rel(kall[:2], k1[:2]).pvalue)
    assert "| rimformer-kall | 2 |" in text  # the per-variant rows are unchanged
    alone = tmp_path / "alone"
    _store_all(alone, runs)
    assert "lookback (Q3)" not in report(load_records([alone]))


def test_resume_skips_finished_runs_in_seed_major_order(tmp_path):
    _store_all(tmp_path, RUNS[:3])  # seed 0 done, trm of seed 1 done
    args = argparse.Namespace(variants=["trm", "rima"], group="q13", seeds=[0, 1, 2],
                              preset="tiny", set=[], results=tmp_path)  # fmt: skip
    todo = [(k["variant"], k["seed"]) for k in vq.pending(args, 12)]
    assert todo == [("rima", 1), ("trm", 2), ("rima", 2)]


def test_a_variant_that_is_another_on_this_preset_runs_once(tmp_path, capsys):
    """With T * n = 4 the whole history is the 4-lookback: one run, said."""
    args = argparse.Namespace(variants=["rimformer-k4", "rimformer-kall"], group="q13",
                              seeds=[0], preset="tiny", set=["latent_steps=2"],
                              results=tmp_path)  # fmt: skip
    assert [k["variant"] for k in vq.pending(args, 12)] == ["rimformer-k4"]
    assert "rimformer-kall is rimformer-k4 on this preset" in capsys.readouterr().out
    args.set = []  # T * n = 2: they differ
    assert [k["variant"] for k in vq.pending(args, 12)] == ["rimformer-k4", "rimformer-kall"]


def test_run_all_stores_each_run_and_a_rerun_does_nothing(tmp_path, monkeypatch):
    trained = []

    def fake_run(key, runs_root, keep=None):
        trained.append((key["variant"], key["seed"]))
        return _record(key["variant"], key["seed"], 0.5)

    monkeypatch.setattr(vq, "run_one", fake_run)
    args = argparse.Namespace(variants=["trm", "rima"], group="q13", seeds=[0, 1], jobs=1,
                              preset="tiny", set=[], results=tmp_path, runs=None,
                              keep=None)  # fmt: skip
    vq.run_all(args, vq.pending(args, 12))
    assert trained == [("trm", 0), ("rima", 0), ("trm", 1), ("rima", 1)]
    assert vq.pending(args, 12) == []
    assert len(load_records([tmp_path])) == 4


def test_merging_two_slices_equals_one_run(tmp_path):
    _store_all(tmp_path / "one", RUNS)
    _store_all(tmp_path / "a", RUNS[::2])
    _store_all(tmp_path / "b", RUNS[1::2])
    whole = load_records([tmp_path / "one"])
    merged = load_records([tmp_path / "b", tmp_path / "a"])
    assert report(merged) == report(whole)
    assert curves(merged) == curves(whole)
    shutil.copytree(tmp_path / "a", tmp_path / "copy")  # the same run twice counts once
    assert report(load_records([tmp_path / "one", tmp_path / "copy"])) == report(whole)


def test_merge_refuses_conflicting_or_mixed_records(tmp_path):
    _store_all(tmp_path / "a", RUNS)
    _store_all(tmp_path / "b", [("trm", 0, 0.10)])  # another result for the same run
    with pytest.raises(RecordError, match="two different records of trm seed 0"):
        report(load_records([tmp_path / "a", tmp_path / "b"]))
    other = _record("trm", 3, 0.5)
    other["config"]["lr"] = 0.5
    path = tmp_path / "c" / "trm-s3.json"
    path.parent.mkdir()
    path.write_text(json.dumps(other))
    with pytest.raises(RecordError, match=r"configs differ in \['lr'\]"):
        report(load_records([tmp_path / "a", path]))


def test_the_report_files_are_named_after_the_table(tmp_path):
    _store_all(tmp_path / "r", RUNS)
    record = _record("trm", 0, 0.5)
    record["key"]["set"] = ["lr=0.01"]  # another table of the same preset and budget
    store(record_path(tmp_path / "r", "tiny", 12, ["lr=0.01"], "trm", 0), record)
    report(load_records([tmp_path / "r"]), tmp_path / "out")
    csvs = sorted(p.name for p in (tmp_path / "out").glob("curves-*.csv"))
    assert len(csvs) == 2 and "curves-tiny-12steps.csv" in csvs


def test_a_record_from_before_a_config_field_existed_joins_its_table(tmp_path):
    _store_all(tmp_path / "a", RUNS)
    older = _record("trm", 3, 0.5)
    del older["config"]["noise"], older["config"]["value"]  # written before these fields
    path = tmp_path / "c" / "trm-s3.json"
    path.parent.mkdir()
    path.write_text(json.dumps(older))
    assert "trm" in report(load_records([tmp_path / "a", path]))  # at their defaults: one table
    older["config"]["noise"] = 0.3  # but a real difference still splits it
    path.write_text(json.dumps(older))
    with pytest.raises(RecordError, match=r"configs differ in \['noise'\]"):
        report(load_records([tmp_path / "a", path]))


def test_keep_moves_each_trained_run_folder_out_and_never_over_another(tmp_path):
    key = dict(preset="tiny", variant="trm", seed=3, steps=2, set=[])
    (tmp_path / "tmp").mkdir()
    record = run_one(key, str(tmp_path / "tmp"), keep=tmp_path / "kept")
    kept = tmp_path / "kept" / "trm-s3"
    assert (kept / "checkpoint.safetensors").is_file() and (kept / "metrics.jsonl").is_file()
    assert not any((tmp_path / "tmp").iterdir())  # the temporary folder is gone
    trained = load_trained(kept / "checkpoint.safetensors")
    assert trained.config.seed == 3 and record["config"]["seed"] == 3
    with pytest.raises(FileExistsError, match="trm-s3"):
        run_one(key, str(tmp_path / "tmp"), keep=tmp_path / "kept")


def test_pool_workers_end_when_the_benchmark_is_killed(tmp_path):
    """A SIGKILLed benchmark's workers stop within seconds (they used to train on as orphans)."""
    import os
    import signal
    import subprocess
    import time

    script = tmp_path / "parent.py"
    script.write_text(
        "import os, signal, sys, time\n"
        f"sys.path.insert(0, {str(Path(vq.__file__).parent)!r})\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from multiprocessing import get_context\n"
        "from _pool import exit_with_parent\n"
        "if __name__ == '__main__':\n"
        "    args = (os.getpid(), 0.1)\n"
        "    pool = ProcessPoolExecutor(1, get_context('spawn'), exit_with_parent, args)\n"
        "    pid = pool.submit(os.getpid).result()\n"
        "    pool.submit(time.sleep, 120)\n"
        "    time.sleep(0.5)\n"
        "    print(pid, flush=True)\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    worker = int(out.stdout.split()[0])
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    os.kill(worker, signal.SIGKILL)
    pytest.fail(f"worker {worker} still running 20 s after its benchmark was killed")


def test_runs_are_fp32_on_every_machine_and_a_bf16_run_is_another_table(tmp_path):
    # bf16=auto picks bf16 on a CPU with bf16 units: slices of one table run on two machines
    # would mix precisions without a word
    assert base_config("sudoku6-cpu", 450, []).bf16 == "off"
    assert base_config("sudoku6-cpu", 450, ["bf16=on"]).bf16 == "on"
    _store_all(tmp_path / "a", RUNS)
    auto_fp32 = _record("trm", 3, 0.5)
    auto_fp32["config"]["bf16"] = "auto"  # a record from before runs pinned fp32 or said it
    path = tmp_path / "c" / "trm-s3.json"
    path.parent.mkdir()
    path.write_text(json.dumps(auto_fp32))
    assert "| trm | 4 |" in report(load_records([tmp_path / "a", path]))
    ran_bf16 = auto_fp32 | {"bf16": "on (auto: bf16 matmul 3.00x faster than fp32)"}
    path.write_text(json.dumps(ran_bf16))
    with pytest.raises(RecordError, match=r"configs differ in \['bf16'\]"):
        report(load_records([tmp_path / "a", path]))


def test_variant_step_time_times_each_variant_side_by_side_and_refuses_an_existing_out(
    tmp_path, monkeypatch, capsys
):
    import variant_step_time as vst

    times = vst.step_times("tiny", ["trm", "rima"], steps=1, repeats=1, warmup=0, overrides=[])
    assert set(times) == {"trm", "rima"}
    assert all(t["wall"] > 0 and t["cpu"] > 0 for t in times.values())
    table = vst.report("tiny", times, 1, 1)
    assert "| trm |" in table and table.count("| 1.00 |") >= 2  # TRM against itself
    out = tmp_path / "t.json"
    argv = ["variant_step_time.py", "--preset", "tiny", "--variants", "trm", "--steps", "1",
            "--repeats", "1", "--warmup", "0", "--out", str(out)]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    vst.main()
    record = json.loads(out.read_text())
    assert record["preset"] == "tiny" and set(record["seconds_per_step"]) == {"trm"}
    with pytest.raises(SystemExit):  # a second run never overwrites the first one's figures
        vst.main()
    assert "exists: give a new file" in capsys.readouterr().err
