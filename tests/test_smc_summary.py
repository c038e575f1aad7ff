"""benchmarks/smc_summary.py's statistics against hand-computed cases, and smc_tune's grid
union and per-weight tuning."""

from __future__ import annotations

import json
import math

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
