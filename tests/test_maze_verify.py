"""The maze verifier against an independent oracle (networkx: the path cells must induce a
path graph from S to G in the unchanged maze, of the shortest length), on hand-made mazes,
every simple path of small mazes, and every single-cell corruption of generated labels."""

import networkx as nx
import numpy as np
import pytest
import torch

from rimppl.tasks.base import TaskError
from rimppl.tasks.maze.encoding import GOAL, OPEN, PATH, START, decode, encode
from rimppl.tasks.maze.generate import generate_dataset
from rimppl.tasks.maze.verifier import defects, pieces, valid_path, verify


def grid(*rows):
    return encode(["".join(rows)])


def oracle(q, p):
    """(valid, optimal) of prediction tokens p for maze tokens q (1-D), with networkx."""
    q, p = np.asarray(q), np.asarray(p)
    size = int(round(len(q) ** 0.5))
    fixed_ok = np.where(q == OPEN, (p == OPEN) | (p == PATH), p == q).all()
    cell = lambda i: divmod(int(i), size)  # noqa: E731
    maze = nx.grid_2d_graph(size, size)
    maze.remove_nodes_from([cell(i) for i in np.nonzero(q == 1)[0]])
    s, g = cell(np.argmax(q == START)), cell(np.argmax(q == GOAL))
    on = [cell(i) for i in np.nonzero(((q == OPEN) & (p == PATH)) | (q == START) | (q == GOAL))[0]]
    sub = maze.subgraph(on)
    valid = bool(
        fixed_ok
        and nx.is_connected(sub)
        and sub.number_of_edges() == sub.number_of_nodes() - 1
        and max(d for _, d in sub.degree()) <= 2
        and sub.degree(s) == 1
        and sub.degree(g) == 1
    )
    optimal = valid and len(on) - 1 == nx.shortest_path_length(maze, s, g)
    return valid, optimal


def as_tokens(q, path_cells):
    p = q.clone()
    p[0, list(path_cells)] = PATH
    return p


def test_hand_made_mazes():
    q = grid("S   ", " ## ", "    ", "#  G")  # 4x4: S top-left, G bottom-right, 6 moves apart
    label = grid("S   ", "o## ", "ooo ", "# oG")
    other = grid("Sooo", " ##o", "   o", "#  G")
    assert verify(q, label).tolist() == [0] and verify(q, other).tolist() == [0]
    loop = label.clone()
    loop[0, 1] = PATH  # S gets two path neighbours, the new o only one
    assert defects(q, loop).degree.tolist() == [2] and not valid_path(q, loop)[0]
    stray = label.clone()
    stray[0, 3] = PATH  # a stray o at (0, 3): no path neighbour, a second piece, 1 move more
    d = defects(q, stray)
    assert (d.changed, d.degree, d.pieces, d.excess) == (0, 1, 1, 1)
    assert verify(q, stray).tolist() == [3]
    on_wall = label.clone()
    on_wall[0, 5] = PATH  # o on a wall: a changed cell, not a path cell
    assert defects(q, on_wall).changed.tolist() == [1] and verify(q, on_wall).tolist() == [1]
    pad = label.clone()
    pad[0, 2] = 0  # PAD on an open cell
    assert verify(q, pad).tolist() == [1]
    moved = label.clone()
    moved[0, 0], moved[0, 1] = OPEN, START  # S moved: two changed cells
    assert defects(q, moved).changed.tolist() == [2]
    assert verify(q, q).tolist() == [3]  # no path: S and G lack a neighbour, two pieces
    for p in (label, other, loop, stray, on_wall, pad, moved, q):
        assert oracle(q[0], p[0]) == (bool(verify(q, p)[0] == 0),) * 2


def small_mazes(n, size, seed):
    test, _ = generate_dataset(size, 2 * size - 2, train=0, test=n, seed=seed)
    return torch.as_tensor(test.inputs).long(), torch.as_tensor(test.labels).long()


