"""Maze generation: throughput, the shortest-path-length distribution, and proxy thresholds.

Prints, on one core (``workers=1``, torch at one thread):

1. Percentiles of the shortest S-G path length (moves) of *unfiltered* mazes, by grid size:
   uniform wall count in [0.3, 0.5] x cells, uniform walls, S and G uniform among the free
   cells, over the pairs where G is reachable; plus P(length > m) per uniform pair (reachable
   or not) and the share of starts with any goal farther than m. Each BFS from a random start
   counts the goals at every distance, so ``--starts`` searches weigh every goal.
2. Mazes per second of the exact sampler at 30x30 with the 110 filter (a short run), and at
   the proxy sizes 10x10 and 15x15 with thresholds at the 99.9th percentile of (1), per
   wall-clock second and per CPU second of this process (steadier on a shared machine).
3. The histogram of generated path lengths at 30x30 (the notes: accepted lengths 111-129).

    python benchmarks/maze_generation.py                      # about 2 minutes on one core
    python benchmarks/maze_generation.py --starts 300000 --mazes30 200 --proxy 1000
    python benchmarks/maze_generation.py --skip30             # percentiles and proxies only

Measured (the second command, a 2-core machine shared with other jobs): percentiles of the
unfiltered length p99 / p99.9 = 20 / 26 (10x10), 32 / 41 (15x15), 44 / 57 (20x20), 68 / 88
(30x30); at 30x30 P(length > 110) = 1.35e-5 per uniform pair, 0.04% of starts have a goal
that far (the notes: 1.5e-5, 0.04-0.17%, p99.9 about 89). Exact sampler, per CPU second of
one core: 129 mazes (10x10, > 26), 89 (15x15, > 41), 1.5-2.1 (30x30, > 110: 2000 mazes in
about 20 CPU minutes); 200 mazes at 30x30 had lengths 111..143, median 115, 190 of them in
111..129.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import parse_with_threads  # noqa: E402

from rimppl.tasks.maze import bitboard as bb  # noqa: E402
from rimppl.tasks.maze.generate import draw_candidates, generate_split  # noqa: E402


def length_distribution(size: int, starts: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Over uniform (walls, S) draws: P(d(S, G) = d) for G uniform among the other free cells
    (index d; the last entry is 'unreachable'), and each start's eccentricity (its largest
    finite distance)."""
    rng = np.random.default_rng([seed, 0xB3])
    cells = size * size
    mass = np.zeros(cells + 1)
    ecc, done = [], 0
    while done < starts:
        cand = draw_candidates(rng, size)
        n = min(len(cand.start), starts - done)
        walls, start = cand.walls[:n], cand.start[:n]
        weight = 1.0 / (cells - walls.sum(1) - 1)  # (n,) probability of each other free cell
        unseen = bb.pack(~walls.reshape(n, size, size))
        frontier = bb.cell_bits(start, size)
        unseen &= ~frontier
        reached = np.zeros(n)
        last = np.zeros(n, dtype=np.int64)
        level = 0
        while frontier.any():
            level += 1
            frontier = bb.expand(frontier, unseen)
            unseen ^= frontier
            count = bb.popcount(frontier)
            mass[level] += (count * weight).sum()
            reached += count
            last[count > 0] = level
        mass[-1] += ((cells - walls.sum(1) - 1 - reached) * weight).sum()  # unreachable goals
        ecc.append(last)
        done += n
    return mass / starts, np.concatenate(ecc)


def percentiles(mass: np.ndarray, qs=(50, 90, 99, 99.5, 99.9)) -> dict[float, int]:
    """Percentiles of the length among reachable pairs (the smallest d with CDF >= q)."""
    reachable = mass[:-1] / mass[:-1].sum()
    cdf = np.cumsum(reachable)
    return {q: int(np.searchsorted(cdf, q / 100 - 1e-12)) for q in qs}


def throughput(size: int, min_path: int, count: int) -> tuple[float, float, np.ndarray]:
    """Mazes per wall-clock second and per CPU second (the latter barely moves when other
    jobs share the cores), and the lengths generated."""
    t0, c0 = time.perf_counter(), time.process_time()
    mazes = generate_split(size, min_path, count, seed=0, split="test")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return count / wall, count / cpu, mazes.ratings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--starts", type=int, default=100_000, help="BFS starts per size")
    parser.add_argument("--mazes30", type=int, default=12, help="30x30 mazes to time")
    parser.add_argument("--proxy", type=int, default=300, help="proxy mazes to time per size")
    parser.add_argument("--skip30", action="store_true", help="no 30x30 generation run")
    args = parse_with_threads(parser)

    print(f"1. shortest-path length of unfiltered mazes ({args.starts} starts per size)")
    print("size  p50  p90  p99  p99.5  p99.9  max | P(len > m) per pair  starts with a far goal")
    thresholds = {10: 26, 15: 40, 20: 52, 30: 110}
    chosen = {}
    for size in (10, 15, 20, 30):
        mass, ecc = length_distribution(size, args.starts)
        p = percentiles(mass)
        m = thresholds[size]
        tail = mass[m + 1 : -1].sum()
        print(
            f"{size:4d} {p[50]:4d} {p[90]:4d} {p[99]:4d} {p[99.5]:6d} {p[99.9]:6d} "
            f"{int(ecc.max()):4d} | m={m:3d}: {tail:.2e}  {np.mean(ecc > m):.2%}"
        )
        chosen[size] = p[99.9]
    print(f"   reachable share of uniform pairs at 30x30: {1 - mass[-1]:.3f}")

    print("\n2. exact sampler, one core")
    runs = [(10, chosen[10], args.proxy), (15, chosen[15], args.proxy)]
    if not args.skip30:
        runs.append((30, 110, args.mazes30))
    for size, m, count in runs:
        rate, cpu_rate, ratings = throughput(size, m, count)
        hist = Counter(ratings.tolist())
        print(
            f"{size}x{size} length > {m}: {rate:8.2f} mazes/s wall, {cpu_rate:8.2f} per CPU s "
            f"({count} mazes, lengths {ratings.min()}..{ratings.max()}, "
            f"median {int(np.median(ratings))})"
        )
        if size == 30:
            print("\n3. generated lengths at 30x30 (notes: accepted lengths 111-129)")
            for length in sorted(hist):
                print(f"   {length:4d} {'#' * hist[length]} {hist[length]}")


if __name__ == "__main__":
    main()
