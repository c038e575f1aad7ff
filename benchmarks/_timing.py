"""Side-by-side timing: interleave the contenders, repeat, report medians and ratios."""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch


def parse_with_threads(parser: argparse.ArgumentParser) -> argparse.Namespace:
    """Add ``--threads`` (default 1), parse, and set torch's thread count.

    One thread by default: with two cores shared with other work, torch's spinning worker
    threads make multi-threaded timings hostage to the load; ratios stay fair either way.
    """
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    return args


def median_times(contenders: dict[str, Callable[[], object]], repeats: int, warmup: int = 1):
    """Run each contender ``warmup`` then ``repeats`` times, round-robin; median seconds each.

    The order alternates between rounds, so neither contender always runs first (a warm
    allocator or cache would otherwise favour whoever follows).
    """
    return median_wall_and_cpu(contenders, repeats, warmup)[0]


def median_wall_and_cpu(
    contenders: dict[str, Callable[[], object]], repeats: int, warmup: int = 1
) -> tuple[dict[str, float], dict[str, float]]:
    """``median_times``' rounds, timed twice: (wall-clock medians, CPU-time medians).

    CPU time is ``time.process_time`` (every thread of this process), so on a shared machine
    it leaves out the time the scheduler gave other processes, which wall-clock ratios between
    contenders timed at different moments pick up as noise. At one torch thread it is the
    step's own work; with more threads it sums them (compare it with wall time only at one).
    """
    for _ in range(warmup):
        for fn in contenders.values():
            fn()
    wall: dict[str, list[float]] = {name: [] for name in contenders}
    cpu: dict[str, list[float]] = {name: [] for name in contenders}
    order = list(contenders.items())
    for r in range(repeats):
        for name, fn in order if r % 2 == 0 else order[::-1]:
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    median = lambda d: {name: statistics.median(ts) for name, ts in d.items()}  # noqa: E731
    return median(wall), median(cpu)