def test_every_simple_path_is_valid_and_only_shortest_ones_are_optimal():
    q, _ = small_mazes(6, 5, seed=1)
    size, seen_longer = 5, 0
    for row in q:
        grid_ = nx.grid_2d_graph(size, size)
        grid_.remove_nodes_from([divmod(int(i), size) for i in torch.nonzero(row == 1)[:, 0]])
        s = divmod(int((row == START).nonzero()[0]), size)
        g = divmod(int((row == GOAL).nonzero()[0]), size)
        shortest = nx.shortest_path_length(grid_, s, g)
        paths = list(nx.all_simple_paths(grid_, s, g, cutoff=shortest + 6))[:300]
        preds = torch.stack(
            [as_tokens(row[None], [r * size + c for r, c in p[1:-1]])[0] for p in paths]
        )
        rows = row[None].expand(len(paths), -1)
        longer_valid = 0
        got_valid = valid_path(rows, preds).tolist()
        got_defects = verify(rows, preds).tolist()
        for p, pred, v, d in zip(paths, preds, got_valid, got_defects, strict=True):
            want_valid, want_optimal = oracle(row, pred)
            # a simple path of the maze can still have chords (two path cells side by side
            # but not consecutive): then it is not a valid prediction
            assert v == want_valid
            if want_valid:
                assert d == len(p) - 1 - shortest
                longer_valid += d > 0
            assert (d == 0) == want_optimal
        seen_longer += longer_valid
    assert seen_longer > 0  # valid paths that are not shortest did occur


def test_every_single_cell_corruption_of_a_label_is_caught():
    q, a = small_mazes(4, 6, seed=2)
    for row, label in zip(q, a, strict=True):
        cells = len(row)
        corrupt = label.repeat(cells * 6, 1)
        idx = torch.arange(cells * 6)
        corrupt[idx, idx // 6] = idx % 6  # cell i gets token t, every (i, t)
        keep = corrupt[idx, idx // 6] != label[idx // 6]
        corrupt = corrupt[keep]
        rows = row[None].expand(len(corrupt), -1)
        assert (verify(rows, corrupt) > 0).all()
        got = valid_path(rows, corrupt).tolist()
        assert got == [oracle(row, p)[0] for p in corrupt]


def test_random_predictions_agree_with_the_oracle():
    q, a = small_mazes(8, 6, seed=3)
    rng = np.random.default_rng(0)
    for row, label in zip(q, a, strict=True):
        preds = label.repeat(40, 1)
        flips = torch.as_tensor(rng.random(preds.shape) < 0.08)
        preds[flips & (row == OPEN)[None]] = PATH
        preds[flips & (label == PATH)[None]] = OPEN
        rows = row[None].expand(len(preds), -1)
        valid, total = valid_path(rows, preds).tolist(), verify(rows, preds).tolist()
        for p, v, d in zip(preds, valid, total, strict=True):
            want_valid, want_optimal = oracle(row, p)
            assert v == want_valid and (d == 0) == want_optimal


def test_batched_rows_do_not_leak_into_each_other():
    q, a = small_mazes(6, 7, seed=4)
    preds = a.clone()
    preds[::2, :] = q[::2, :]  # every other row: the bare maze
    together = verify(q, preds)
    alone = torch.cat([verify(q[i : i + 1], preds[i : i + 1]) for i in range(len(q))])
    assert torch.equal(together, alone) and (together[1::2] == 0).all()


@pytest.mark.parametrize("size, density", [(6, 0.5), (20, 0.45), (20, 0.6), (31, 0.55)])
def test_pieces_match_networkx_components(size, density):
    rng = np.random.default_rng(size)
    cells = torch.as_tensor(rng.random((12, size, size)) < density)
    snake = torch.zeros(size, size, dtype=torch.bool)  # one long serpentine piece
    snake[::2] = True
    snake[1::4, -1] = snake[3::4, 0] = True
    cells = torch.cat([cells, snake[None]])
    got = pieces(cells).tolist()
    for c, n in zip(cells, got, strict=True):
        g = nx.grid_2d_graph(size, size).subgraph([tuple(v) for v in torch.nonzero(c).tolist()])
        assert n == nx.number_connected_components(g)
    assert got[-1] == 1


def test_unreachable_goal_has_no_valid_prediction():
    q = grid("S#  ", "##  ", "    ", "   G")
    p = grid("So  ", "##  ", "    ", "   G")
    d = defects(q, p)
    assert not valid_path(q, p)[0] and d.excess.tolist() == [0] and verify(q, p)[0] > 0


def test_bad_inputs_fail():
    q = grid("S  ", " # ", "  G")
    with pytest.raises(TaskError, match="must both be"):
        verify(q, q[:, :4])
    with pytest.raises(TaskError, match="not a question"):
        verify(grid("So ", " # ", "  G"), q)
    with pytest.raises(TaskError, match="exactly 1"):
        verify(grid("SS ", " # ", "  G"), q)
    with pytest.raises(TaskError, match="not a square"):
        verify(q[:, :8], q[:, :8])
    assert decode(q) == ["S   #   G"]
