"""benchmarks/smc_summary.py's statistics against hand-computed cases, and smc_tune's grid
union and per-weight tuning."""

from __future__ import annotations

import json
import math
import random

import pytest
from benchmark_modules import load

summ = load("smc_summary")


def test_mean_and_standard_error_by_hand():
    m, se = summ.mean_se([0.8, 0.7, 0.9])  # sd 0.1, se 0.1 / sqrt(3)
    assert m == pytest.approx(0.8) and se == pytest.approx(0.1 / math.sqrt(3))
    assert math.isnan(summ.mean_se([0.5])[1])


def test_mcnemar_exact_by_hand():
    a = "1" * 8 + "0" * 2 + "1" * 5  # 8 only a, 2 only b, 5 both
    b = "0" * 8 + "1" * 2 + "1" * 5
    assert summ.discordant(a, b) == (8, 2)
    # 2 x P(Bin(10, 1/2) <= 2) = 2 x (1 + 10 + 45) / 1024
    assert summ.mcnemar_exact(a, b) == pytest.approx(112 / 1024)
    assert summ.mcnemar_exact(b, a) == pytest.approx(112 / 1024)
    assert summ.mcnemar_exact("1100", "1100") == 1.0
    with pytest.raises(ValueError, match="same split"):
        summ.discordant("10", "1")


def test_bootstrap_degenerate_and_mixed_cases():
    obs, (lo, hi), p = summ.paired_bootstrap([("1111", "0000"), ("11", "00")], draws=200)
    assert (obs, lo, hi, p) == (1.0, 1.0, 1.0, 0.0)
    obs, (lo, hi), p = summ.paired_bootstrap([("1010", "1010")], draws=200)
    assert (obs, lo, hi, p) == (0.0, 0.0, 0.0, 1.0)
    a, b = "1" * 30 + "0" * 10 + "1" * 60, "0" * 30 + "1" * 10 + "1" * 60
    obs, (lo, hi), p = summ.paired_bootstrap([(a, b)], draws=500)
    assert obs == pytest.approx(0.2) and lo < 0.2 < hi and p < 0.05


def _row(ckpt, method, decoder, val, correct, weight="none"):
    return dict(checkpoint=ckpt, method=method, weight=weight, decoder=decoder, calls=64,
                particles_k=4, setting={}, validation=val,
                test=correct.count("1") / len(correct), correct=correct)  # fmt: skip


def test_the_baseline_is_chosen_on_validation_not_on_test():
    # per checkpoint, independent "a" wins validation and "b" wins test: the honest pair is
    # SMC - a (+50 points), the post-hoc one SMC - b (0 points)
    rows = []
    for c in ("c1", "c2"):
        rows += [_row(c, "independent", "a", 0.9, "1100"),
                 _row(c, "independent", "b", 0.5, "1111"),
                 _row(c, "smc", "best", 0.8, "1111", weight="verifier")]  # fmt: skip
    table = "\n".join(summ.paired_table(rows))
    lines = [line for line in table.splitlines() if line.startswith("| SMC verifier")]
    honest = next(line for line in lines if "chosen on validation" in line)
    assert "+50.0 / +50.0" in honest and "vs independent / a" in honest
    post_hoc = next(line for line in lines if "post hoc" in line)
    assert "+0.0 / +0.0" in post_hoc


tune = load("smc_tune")


def test_grids_joined_by_plus_are_unioned_without_repeats():
    got = tune.parse_groups(["weight=verifier", "soft=0,0.5", "+", "weight=qhalt,verifier",
                             "soft=0"])  # fmt: skip
    assert got == [{"weight": "verifier", "soft": 0.0}, {"weight": "verifier", "soft": 0.5},
                   {"weight": "qhalt", "soft": 0.0}]  # fmt: skip


def test_per_weight_tuning_gives_every_decoder_the_setting_its_best_decoder_won():
    s1, s2 = {"noise": 0.3}, {"noise": 0.6}
    scored = {
        ("smc", "verifier", "best"): [(0.5, "smc", s1), (0.6, "smc", s2)],
        ("smc", "verifier", "first_verified"): [(0.9, "smc", s1), (0.7, "smc", s2)],
        ("independent", "none", "vote"): [(0.1, "independent", s1), (0.2, "independent", s2)],
    }
    out = tune._per_run(scored)
    # s1's best decoder scored 0.9 > s2's 0.7: both decoders run s1, each with its own score
    assert out[("smc", "verifier", "best")] == [(0.5, "smc", s1)]
    assert out[("smc", "verifier", "first_verified")] == [(0.9, "smc", s1)]
    assert out[("independent", "none", "vote")] == scored[("independent", "none", "vote")]


