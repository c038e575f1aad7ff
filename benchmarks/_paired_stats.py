"""Paired statistics over seeds: mean ± standard error, the paired t-test, seeds needed.

Student's t distribution is written here with ``math`` alone (the regularised incomplete beta
function by its continued fraction), and so is the t-test's exact power (the noncentral t, by
quadrature), so the benchmark needs nothing beyond the project's own dependencies;
tests/test_variant_quality.py checks both against scipy.

>>> round(t_two_sided_p(2.776445, 4), 4)        # the 5% critical value of t with 4 d.o.f.
0.05
>>> d = paired([0.80, 0.75, 0.90], [0.70, 0.72, 0.80])
>>> round(d.mean, 4), round(d.se, 4), d.n, round(d.p, 4)
(0.0767, 0.0233, 3, 0.0815)
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the incomplete beta function (modified Lentz)."""
    tiny, qab, qap, qam = 1e-300, a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        for num in (m * (b - m) * x / ((qam + 2 * m) * (a + 2 * m)),
                    -(a + m) * (qab + m) * x / ((a + 2 * m) * (qap + 2 * m))):  # fmt: skip
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """The regularised incomplete beta function I_x(a, b), 0 <= x <= 1."""
    if x <= 0.0 or x >= 1.0:
        return 0.0 if x <= 0.0 else 1.0
    log_front = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                 + a * math.log(x) + b * math.log1p(-x))  # fmt: skip
    if x < (a + 1.0) / (a + b + 2.0):  # the fraction converges fast on this side
        return math.exp(log_front) * _betacf(a, b, x) / a
    return 1.0 - math.exp(log_front) * _betacf(b, a, 1.0 - x) / b


def t_two_sided_p(t: float, df: float) -> float:
    """P(|T| >= |t|) for Student's T with ``df`` degrees of freedom."""
    return betainc(df / 2.0, 0.5, df / (df + t * t))


def t_quantile(q: float, df: float) -> float:
    """The t with P(T <= t) = q (0.5 < q < 1), by bisection on the two-sided p."""
    lo, hi = 0.0, 1.0
    while t_two_sided_p(hi, df) > 2 * (1 - q):
        hi *= 2.0
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if t_two_sided_p(mid, df) > 2 * (1 - q) else (lo, mid)
    return (lo + hi) / 2


@dataclass(frozen=True)
class Paired:
    """The paired difference a - b over n seeds: mean, its s.e., the per-seed sd, the t-test."""

    mean: float
    se: float
    sd: float
    n: int
    t: float | None
    p: float | None  # two-sided; None with fewer than 2 pairs


def mean_se(xs: list[float]) -> tuple[float, float]:
    """Mean and standard error (sample sd / sqrt(n); 0 for one value)."""
    if not xs:
        raise ValueError("mean_se of no values")
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return statistics.fmean(xs), sd / math.sqrt(len(xs))


def paired(a: list[float], b: list[float]) -> Paired:
    """The paired t-test of a against b (the same seeds, in the same order)."""
    if len(a) != len(b) or not a:
        raise ValueError(f"paired needs equally many values on both sides, got {len(a)}, {len(b)}")
    d = [x - y for x, y in zip(a, b, strict=True)]
    mean, se = mean_se(d)
    sd = se * math.sqrt(len(d))
    if len(d) < 2:
        return Paired(mean, se, sd, len(d), None, None)
    if se == 0.0:  # every seed differs by the same amount: certain, or no difference at all
        return Paired(mean, se, sd, len(d), math.copysign(math.inf, mean) if mean else 0.0,
                      0.0 if mean else 1.0)  # fmt: skip
    t = mean / se
    return Paired(mean, se, sd, len(d), t, t_two_sided_p(t, len(d) - 1))


def _phi(x: float) -> float:
    """The standard normal CDF."""
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


def t_power(effect: float, n: int, alpha: float = 0.05, intervals: int = 2000) -> float:
    """The exact power of the two-sided one-sample (paired) t-test at ``alpha`` with ``n``
    values, for a true mean ``effect`` sds from 0 (normal differences): P(|T'| > t_crit),
    T' = (Z + effect sqrt(n)) / U with U = sqrt(chi2_df / df), df = n - 1, integrated over
    U's density (Simpson) -- scipy's noncentral t, without scipy.

    >>> round(t_power(1.0, 10), 4)        # G*Power's figure for d = 1, n = 10
    0.8031
    """
    df = n - 1
    if df < 1:
        raise ValueError(f"t_power needs n >= 2 values, got {n}")
    c = t_quantile(1 - alpha / 2, df)
    delta = abs(effect) * math.sqrt(n)
    half = df / 2.0
    log_norm = math.log(2.0) + half * math.log(half) - math.lgamma(half)
    spread = 1.0 / math.sqrt(df)  # U's mass lies within a few of these of 1
    lo, hi = max(0.0, 1.0 - 12.0 * spread), 1.0 + 14.0 * spread
    h = (hi - lo) / intervals
    total = 0.0
    for i in range(intervals + 1):
        u = lo + i * h
        if u > 0.0:
            density = math.exp(log_norm + (df - 1) * math.log(u) - df * u * u / 2.0)
        else:
            density = math.exp(log_norm) if df == 1 else 0.0
        weight = 1 if i in (0, intervals) else (4 if i % 2 else 2)
        total += weight * density * (_phi(delta - c * u) + _phi(-delta - c * u))
    return total * h / 3.0


def seeds_needed(diff: float, sd: float, alpha: float = 0.05, power: float = 0.8,
                 limit: int = 100_000) -> int | None:  # fmt: skip
    """The fewest seeds (>= 2) for a two-sided paired t-test at ``alpha`` to detect a true
    difference ``diff`` with probability ``power``, given the per-seed sd of the
    differences: the smallest n whose exact power (:func:`t_power`) reaches ``power``. None:
    no difference (diff = 0) or more than ``limit``; 2 when the differences have no spread.

    >>> seeds_needed(0.02, 0.02)      # a difference as large as its spread: 10 seeds
    10
    """
    if diff == 0.0:
        return None
    if sd == 0.0:
        return 2
    effect = abs(diff) / sd
    z = statistics.NormalDist().inv_cdf
    # the normal approximation is a lower bound to start from (t's tails only add seeds)
    n = max(2, math.ceil(((z(1 - alpha / 2) + z(power)) / effect) ** 2))
    if n > limit:
        return None
    while n > 2 and t_power(effect, n - 1, alpha) >= power:
        n -= 1
    while t_power(effect, n, alpha) < power:
        n += 1
        if n > limit:
            return None
    return n
