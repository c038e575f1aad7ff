"""SMC against independent runs over several checkpoints, from smc_tune's tuned rows.

Reads the ``tuned-K<K>*.jsonl`` files of ``benchmarks/smc_tune.py`` (one row per checkpoint x
(method, weight, decoder), each at its setting chosen on validation, with the test puzzles
it solved; files of the same K are joined: a row found twice counts once, rows of different
smc_tune setups are refused) and prints, as markdown:

- per row: test accuracy as mean over checkpoints +- standard error, each checkpoint's value,
  the settings chosen, distinct final answers, mean ESS, resampling events, and coverage
  (the share of test puzzles where some particle at some weighted step had a verified
  answer: what a perfect selector could reach);
- the paired difference SMC minus the best independent method, where both are chosen on
  validation per checkpoint (SMC: per weight and over all weights, its best decoder;
  independent: its best decoder): per checkpoint, mean +- SE over checkpoints, and over the
  pooled puzzles x checkpoints with McNemar's exact test and a bootstrap (puzzles resampled
  within each checkpoint) 95% interval and two-sided p-value; the same difference against
  the independent decoder with the best mean *test* score (a post-hoc, harder baseline);
- with a K=4 and a K=16 file: SMC at K=4 against best-of-16 by the same weight (its final
  answers), and against the independent K=16 runs' all-step ``first_verified``.

    python benchmarks/smc_summary.py benchmarks/results/smc-tune/tuned-K16.jsonl \\
        --out benchmarks/results/smc-tune/TABLE.md

>>> [round(x, 4) for x in mean_se([1.0, 2.0, 3.0])]
[2.0, 0.5774]
>>> mcnemar_exact("1110", "0001")   # 3 pairs only the first solved, 1 only the second
0.625
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from collections import defaultdict
from pathlib import Path

# The (weight, decoder) of the independent run that best-of-K by a weight means.
BEST_OF = {"verifier": "verifier", "qhalt": "qhalt", "both": "verifier"}


def mean_se(values: list[float]) -> tuple[float, float]:
    """Mean and standard error (sample sd / sqrt n; nan below two values)."""
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, math.nan
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, math.sqrt(var / n)


def discordant(a: str, b: str) -> tuple[int, int]:
    """(puzzles only ``a`` solved, puzzles only ``b`` solved) of two 0/1 strings."""
    if len(a) != len(b):
        raise ValueError(f"paired rows of {len(a)} and {len(b)} puzzles: pair the same split")
    only_a = sum(x == "1" and y == "0" for x, y in zip(a, b, strict=True))
    only_b = sum(x == "0" and y == "1" for x, y in zip(a, b, strict=True))
    return only_a, only_b


def mcnemar_exact(a: str, b: str) -> float:
    """Two-sided exact McNemar p-value: the discordant pairs as Binomial(n, 1/2)."""
    only_a, only_b = discordant(a, b)
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


def paired_bootstrap(pairs: list[tuple[str, str]], *, draws: int = 2000, seed: int = 0):
    """Mean difference a - b over all puzzles of all checkpoints (each pair one
    checkpoint's 0/1 strings), its 95% bootstrap interval and two-sided p-value, resampling
    puzzles within each checkpoint (the checkpoints themselves held fixed)."""
    rng = random.Random(seed)
    diffs = [[int(x) - int(y) for x, y in zip(a, b, strict=True)] for a, b in pairs]
    total = sum(len(d) for d in diffs)
    observed = sum(map(sum, diffs)) / total
    stats = []
    for _ in range(draws):
        s = sum(sum(rng.choices(d, k=len(d))) for d in diffs)
        stats.append(s / total)
    stats.sort()
    low, high = stats[int(0.025 * draws)], stats[int(0.975 * draws) - 1]
    below = sum(s <= 0 for s in stats) / draws
    above = sum(s >= 0 for s in stats) / draws
    return observed, (low, high), min(1.0, 2 * min(below, above))


def load(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _label(r: dict) -> str:
    if r["method"] == "unroll":
        return f"unroll {r['decoder']}"
    if r["method"] == "independent":
        return f"independent / {r['decoder']}"
    return f"SMC {r['weight']} / {r['decoder']}"


def _pct(x: float) -> str:
    return "-" if x is None or math.isnan(x) else f"{100 * x:.1f}"


def _by_checkpoint(rows: list[dict]) -> dict[str, list[dict]]:
    out = defaultdict(list)
    for r in rows:
        out[r["checkpoint"]].append(r)
    return dict(out)


def _setting(s: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in s.items() if k != "weight") or "-"


def _mean(rs: list[dict], field: str):
    vals = [r[field] for r in rs if r.get(field) is not None]
    return sum(vals) / len(vals) if vals else None


def method_table(rows: list[dict]) -> list[str]:
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(_label(r), []).append(r)
    ckpts = list(_by_checkpoint(rows))
    out = [
        "| method | calls | test % (mean ± SE) | per checkpoint | settings | distinct | ESS "
        "| resampled | coverage % |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label, rs in groups.items():
        m, se = mean_se([r["test"] for r in rs])
        per = " / ".join(_pct(next((r["test"] for r in rs if r["checkpoint"] == c), None))
                         for c in ckpts)  # fmt: skip
        sets = "; ".join(dict.fromkeys(_setting(r["setting"]) for r in rs))
        cov = [r["covered"].count("1") / len(r["covered"]) for r in rs if "covered" in r]
        ess, res = _mean(rs, "mean_ess"), _mean(rs, "resampled_steps")
        dist = _mean(rs, "distinct_answers")
        out.append(
            f"| {label} | {rs[0]['calls']} | {_pct(m)} ± {_pct(se)} | {per} | {sets} | "
            f"{'-' if dist is None else f'{dist:.1f}'} | {'-' if ess is None else f'{ess:.1f}'} "
            f"| {'-' if res is None else f'{res:.1f}'} | "
            f"{_pct(sum(cov) / len(cov)) if cov else '-'} |"
        )
    return out


def _best(rs: list[dict], field: str) -> dict:
    """The row with the highest ``field`` (ties: the first, in the file's order)."""
    return max(rs, key=lambda r: r[field])


def paired_lines(name: str, pairs: list[tuple[dict, dict]]) -> str:
    """One markdown row: a - b per checkpoint, over checkpoints, over pooled puzzles."""
    per = [a["test"] - b["test"] for a, b in pairs]
    m, se = mean_se(per)
    bits = [(a["correct"], b["correct"]) for a, b in pairs]
    only_a = sum(discordant(x, y)[0] for x, y in bits)
    only_b = sum(discordant(x, y)[1] for x, y in bits)
    pooled = "".join(x for x, _ in bits), "".join(y for _, y in bits)
    obs, (lo, hi), p_boot = paired_bootstrap(bits)
    chosen = ", ".join(dict.fromkeys(f"{_label(a)} vs {_label(b)}" for a, b in pairs))
    return (
        f"| {name} | {' / '.join(f'{100 * d:+.1f}' for d in per)} | {100 * m:+.1f} ± "
        f"{_pct(se)} | {100 * obs:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] | "
        f"{only_a}:{only_b} | {mcnemar_exact(*pooled):.3g} | {p_boot:.3g} | {chosen} |"
    )


def paired_table(rows: list[dict]) -> list[str]:
    by = _by_checkpoint(rows)
    indep = {c: [r for r in rs if r["method"] == "independent"] for c, rs in by.items()}
    smc = {c: [r for r in rs if r["method"] == "smc"] for c, rs in by.items()}
    weights = list(dict.fromkeys(r["weight"] for rs in smc.values() for r in rs))
    # the post-hoc baseline: one independent decoder, the best mean test over checkpoints
    # among the decoders every checkpoint has (a sum over fewer checkpoints is no mean)
    present = [{r["decoder"] for r in rs} for rs in indep.values() if rs]
    decoders = [d for d in dict.fromkeys(r["decoder"] for rs in indep.values() for r in rs)
                if all(d in p for p in present)]  # fmt: skip
    strongest = max(decoders, default=None, key=lambda d: sum(
        r["test"] for rs in indep.values() for r in rs if r["decoder"] == d))  # fmt: skip
    out = [
        "| SMC minus | per checkpoint (points) | mean ± SE over checkpoints | pooled puzzles, "
        "bootstrap 95% | only SMC : only other | McNemar p | bootstrap p | rows paired |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for w in [*weights, "any"]:
        chosen = {c: [r for r in rs if w in ("any", r["weight"])] for c, rs in smc.items()}
        for base in ("validation", "test") if strongest else ("validation",):
            pairs = []
            for c in by:
                if not chosen[c] or not indep[c]:
                    continue
                a = _best(chosen[c], "validation")
                if base == "validation":
                    b = _best(indep[c], "validation")
                else:
                    b = next(r for r in indep[c] if r["decoder"] == strongest)
                pairs.append((a, b))
            if pairs:
                what = ("best independent, chosen on validation" if base == "validation"
                        else f"independent / {strongest} (best mean test: post hoc)")  # fmt: skip
                out.append(paired_lines(f"SMC {w} (decoder by validation) minus {what}", pairs))
    # final answers only, the comparison of the earlier measurements: SMC's final pick
    # against best-of-K by the same weight (qhalt: neither side consults the verifier)
    for w in weights:
        mine = "best" if w == "qhalt" else "verified"
        pairs = []
        for c in by:
            a = [r for r in smc[c] if r["weight"] == w and r["decoder"] == mine]
            b = [r for r in indep[c] if r["decoder"] == BEST_OF[w]]
            if a and b:
                pairs.append((a[0], b[0]))
        if pairs:
            out.append(paired_lines(f"SMC {w} / {mine} minus independent / {BEST_OF[w]} "
                                    "(final answers only)", pairs))  # fmt: skip
    return out


def cross_k_table(small: list[dict], large: list[dict]) -> list[str]:
    """SMC at the small K against the independent runs at the large K, decoder for decoder
    (see the comments), paired per checkpoint."""
    out = [
        "| SMC K=small minus best-of-K=large, same weight | per checkpoint (points) | mean ± SE "
        "| pooled puzzles, bootstrap 95% | only SMC : only other | McNemar p | bootstrap p "
        "| rows paired |",
        "|---|---|---|---|---|---|---|---|",
    ]
    bs, bl = _by_checkpoint(small), _by_checkpoint(large)
    weights = dict.fromkeys(r["weight"] for r in small if r["method"] == "smc")
    # like for like: SMC's final pick against best-of-K by the same weight (qhalt: neither
    # consults the verifier), and SMC's first_verified against the runs' first_verified
    final = {"verifier": "verified", "both": "verified", "qhalt": "best"}
    combos = [(w, final[w], BEST_OF[w]) for w in weights]
    combos += [(w, "first_verified", "first_verified") for w in weights]
    for w, mine, base in combos:
        pairs = []
        for c in bs:
            a = [r for r in bs[c] if r["method"] == "smc" and r["weight"] == w
                 and r["decoder"] == mine]  # fmt: skip
            b = [r for r in bl.get(c, []) if r["method"] == "independent"
                 and r["decoder"] == base]  # fmt: skip
            if a and b:
                pairs.append((a[0], b[0]))
        if pairs:
            k_s, k_l = pairs[0][0]["particles_k"], pairs[0][1]["particles_k"]
            out.append(paired_lines(f"SMC {w} / {mine} K={k_s} minus independent K={k_l} / "
                                    f"{base}", pairs))  # fmt: skip
    return out


def _join(files: list[Path]) -> dict[int, list[dict]]:
    """{K: rows} of the files: a row found twice (a file given twice, a copy) counts once if
    equal and is refused if not; rows of one K from different ``setup``s (task overrides,
    test rows, supervision steps: smc_tune records it) are refused, never pooled."""
    tables: dict[int, dict[tuple, tuple[dict, Path]]] = {}
    for f in files:  # files of one K (e.g. one per checkpoint) are joined
        for r in load(f):
            which = (r["checkpoint"], r["method"], r["weight"], r["decoder"])
            old = tables.setdefault(r["particles_k"], {}).get(which)
            if old is not None and old[0] != r:
                k = r["particles_k"]
                raise SystemExit(f"smc_summary: {old[1]} and {f} hold two different K={k} "
                                 f"rows of {' / '.join(which)}: keep one")  # fmt: skip
            tables[r["particles_k"]].setdefault(which, (r, f))
    out = {}
    for k, rows in tables.items():
        _one_setup([(r, f) for r, f in rows.values()], f"the K={k} rows")
        out[k] = [r for r, _ in rows.values()]
    return out


def _one_setup(rows: list[tuple[dict, Path]], what: str) -> None:
    """Refuse rows whose recorded setups differ (rows from before smc_tune recorded one
    join any)."""
    seen: dict[str, Path] = {}
    for r, f in rows:
        if r.get("setup") is not None:
            seen.setdefault(json.dumps(r["setup"], sort_keys=True), f)
    if len(seen) > 1:
        (a, fa), (b, fb) = list(seen.items())[:2]
        raise SystemExit(f"smc_summary: {what} come from different smc_tune setups ({fa}: "
                         f"{a}; {fb}: {b}): summarise one setup at a time")  # fmt: skip


def summary(files: list[Path]) -> str:
    tables = _join(files)
    ks = sorted(tables)
    for small in ks:  # the cross-K tables pair the same puzzles
        for large in ks:
            if small < large:
                both = [(r, Path(f"K={k}")) for k in (small, large) for r in tables[k]]
                _one_setup(both, f"the K={small} and K={large} rows")
    lines = []
    for k, rows in sorted(tables.items()):
        ckpts = list(_by_checkpoint(rows))
        metrics = list(dict.fromkeys(str(r.get("headline", "?")) for r in rows))
        if len(metrics) > 1:  # smc_tune --metric: one table's test % means one thing
            raise SystemExit(f"smc_summary: the K={k} rows are scored by {' and '.join(metrics)}"
                             ": summarise the tables of one --metric at a time")  # fmt: skip
        metric = metrics[0]
        lines += [f"## K = {k} ({len(ckpts)} checkpoints: {', '.join(ckpts)}; test % = {metric})",
                  ""]  # fmt: skip
        lines += method_table(rows) + [""]
        lines += paired_table(rows) + [""]
    for small in ks:
        for large in ks:
            if small < large:
                lines += [f"## SMC at K = {small} against best-of-{large}", ""]
                lines += cross_k_table(tables[small], tables[large]) + [""]
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("tables", nargs="+", type=Path, help="smc_tune's tuned-K<K>.jsonl files")
    p.add_argument("--out", type=Path, default=None, help="also write the markdown here")
    args = p.parse_args(argv)
    text = summary(args.tables)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    sys.exit(main())
