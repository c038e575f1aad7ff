"""Side-by-side timing: interleave the contenders, repeat, report medians and ratios."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_times(contenders: dict[str, Callable[[], object]], repeats: int, warmup: int = 1):
    """Run each contender ``warmup`` then ``repeats`` times, round-robin; median seconds each."""
    for _ in range(warmup):
        for fn in contenders.values():
            fn()
    times: dict[str, list[float]] = {name: [] for name in contenders}
    for _ in range(repeats):
        for name, fn in contenders.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}
