"""The maze generator samples exactly the uniform (walls, S, G) law conditioned on the path
length (checked against full enumeration of 3x3 mazes), deterministically whatever the
number of workers, with distinct mazes, disjoint split layouts and tie-rule labels."""

import itertools
import math
from collections import Counter, deque

import numpy as np
import pytest
import torch
from test_maze_bfs import queue_bfs

from rimppl.tasks.base import TaskError
from rimppl.tasks.maze import generate as gen
from rimppl.tasks.maze.encoding import GOAL, PATH, START, WALL
from rimppl.tasks.maze.verifier import verify


def _bfs(open_, s, size):
    dist, queue = {s: 0}, deque([s])
    while queue:
        c = queue.popleft()
        r, k = divmod(c, size)
        for nr, nk in ((r + 1, k), (r - 1, k), (r, k + 1), (r, k - 1)):
            nb = nr * size + nk
            if 0 <= nr < size and 0 <= nk < size and open_[nb] and nb not in dist:
                dist[nb] = dist[c] + 1
                queue.append(nb)
    return dist


def enumerated_laws(size, min_path):
    """Every (walls, S, G) with its probability: the target law (uniform wall count, uniform
    walls, uniform S != G among free cells, conditioned on distance > min_path) and the law of
    the 'pick G among far cells of any (walls, S) that has one' shortcut."""
    cells = size * size
    kmin, kmax = gen.wall_count_range(cells)
    target, shortcut = {}, {}
    for k in range(kmin, kmax + 1):
        prior = 1 / (kmax - kmin + 1) / math.comb(cells, k)
        for walls in itertools.combinations(range(cells), k):
            open_ = np.ones(cells, dtype=bool)
            open_[list(walls)] = False
            free = np.nonzero(open_)[0].tolist()
            for s in free:
                far = [g for g, d in _bfs(open_, s, size).items() if d > min_path]
                for g in far:
                    target[walls, s, g] = prior / len(free) / (len(free) - 1)
                    shortcut[walls, s, g] = prior / len(free) / len(far)
    for law in (target, shortcut):
        total = sum(law.values())
        for key in law:
            law[key] /= total
    return target, shortcut


def chi_square_z(counts, law, n):
    chi = sum((counts.get(k, 0) - n * p) ** 2 / (n * p) for k, p in law.items())
    df = len(law) - 1
    return (chi - df) / math.sqrt(2 * df)


@pytest.mark.parametrize("min_path, chunks", [(3, 40), (0, 8)])
def test_sampler_draws_the_exact_conditional_law_of_3x3_mazes(min_path, chunks):
    target, shortcut = enumerated_laws(3, min_path)
    counts, n = Counter(), 0
    for i in range(chunks):
        x, _, ratings, _ = gen.sample_chunk(3, min_path, 0, "train", i)
        assert (ratings > min_path).all()
        for row in x:
            walls = tuple(np.nonzero(row == WALL)[0].tolist())
            counts[walls, int(np.argmax(row == START)), int(np.argmax(row == GOAL))] += 1
        n += len(x)
    assert n > 5000 and set(counts) <= set(target)
    assert abs(chi_square_z(counts, target, n)) < 4  # fixed seeds: a fixed, passing draw
    assert chi_square_z(counts, shortcut, n) > 20  # the test tells the shortcut apart


@pytest.mark.parametrize("cells", [4, 9, 100, 400])
def test_wall_proposal_makes_the_wall_count_uniform(cells):
    """P(k walls among C-1 cells) under the byte-threshold mixture, times the acceptance,
    is the same for every k in range and 0 outside (recomputed with exact binomials)."""
    prop = gen.wall_proposal(cells)
    kmin, kmax = gen.wall_count_range(cells)
    n = cells - 1
    ts = range(prop.lo, prop.hi + 1)
    kept = []
    for k in range(n + 1):
        mass = sum(math.comb(n, k) * t**k * (256 - t) ** (n - k) for t in ts)  # exact integers
        q = mass / (len(ts) * 256**n)
        kept.append(q * prop.accept[k])
    kept = np.array(kept)
    assert (kept[:kmin] == 0).all() and (kept[kmax + 1 :] == 0).all()
    assert np.allclose(kept[kmin : kmax + 1], kept[kmin], rtol=1e-9)
    assert (prop.accept <= 1 + 1e-12).all() and prop.accept.max() == pytest.approx(1)
    assert kept.sum() == pytest.approx(prop.efficiency)


def test_wall_count_range_and_path_bound():
    assert gen.wall_count_range(900) == (270, 450)
    assert gen.wall_count_range(225) == (68, 112)
    assert gen.longest_possible_path(30) == 900 - 270 - 1
    assert gen.longest_possible_path(2) == 1  # 2 of 4 cells free: S next to G


