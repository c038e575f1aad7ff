"""Hard mazes: Lehnert et al.'s random mazes, kept when the shortest path is long.

**The distribution.** For an S x S grid of C = S*S cells (outside counts as wall) a maze is

1. a wall count k uniform on the integers of [0.3 C, 0.5 C] (270..450 at 30x30; searchformer
   rounds the bounds as ``C // 10 * 3`` and ``C // 10 * 5``, the same for every C divisible
   by 10),
2. k walls placed uniformly at random (a uniform k-subset of the cells),
3. a start S and a goal G drawn uniformly among the free cells, S != G,

*conditioned on* the shortest S-G path (4-neighbour moves) being longer than ``min_path``
moves: ``min_path=110`` keeps length > 110 ("difficulty exceeds 110", the HRM filter), and
an unreachable G never qualifies. The sampler below draws *exactly* that conditional
distribution; nothing is restricted or reweighted. Rows are then deduplicated (a maze
identical to an earlier one of its split is skipped: at 30x30 a repeat is practically
impossible, on tiny grids it matters), the test split comes first and the
training split skips every wall layout of the test split, so no layout is shared between the
splits. At 30x30 the conditioning keeps about 1.5e-5 of uniform (layout, S, G) triples.

**The held-out rule** (``holdout=True``, what :class:`~rimppl.tasks.maze.task.MazeTask`
uses by default): test mazes have an even number of walls and training mazes an odd number,
each split drawing the law above conditioned on that parity (rejected at the wall-count step,
before any search, so it costs no BFS). No test split of any count, seed or ``min_path`` can
then share a layout with any training split, nor with a turned or mirrored copy of one (the
8 dihedral transforms keep the wall count), so the training split no longer skips the test
split's layouts and depends only on its own parameters. The two splits' wall counts
interleave over the same range, so neither is easier.

**How it is sampled (an exact rejection sampler, fast).**

- S first, walls after: a uniform cell S plus a uniform k-subset of the other C-1 cells has
  the same law as 1.-3. (both give every (walls, S) probability 1 / (C * binom(C-1, k))).
- Walls as bytes: each of the C-1 cells is a wall when a random byte is below t, with t drawn
  uniformly from a window [lo, hi] (p = t/256). Given their number k such walls are a uniform
  k-subset; the number itself has the known mixture-of-binomials law q(k), so keeping a draw
  with probability min_k q / q(k) (0 outside the range) makes k exactly uniform. The window
  is chosen to keep the most draws (76% at 30x30).
- The filter: a bitboard BFS from S (many mazes at once, see :mod:`bitboard`) counts the
  cells farther than ``min_path`` (n_far). Drawing G uniformly among the F-1 other free cells
  and keeping the maze when G is far accepts (walls, S) with probability n_far / (F-1) and,
  given that, gives a uniform far G. The sampler does exactly this with one uniform number,
  without drawing the (mostly rejected) G's: the same law, one BFS per (walls, S).
- The label: the shortest path of the tie rule in :mod:`bfs` (BFS scanning Down, Left, Right,
  Up; first discoverer is the parent); the rating is its length in moves.

The notes' faster recipe (keep every (walls, S) that has any far cell, then pick G among
those) would weight (walls, S) by 1 instead of n_far / (F-1) and so favour mazes with few
far goals; it is not used. ``tests/test_maze_generate.py`` enumerates every 3x3 maze and
checks the sampler against the exact law (and that the check tells the shortcut apart).
Cost: 1.5-2 mazes per CPU second at 30x30 with ``min_path=110`` (one core), over 100 per
second at 10x10 with 26 (``benchmarks/maze_generation.py``).

**Determinism.** Candidates come in chunks of a fixed size (a function of S only); chunk i of
a split draws from ``numpy.random.default_rng([seed, split key, i])`` and chunks are consumed
in order, so the output is a pure function of (size, min_path, counts, seed), whatever the
number of worker processes.

>>> test, train = generate_dataset(size=6, min_path=9, train=3, test=2, seed=0)
>>> len(train), len(test), bool((train.ratings > 9).all())
(3, 2, True)
>>> set(train.layouts()) & set(test.layouts())      # no wall layout in both splits
set()
>>> again, _ = generate_dataset(size=6, min_path=9, train=0, test=2, seed=0)
>>> bool((again.inputs == test.inputs).all())        # the test split ignores the train count
True
"""

