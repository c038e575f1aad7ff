"""Maze BFS and the tie rule against independent oracles: networkx distances and a plain
first-in-first-out queue that scans Down, Left, Right, Up and keeps first discoverers."""

from collections import deque

import networkx as nx
import numpy as np
import pytest
import torch

from rimppl.tasks.base import TaskError
from rimppl.tasks.maze.bfs import distances, neighbour, shortest_distance, tie_rule_paths

MOVES = ((1, 0), (0, -1), (0, 1), (-1, 0))  # Down, Left, Right, Up


def random_mazes(n, size, rng, walls=(0.3, 0.5)):
    """Uniform layouts with a random wall fraction; S and G distinct free cells (maybe cut off)."""
    grids, starts, goals = [], [], []
    for _ in range(n):
        cells = size * size
        k = rng.integers(int(walls[0] * cells), int(walls[1] * cells) + 1)
        perm = rng.permutation(cells)
        open_ = np.ones(cells, dtype=bool)
        open_[perm[:k]] = False
        grids.append(open_.reshape(size, size))
        starts.append(perm[k])
        goals.append(perm[k + 1])
    return torch.tensor(np.array(grids)), torch.tensor(starts), torch.tensor(goals)


def queue_bfs(open_, start):
    """Plain FIFO BFS with the tie rule: (distance dict, parent dict) of one maze."""
    size = open_.shape[0]
    s = divmod(int(start), size)
    dist, parent, queue = {s: 0}, {}, deque([s])
    while queue:
        r, c = queue.popleft()
        for dr, dc in MOVES:
            nb = (r + dr, c + dc)
            if 0 <= nb[0] < size and 0 <= nb[1] < size and open_[nb] and nb not in dist:
                dist[nb] = dist[(r, c)] + 1
                parent[nb] = (r, c)
                queue.append(nb)
    return dist, parent


def graph(open_):
    size = open_.shape[0]
    g = nx.grid_2d_graph(size, size)
    g.remove_nodes_from([(r, c) for r in range(size) for c in range(size) if not open_[r, c]])
    return g


def test_neighbour_reads_the_named_side():
    x = torch.arange(9).view(1, 3, 3)
    assert neighbour(x, "down", -1)[0, 0, 1] == 4 and neighbour(x, "down", -1)[0, 2, 1] == -1
    assert neighbour(x, "up", -1)[0, 1, 1] == 1 and neighbour(x, "left", -1)[0, 1, 1] == 3
    assert neighbour(x, "right", -1)[0, 1, 1] == 5 and neighbour(x, "right", -1)[0, 1, 2] == -1
    with pytest.raises(ValueError, match="direction"):
        neighbour(x, "north", 0)


@pytest.mark.parametrize("size", [2, 3, 7, 12])
def test_distances_match_networkx(size):
    rng = np.random.default_rng(size)
    open_, start, goal = random_mazes(40, size, rng)
    dist = distances(open_, start)
    short = shortest_distance(open_, start, goal)
    for i in range(len(open_)):
        g = graph(open_[i].numpy())
        s = divmod(int(start[i]), size)
        want = nx.single_source_shortest_path_length(g, s)
        got = {(r, c): int(dist[i, r, c]) for r in range(size) for c in range(size)}
        assert {k: v for k, v in got.items() if v >= 0} == want
        gcell = divmod(int(goal[i]), size)
        assert int(short[i]) == want.get(gcell, -1)


@pytest.mark.parametrize("size", [2, 4, 9, 16])
def test_tie_rule_matches_a_plain_queue(size):
    rng = np.random.default_rng(100 + size)
    open_, start, goal = random_mazes(100, size, rng, walls=(0.0, 0.4))
    reach = shortest_distance(open_, start, goal) > 0
    open_, start, goal = open_[reach], start[reach], goal[reach]
    assert len(open_) > 20
    path, length = tie_rule_paths(open_, start, goal)
    for i in range(len(open_)):
        dist, parent = queue_bfs(open_[i].numpy(), start[i])
        g = divmod(int(goal[i]), size)
        want, cur = set(), parent[g]
        while cur != divmod(int(start[i]), size):
            want.add(cur)
            cur = parent[cur]
        got = {tuple(v) for v in torch.nonzero(path[i]).tolist()}
        assert got == want and int(length[i]) == dist[g]


def test_tie_rule_prefers_down_then_left_right_up():
    # an open 3x3 from the centre: every corner has two shortest paths; Down is scanned first
    open_ = torch.ones(4, 3, 3, dtype=torch.bool)
    start = torch.tensor([4, 4, 4, 4])
    goal = torch.tensor([0, 2, 6, 8])  # corners: top-left, top-right, bottom-left, bottom-right
    path, length = tie_rule_paths(open_, start, goal)
    assert length.tolist() == [2, 2, 2, 2]
    # top corners are reached through Left / Right of the centre (scanned before Up);
    # bottom corners through the cell below the centre (Down first)
    via = [int(torch.nonzero(p.flatten())[0]) for p in path]
    assert via == [3, 5, 7, 7]


def test_unreachable_goal_fails_and_adjacent_goal_has_an_empty_path():
    open_ = torch.tensor([[[1, 0, 1], [1, 0, 1], [1, 0, 1]]], dtype=torch.bool)
    with pytest.raises(TaskError, match="cannot be reached"):
        tie_rule_paths(open_, torch.tensor([0]), torch.tensor([2]))
    assert shortest_distance(open_, torch.tensor([0]), torch.tensor([2])).tolist() == [-1]
    path, length = tie_rule_paths(open_, torch.tensor([0]), torch.tensor([3]))
    assert length.tolist() == [1] and not path.any()


def test_bad_shapes_fail():
    with pytest.raises(TaskError, match="bool"):
        distances(torch.ones(1, 2, 3, dtype=torch.bool), torch.tensor([0]))
    with pytest.raises(TaskError, match="cell indices"):
        distances(torch.ones(1, 2, 2, dtype=torch.bool), torch.tensor([4]))


@pytest.mark.parametrize("size", [2, 8, 9, 17, 30, 64, 65, 70])
def test_bitboard_levels_match_the_torch_bfs(size):
    """Every BFS level of the packed search is the set of cells at that distance (one word
    per row up to 64 columns in the smallest type that fits, several uint64 words beyond)."""
    from rimppl.tasks.maze import bitboard as bb

    rng = np.random.default_rng(size)
    open_ = rng.random((5, size, size)) < 0.65
    start = rng.integers(0, size * size, 5)
    open_.reshape(5, -1)[np.arange(5), start] = True
    assert np.array_equal(bb.unpack(bb.pack(open_), size), open_)
    dist = distances(torch.tensor(open_), torch.tensor(start)).numpy()
    frontier = bb.cell_bits(start, size)
    unseen = bb.pack(open_) & ~frontier
    level = 0
    while frontier.any():
        assert np.array_equal(bb.unpack(frontier, size), dist == level)
        assert np.array_equal(bb.popcount(frontier), (dist == level).reshape(5, -1).sum(1))
        frontier = bb.expand(frontier, unseen)
        unseen ^= frontier
        level += 1
    assert level == dist.max() + 1