def test_mazes_are_distinct_labelled_by_the_tie_rule_and_splits_share_no_layout():
    test, train = gen.generate_dataset(7, 12, train=30, test=20, seed=3)
    assert len(train) == 30 and len(test) == 20
    for split in (train, test):
        assert len({row.tobytes() for row in split.inputs}) == len(split)
        assert (split.ratings > 12).all()
        assert (split.ratings == (split.labels == PATH).sum(1) + 1).all()
        x = torch.as_tensor(split.inputs).long()
        assert verify(x, torch.as_tensor(split.labels).long()).eq(0).all()
        walls = (split.inputs == WALL).sum(1)
        assert ((walls >= 15) & (walls <= 24)).all()  # 0.3 * 49 .. 0.5 * 49
        for q, a in zip(split.inputs, split.labels, strict=True):
            grid = (q != WALL).reshape(7, 7)
            _, parent = queue_bfs(grid, np.argmax(q == START))
            cur, want = parent[divmod(int(np.argmax(q == GOAL)), 7)], set()
            while cur != divmod(int(np.argmax(q == START)), 7):
                want.add(cur[0] * 7 + cur[1])
                cur = parent[cur]
            assert set(np.nonzero(a == PATH)[0].tolist()) == want
    assert not set(train.layouts()) & set(test.layouts())


def test_output_is_a_function_of_the_parameters_and_seed():
    a_test, a_train = gen.generate_dataset(6, 8, train=6, test=4, seed=11)
    b_test, b_train = gen.generate_dataset(6, 8, train=6, test=4, seed=11)
    c_test, _ = gen.generate_dataset(6, 8, train=6, test=4, seed=12)
    assert np.array_equal(a_test.inputs, b_test.inputs)
    assert np.array_equal(a_train.labels, b_train.labels)
    assert not np.array_equal(a_test.inputs, c_test.inputs)
    longer = gen.generate_split(6, 8, 9, seed=11, split="train", exclude=set(a_test.layouts()))
    assert np.array_equal(longer.inputs[:6], a_train.inputs)  # more rows extend the split


def test_worker_processes_deliver_results_in_order():
    results = gen.ordered_map(pow, lambda i: (i, 2), workers=2)
    assert [next(results) for _ in range(9)] == [i * i for i in range(9)]
    results.close()
    inline = gen.ordered_map(pow, lambda i: (i, 3), workers=1)
    assert [next(inline) for _ in range(4)] == [0, 1, 8, 27]


@pytest.mark.slow  # spawned workers import torch; the ordering test above covers the logic
def test_workers_do_not_change_the_output():
    one = gen.generate_split(8, 14, 12, seed=5, split="test", workers=1)
    two = gen.generate_split(8, 14, 12, seed=5, split="test", workers=2)
    assert np.array_equal(one.inputs, two.inputs) and np.array_equal(one.labels, two.labels)


def test_an_exhausted_maze_space_fails_instead_of_spinning():
    # 2x2 grids with 2 walls: 4 connected layouts x 2 orders = 8 distinct mazes in all
    with pytest.raises(TaskError, match="only 8 distinct 2x2 mazes"):
        gen.generate_split(2, 0, 9, split="test")
    assert len(gen.generate_split(2, 0, 8, split="test")) == 8


@pytest.mark.parametrize(
    "args, match",
    [
        ((1, 0, 5), "size: must be an integer >= 2"),
        ((True, 0, 5), "size: must be an integer >= 2"),
        ((5, -1, 5), "min_path: must be an integer >= 0"),
        ((5, 2.5, 5), "min_path: must be an integer >= 0"),
        ((5, 2, -1), "counts: must be an integer >= 0"),
        ((10, 69, 1), "no 10x10 maze has a shortest path longer than 69"),
        ((30, 110, 1, "x"), "counts: must be an integer"),
    ],
)
def test_bad_parameters_fail_at_once(args, match):
    with pytest.raises(TaskError, match=match):
        gen.check_parameters(*args)


def test_generate_rejects_bad_split_and_workers():
    with pytest.raises(TaskError, match="split"):
        gen.generate_split(5, 3, 1, split="valid")
    with pytest.raises(TaskError, match="workers"):
        gen.generate_split(5, 3, 1, workers=0)
    assert len(gen.generate_split(5, 3, 0)) == 0


def test_a_negative_seed_is_refused_before_any_work():
    # numpy's seed sequences take no negative entries: it failed in the chunks (a traceback)
    with pytest.raises(TaskError, match="^maze seed: must be an integer >= 0, got -1"):
        gen.generate_split(5, 3, 1, seed=-1)