def test_tables_scored_by_different_metrics_are_not_mixed(tmp_path):
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    a.write_text(json.dumps(dict(_row("c1", "independent", "a", 0.9, "10"), headline="exact")))
    b.write_text(json.dumps(dict(_row("c2", "independent", "a", 0.9, "10"), headline="verified")))
    assert "test % = exact" in summ.summary([a])
    with pytest.raises(SystemExit, match="scored by exact and verified"):
        summ.summary([a, b])


def _write(path, rows) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def _rows(ckpts=("c1", "c2", "c3"), **extra) -> list[dict]:
    rows = []
    for i, c in enumerate(ckpts):
        rows += [dict(_row(c, "independent", "a", 0.9, "1100" if i else "1000"), **extra),
                 dict(_row(c, "smc", "best", 0.8, "1110", weight="verifier"), **extra)]  # fmt: skip
    return rows


def test_a_file_given_twice_counts_once_and_a_conflicting_copy_is_refused(tmp_path):
    """Rows found twice (a glob that also matched a copy) must not double the checkpoints:
    the SE over checkpoints shrank by sqrt(2) when they did."""
    a = tmp_path / "a.jsonl"
    _write(a, _rows())
    once = summ.summary([a])
    assert summ.summary([a, a]) == once
    assert "| independent / a | 64 | 41.7 ± 8.3 |" in once  # 25, 50, 50 over 3 checkpoints
    other = _rows()
    other[0]["test"] = 0.5
    b = tmp_path / "b.jsonl"
    _write(b, other)
    with pytest.raises(SystemExit, match="two different K=4 rows of c1 / independent"):
        summ.summary([a, b])


def test_rows_of_different_tune_setups_are_never_pooled(tmp_path):
    """Two tuned files of one K from different task overrides (smc_tune records each row's
    setup) are refused; rows from before the setup was recorded still join."""
    a, b, old = tmp_path / "a.jsonl", tmp_path / "b.jsonl", tmp_path / "old.jsonl"
    setup = dict(task_set=["task.num_blanks=24"], test_size=256, test_rows=128, sup_steps=None)
    _write(a, _rows(("c1",), setup=setup))
    _write(b, _rows(("c2",), setup=dict(setup, task_set=["task.num_blanks=18"])))
    _write(old, _rows(("c3",)))
    assert "2 checkpoints: c1, c3" in summ.summary([a, old])
    with pytest.raises(SystemExit, match="different smc_tune setups"):
        summ.summary([a, b])
    big = tmp_path / "k16.jsonl"  # the cross-K table pairs the same puzzles too
    _write(big, [dict(r, particles_k=16) for r in _rows(("c1",), setup=dict(setup, test_rows=64))])
    with pytest.raises(SystemExit, match="K=4 and K=16 rows come from different"):
        summ.summary([a, big])


def test_mcnemar_equals_scipys_exact_binomial_test():
    binomtest = pytest.importorskip("scipy.stats").binomtest
    rng = random.Random(0)
    for _ in range(100):
        n = rng.randint(1, 40)
        a = "".join(rng.choice("01") for _ in range(n))
        b = "".join(rng.choice("01") for _ in range(n))
        x, y = summ.discordant(a, b)
        want = 1.0 if x + y == 0 else binomtest(x, x + y, 0.5).pvalue
        assert summ.mcnemar_exact(a, b) == pytest.approx(want, abs=1e-12)


def test_the_post_hoc_baseline_is_a_decoder_every_checkpoint_has():
    # c2 lacks decoder "b" (a partial tune): its sum over one checkpoint is no mean, and the
    # lookup of "b" at c2 raised StopIteration
    rows = [_row("c1", "independent", "a", 0.9, "1100"),
            _row("c1", "independent", "b", 0.5, "1111"),
            _row("c2", "independent", "a", 0.9, "1110")]  # fmt: skip
    rows += [_row(c, "smc", "best", 0.8, "1111", weight="verifier") for c in ("c1", "c2")]
    post_hoc = [line for line in summ.paired_table(rows) if "post hoc" in line]
    assert post_hoc and all("independent / a (best mean test" in line for line in post_hoc)
    only_b = [_row("c1", "independent", "b", 0.5, "1111"),
              _row("c2", "independent", "a", 0.9, "1110"),
              _row("c1", "smc", "best", 0.8, "1111", weight="verifier")]  # fmt: skip
    table = summ.paired_table(only_b)  # no decoder on both: no post-hoc line, no crash
    assert not [line for line in table if "post hoc" in line]
    assert [line for line in table if "chosen on validation" in line]