from __future__ import annotations

import multiprocessing
import signal
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
from tqdm.auto import tqdm

from rimppl.tasks.base import TaskError
from rimppl.tasks.maze import bitboard as bb
from rimppl.tasks.maze.bfs import tie_rule_paths
from rimppl.tasks.maze.config import check_setting
from rimppl.tasks.maze.encoding import GOAL, OPEN, PATH, START, WALL, Mazes, layout_keys
from rimppl.tasks.maze.pace import Pace, Ticker, rate_text

GENERATOR_VERSION = 1  # part of cache keys: bump when the sampled distribution changes
SPLIT_KEYS = {"test": 0x7E57, "train": 0x7A1}
HOLDOUT_PARITY = {"test": 0, "train": 1}  # the held-out rule: wall counts mod 2 per split
STALL = 1000  # consecutive duplicates after which the maze space counts as exhausted


def wall_count_range(cells: int) -> tuple[int, int]:
    """The integers k with 0.3 C <= k <= 0.5 C."""
    return -(-3 * cells // 10), cells // 2


def longest_possible_path(size: int) -> int:
    """An upper bound on any shortest-path length (moves) of an S x S maze: a path visits
    distinct free cells and a maze has at most C - ceil(0.3 C) of them."""
    cells = size * size
    return cells - wall_count_range(cells)[0] - 1


def check_parameters(size: int, min_path: int, *counts: int) -> None:
    """Fail early (TaskError) on parameters no maze can satisfy: each against its setting
    (:class:`~rimppl.tasks.maze.config.MazeDataConfig`), then ``min_path`` against the
    longest path a ``size`` grid can hold."""
    check_setting("size", size, "maze size")
    check_setting("min_path", min_path, "maze min_path")
    for count in counts:
        check_setting("train", count, "maze counts")  # train and test take the same values
    bound = longest_possible_path(size)
    if min_path >= bound:
        raise TaskError(
            f"no {size}x{size} maze has a shortest path longer than {min_path} moves: "
            f"it has at most {bound + 1} free cells, so paths have at most {bound} moves; "
            f"choose min_path < {bound} (or a larger size)"
        )


def chunk_size(cells: int) -> int:
    """Candidates per chunk: about 8 MB of random bytes, 64..8192 (a function of C only)."""
    return int(np.clip(2**23 // cells, 64, 8192))


@dataclass(frozen=True)
class WallProposal:
    """Byte thresholds t in [lo, hi] and the acceptance probability of each wall count."""

    lo: int
    hi: int
    accept: np.ndarray  # (C,) float64: keep a draw with k walls with probability accept[k]
    efficiency: float  # the fraction of draws kept


@lru_cache(maxsize=16)
def wall_proposal(cells: int) -> WallProposal:
    """The window [lo, hi] of byte thresholds that keeps the most draws (module docstring)."""
    n = cells - 1  # S is never a wall
    kmin, kmax = wall_count_range(cells)
    k = np.arange(kmin, kmax + 1)
    log_fact = np.concatenate([[0.0], np.cumsum(np.log(np.arange(1, n + 1)))])
    p = np.arange(1, 256)[:, None] / 256  # (255, 1) wall probability of threshold t = 1..255
    log_pmf = log_fact[n] - log_fact[k] - log_fact[n - k] + k * np.log(p) + (n - k) * np.log1p(-p)
    pmf = np.exp(log_pmf)  # (255, K): P(k walls | t)
    csum = np.concatenate([np.zeros((1, len(k))), np.cumsum(pmf, 0)])  # prefix sums over t
    # the window must straddle the range's wall fractions; search only those ends
    lo_max = min(255, int(np.ceil(256 * kmin / n)) + 1)
    hi_min = max(1, int(np.floor(256 * kmax / n)) - 1)
    best = (-1.0, 1, 255)
    for lo in range(1, lo_max + 1):
        his = np.arange(max(lo, hi_min), 256)
        q = (csum[his] - csum[lo - 1]) / (his - lo + 1)[:, None]  # (H, K) mixture law of k
        eff = q.min(1) * len(k)
        j = int(eff.argmax())
        if eff[j] > best[0]:
            best = (float(eff[j]), lo, int(his[j]))
    eff, lo, hi = best
    q = (csum[hi] - csum[lo - 1]) / (hi - lo + 1)
    accept = np.zeros(cells)
    accept[kmin : kmax + 1] = q.min() / q
    return WallProposal(lo, hi, accept, eff)


def _far_cells(open_: np.ndarray, start: np.ndarray, min_path: int):
    """BFS on bitboards: the rows (indices) with cells farther than ``min_path`` and those
    cells (rows, S, W) bits. Rows whose search dies out early are dropped as they die."""
    frontier, unseen = start, open_ & ~start
    alive = np.arange(len(open_))
    snapshot = unseen.copy() if min_path == 0 else None  # unseen after level min_path
    rows, far = [], []
    level = 0
    while len(alive):
        level += 1
        frontier = bb.expand(frontier, unseen)
        unseen ^= frontier
        if level == min_path:
            snapshot = unseen.copy()
        if level % 8 == 0 or level >= min_path:
            dead = ~frontier.reshape(len(alive), -1).any(1)
            if dead.any():
                if snapshot is not None:  # cells found after level min_path: the far ones
                    found = snapshot[dead] & ~unseen[dead]
                    some = bb.popcount(found) > 0
                    rows.append(alive[dead][some])
                    far.append(found[some])
                live = ~dead
                frontier, unseen, alive = frontier[live], unseen[live], alive[live]
                if snapshot is not None:
                    snapshot = snapshot[live]
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros((0,) + open_.shape[1:], dtype=open_.dtype)
    rows_, far_ = np.concatenate(rows), np.concatenate(far)
    order = np.argsort(rows_)
    return rows_[order], far_[order]


@dataclass(frozen=True)
class Candidates:
    """(walls, S) draws of a chunk that passed the wall-count step: uniform wall count,
    uniform walls, uniform S among the free cells; ``u`` (n, 2) are their uniform numbers for
    the far-goal acceptance and the goal choice."""

    walls: np.ndarray  # (n, C) bool
    start: np.ndarray  # (n,) flat cell
    u: np.ndarray  # (n, 2)
    drawn: int  # draws before the wall-count step


def draw_candidates(rng: np.random.Generator, size: int, parity: int | None = None) -> Candidates:
    """One chunk of candidates (module docstring: S first, walls as thresholded bytes);
    ``parity`` 0 or 1 keeps only wall counts of that parity (the held-out rule)."""
    cells = size * size
    b = chunk_size(cells)
    prop = wall_proposal(cells)
    threshold = rng.integers(prop.lo, prop.hi + 1, b).astype(np.uint8)
    start = rng.integers(0, cells, b)
    u = rng.random((b, 3))  # wall-count acceptance, far-goal acceptance, goal choice
    noise = np.frombuffer(rng.bytes(b * cells), dtype=np.uint8).reshape(b, cells)
    walls = noise < threshold[:, None]  # (b, C)
    walls[np.arange(b), start] = False
    count = walls.sum(1)
    kept = u[:, 0] < prop.accept[count]  # the wall count is now uniform
    if parity is not None:
        kept &= count % 2 == parity  # uniform over the counts of that parity
    return Candidates(walls[kept], start[kept], u[kept, 1:], b)


def sample_chunk(
    size: int, min_path: int, seed: int, split: str, index: int, holdout: bool = False
):
    """Chunk ``index`` of a split: the accepted mazes as (inputs, labels) uint8 tokens
    (n, C), their ratings (n,), and the number of candidates drawn; ``holdout``: only the
    split's wall-count parity (the held-out rule)."""
    cells = size * size
    rng = np.random.default_rng([seed, SPLIT_KEYS[split], index])
    cand = draw_candidates(rng, size, HOLDOUT_PARITY[split] if holdout else None)
    walls, start, u = cand.walls, cand.start, cand.u
    open_ = bb.pack(~walls.reshape(-1, size, size))
    rows, far = _far_cells(open_, bb.cell_bits(start, size), min_path)
    n_far = bb.popcount(far)
    free = cells - walls[rows].sum(1)
    keep = u[rows, 0] < n_far / (free - 1)  # = P(a uniform G among the others is far)
    rows, far, n_far = rows[keep], far[keep], n_far[keep]
    far_cells = bb.unpack(far, size).reshape(len(rows), cells)
    pick = np.minimum((u[rows, 1] * n_far).astype(np.int64), n_far - 1)  # uniform far cell
    goal = (np.cumsum(far_cells, 1) > pick[:, None]).argmax(1)
    inputs = np.where(walls[rows], WALL, OPEN).astype(np.uint8)
    picked = np.arange(len(rows))
    inputs[picked, start[rows]] = START
    inputs[picked, goal] = GOAL
    labels, ratings = label_mazes(inputs, size)
    return inputs, labels, ratings, cand.drawn


def label_mazes(inputs: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Labels (n, C) uint8 (``o`` on the tie rule's path) and ratings (n,) of input tokens."""
    if not len(inputs):
        return inputs.copy(), np.zeros(0, dtype=np.int64)
    x = torch.from_numpy(inputs.astype(np.int64))
    open_ = (x != WALL).view(-1, size, size)
    path, length = tie_rule_paths(
        open_, (x == START).long().argmax(1), (x == GOAL).long().argmax(1)
    )
    labels = np.where(path.flatten(1).numpy(), PATH, inputs).astype(np.uint8)
    return labels, length.numpy().astype(np.int64)


def _single_thread() -> None:
    torch.set_num_threads(1)


@contextmanager
def _sigint_blocked():
    """SIGINT blocked in this thread. A worker spawned meanwhile inherits the mask (across
    exec), so Ctrl-C, which the terminal sends to the whole process group, reaches only the
    parent: no worker prints a KeyboardInterrupt traceback, even while it is starting up."""
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX: workers see Ctrl-C as before
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """End the workers now: their chunks computed ahead are not needed (done, failed or
    interrupted), and waiting for them can take minutes on large grids."""
    terminate = getattr(pool, "terminate_workers", None)  # Python 3.14+
    if terminate is not None:
        terminate()
    else:
        for process in list((pool._processes or {}).values()):
            process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def ordered_map(
    fn: Callable, args: Callable[[int], tuple], workers: int, initializer: Callable | None = None
) -> Iterator:
    """fn(*args(0)), fn(*args(1)), ... without end, in order; with workers > 1 computed
    ahead in that many processes (``initializer`` runs in each), results still in order.
    Closing the iterator (or an exception in the consumer, Ctrl-C included) ends the workers."""
    if workers <= 1:
        i = 0
        while True:
            yield fn(*args(i))
            i += 1
    # spawn: a fresh interpreter per worker (forking a process with torch threads can hang)
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(workers, mp_context=context, initializer=initializer)

    def submit(i: int):
        with _sigint_blocked():  # a submit may spawn a worker
            return pool.submit(fn, *args(i))

    try:
        ahead = 2 * workers
        pending = deque(submit(i) for i in range(ahead))
        i = ahead
        while True:
            result = pending.popleft().result()
            pending.append(submit(i))
            i += 1
            yield result
    finally:
        _stop_workers(pool)


def generate_split(
    size: int,
    min_path: int,
    count: int,
    *,
    seed: int = 0,
    split: str = "train",
    exclude: set[bytes] | frozenset[bytes] = frozenset(),
    workers: int = 1,
    progress: bool = False,
    holdout: bool = False,
    pace: Pace | None = None,
) -> Mazes:
    """``count`` distinct mazes of one split (module docstring), none with a wall layout in
    ``exclude`` (keys of :meth:`Mazes.layouts`); ``holdout``: under the held-out rule.
    ``pace`` (:mod:`pace`) counts the candidates and raises
    :class:`~rimppl.tasks.maze.pace.TooSlow` when its time bound cannot be met."""
    check_parameters(size, min_path, count)
    if split not in SPLIT_KEYS:
        raise TaskError(f"maze split must be one of {sorted(SPLIT_KEYS)}, got {split!r}")
    kmin, kmax = wall_count_range(size * size)
    if holdout and count and kmin == kmax and kmin % 2 != HOLDOUT_PARITY[split]:
        raise TaskError(
            f"every {size}x{size} maze has {kmin} walls, so the held-out rule (even wall counts "
            "for test, odd for training) leaves the "
            f"{split} split empty: use a larger size, or holdout=1"
        )
    check_setting("workers", workers, "maze workers")
    check_setting("seed", seed, "maze seed")
    cells = size * size
    inputs, labels, ratings = [], [], []
    seen: set[bytes] = set()
    duplicates = proposals = 0
    bar = tqdm(
        total=count,
        desc=f"maze {split} {size}x{size} >{min_path}",
        unit="maze",
        disable=not progress or count == 0,
        dynamic_ncols=True,
    )
    bar.set_postfix_str("candidates=0", refresh=False)
    ticker = Ticker(bar)  # redraws every second: the candidates move while none is accepted
    chunk_args = lambda i: (size, min_path, seed, split, i, holdout)  # noqa: E731
    chunks = ordered_map(sample_chunk, chunk_args, workers, initializer=_single_thread)
    try:
        while len(inputs) < count:
            x, y, r, drawn = next(chunks)
            proposals += drawn
            before = len(inputs)
            keys = layout_keys(x)
            for i in range(len(x)):
                if len(inputs) == count:
                    break
                row = x[i].tobytes()
                if row in seen or keys[i] in exclude:
                    duplicates += 1
                    if duplicates >= STALL:
                        raise TaskError(
                            f"only {len(inputs)} distinct {size}x{size} mazes with paths longer "
                            f"than {min_path} found for the {split} split after {proposals} "
                            f"candidates ({STALL} duplicates in a row): ask for fewer, or use a "
                            "larger size or a lower min_path"
                        )
                    continue
                duplicates = 0
                seen.add(row)
                inputs.append(x[i])
                labels.append(y[i])
                ratings.append(r[i])
                bar.update(1)
            kept = f"candidates={proposals:,}, kept={rate_text(len(inputs), proposals)}"
            bar.set_postfix_str(kept, refresh=False)
            if pace is not None:
                pace.record(drawn, len(inputs) - before)
    finally:
        ticker.close()
        chunks.close()
        bar.close()
    source = f"rimppl-maze-v{GENERATOR_VERSION}:size={size}:min_path={min_path}:seed={seed}"
    source += ":holdout" if holdout else ""
    empty = np.zeros((0, cells), dtype=np.uint8)
    return Mazes(
        np.stack(inputs) if inputs else empty,
        np.stack(labels) if labels else empty.copy(),
        np.array(ratings, dtype=np.int64),
        (f"{source}:{split}",) * len(inputs),
    )


def generate_dataset(
    size: int,
    min_path: int,
    train: int,
    test: int,
    *,
    seed: int = 0,
    workers: int = 1,
    progress: bool = False,
    holdout: bool = False,
    max_minutes: float | None = None,
) -> tuple[Mazes, Mazes]:
    """(test, train) splits with disjoint wall layouts; the test split depends only on
    (size, min_path, test, seed), and under the held-out rule (``holdout``) the training
    split only on (size, min_path, train, seed).

    ``max_minutes`` bounds the whole: when the acceptance rate so far shows (with 99.9%
    confidence) that the mazes cannot all come in time, :class:`~rimppl.tasks.maze.pace.TooSlow`
    is raised after a few seconds of sampling, instead of running on (None or 0: no bound).
    """
    check_parameters(size, min_path, train, test)
    pace = _pace(size, min_path, train + test, max_minutes)
    common = dict(seed=seed, workers=workers, progress=progress, holdout=holdout, pace=pace)
    held_out = generate_split(size, min_path, test, split="test", **common)
    exclude = frozenset() if holdout else frozenset(held_out.layouts())
    training = generate_split(size, min_path, train, split="train", exclude=exclude, **common)
    return held_out, training


def generate_test_split(
    size: int,
    min_path: int,
    test: int,
    *,
    seed: int = 0,
    workers: int = 1,
    progress: bool = False,
    max_minutes: float | None = None,
) -> Mazes:
    """The test split of :func:`generate_dataset` under the held-out rule, alone: it depends
    only on (size, min_path, test, seed), so evaluating on another ``test`` size need not draw
    the training mazes again (30,000 of them in the maze-cpu preset)."""
    check_parameters(size, min_path, 1, test)
    pace = _pace(size, min_path, test, max_minutes)
    common = dict(seed=seed, workers=workers, progress=progress, holdout=True, pace=pace)
    return generate_split(size, min_path, test, split="test", **common)


def _pace(size: int, min_path: int, wanted: int, max_minutes: float | None) -> Pace:
    if max_minutes is not None:
        check_setting("max_minutes", max_minutes, "maze max_minutes")
    return Pace(
        wanted,
        max_minutes * 60 if max_minutes else None,
        f"{size}x{size} mazes with paths longer than {min_path} moves",
        fix="ask for fewer mazes, a lower min_path or a larger size, or a larger max_minutes "
        "(0: no bound)",
    )
