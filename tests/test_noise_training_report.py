"""benchmarks/noise_training.py's report: the paired column and issue 15's target lines,
on eval records made here (two variants, three seeds), checked against sums by hand."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).parent.parent / "benchmarks" / "noise_training.py"
DECODERS = ("vote", "verified", "best_value")  # verified needs the verifier


def _rows(exact: dict) -> list[dict]:
    """Rows of every (method, weight, decoder) the report reads; exact by key, else 0.5."""
    rows = [dict(method="one noisy run", weight="none", decoder="-", calls=48)]
    for method, weight in (("smc", "verifier"), ("smc", "value"), ("independent", "none")):
        rows += [dict(method=method, weight=weight, decoder=d, calls=768) for d in DECODERS]
    for r in rows:
        r["exact"] = exact.get(f"{r['method']} | {r['weight']} | {r['decoder']}", 0.5)
        r["sigma"] = 0.3
    return rows


def _run(variant: str, seed: int, unroll: float, test: dict, val: dict, auroc: tuple) -> dict:
    test_rows, val_rows = _rows(test), _rows(val)
    return {
        "variant": variant, "seed": seed, "blanks": 24, "test_rows": 10, "validation_rows": 5,
        "sup_steps": 2, "sigmas": [0.3], "particles": 16,
        "unroll_exact_per_step": [0.1, unroll],
        "alignment": {"value_auroc": [auroc[0], 0.9], "q_halt_auroc": [auroc[1], 0.8]},
        "tuned": {f"{r['method']} | {r['weight']} | {r['decoder']}": r for r in test_rows},
        "all": {"test": {"0.3": test_rows}, "validation": {"0.3": val_rows}},
    }  # fmt: skip


def test_the_report_pairs_seeds_and_chooses_decoders_on_validation(tmp_path):
    folder = tmp_path / "eval"
    folder.mkdir()
    for seed, (plain, noisy) in enumerate([(0.50, 0.52), (0.60, 0.61), (0.40, 0.46)]):
        # Validation says smc/value's best decoder is vote (0.9) though best_value scores
        # higher on the test (0.99): the target must read vote's test figure, 0.7 + seed/100.
        test = {
            "smc | value | vote": 0.70 + seed / 100,
            "smc | value | best_value": 0.99,
            "smc | verifier | verified": 0.72,
            "one noisy run | none | -": noisy + 0.01,
        }
        val = {"smc | value | vote": 0.9, "smc | value | best_value": 0.1,
               "smc | value | verified": 1.0, "smc | verifier | verified": 0.8}  # fmt: skip
        for variant, unroll, auroc in (("plain", plain, (0.6, 0.7)), ("noisy", noisy, (0.8, 0.7))):
            run = _run(variant, seed, unroll, test, val, auroc)
            (folder / f"{variant}-s{seed}.json").write_text(json.dumps(run))
    argv = [sys.executable, str(BENCH), "--phase", "report", "--results", str(tmp_path)]
    out = subprocess.run(argv, capture_output=True, text=True, check=True).stdout
    # unroll: noisy - plain = +2, +1, +6 points: mean +3.0, s.e. sqrt(7)/sqrt(3) = 1.53
    assert "| unroll (deterministic) | - | - | no | - | 50.0 ± 5.8 | 53.0 ± 4.4 | +3.0 ± 1.5" in out
    assert "one noisy run minus its deterministic unroll: +1.0 ± 0.0" in out
    assert "noise-trained unroll minus plain unroll: +3.0 ± 1.5" in out
    # value SMC chosen on validation (vote: 70, 71, 72) minus verifier SMC (verified: 72):
    # -1.0 points on average; verified (1.0 on validation) needs the verifier, so is not taken
    assert (
        "noisy: SMC by the value alone (no verifier anywhere) minus SMC by the verifier: -1.0"
        in out
    )
    assert (
        "plain: value AUROC minus q_halt's at the step where it is smallest (2 steps): -0.1000"
        in out
    )
    assert (
        "noisy: value AUROC minus q_halt's at the step where it is smallest (2 steps): +0.1000"
        in out
    )
    assert "chosen on validation" in out


def test_the_maze_report_holds_the_value_smc_to_the_longest_unroll(tmp_path):
    """On Maze the value's SMC must beat the unroll given K times the steps (issue 15): the
    line reads the unroll row with the most calls, per seed, and "above" is strict."""
    folder = tmp_path / "eval"
    folder.mkdir()
    for seed, long_unroll in enumerate([0.60, 0.70]):
        for variant in ("plain", "noisy"):
            run = _run(variant, seed, 0.5, {"smc | value | vote": 0.65 + seed / 10}, {}, (0.6, 0.6))
            run.update(preset="maze-cpu", blanks=None)
            for steps, calls, exact in ((2, 12, 0.5), (32, 192, long_unroll)):
                row = dict(method="unroll", weight="-", decoder=f"{steps} steps", calls=calls,
                           exact=exact, sigma=0.3)  # fmt: skip
                run["tuned"][f"unroll | - | {steps} steps"] = row
                for split in run["all"].values():
                    split["0.3"].append(row)
            (folder / f"{variant}-s{seed}.json").write_text(json.dumps(run))
    argv = [sys.executable, str(BENCH), "--phase", "report", "--results", str(tmp_path)]
    out = subprocess.run(argv, capture_output=True, text=True, check=True).stdout
    assert out.startswith("# Plain vs noise-trained maze-cpu (issue 15)")
    assert "Test: 10 mazes; validation 5 rows apart from it" in out
    # value SMC (vote, chosen on validation: every decoder 0.5 there, vote listed first):
    # 65, 75 against the 32-step unroll's 60, 70: +5.0 +- 0.0 points, strictly above 0
    assert ("noisy: SMC by the value alone (no verifier anywhere) minus the unroll of 32 steps: "
            "+5.0 ± 0.0 (n=2, p ") in out  # fmt: skip
    assert "goal > +0 (the mean): met" in out
