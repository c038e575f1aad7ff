"""ARC token encoding and the crop, against plain-Python oracles written from the reference's
description: nested loops place the grid and its EOS border; the crop scans rows as TRM's
evaluator does (for each row count, shrink the width to the leading colours, keep the first
largest area)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rimppl.tasks.arc.encoding import EOS, PAD, VOCAB_SIZE, crop_shapes, decode, encode


def oracle_encode(grid, canvas, offset=(0, 0)):
    r0, c0 = offset
    h, w = len(grid), len(grid[0])
    board = [[PAD] * canvas for _ in range(canvas)]
    for r in range(h):
        for c in range(w):
            board[r0 + r][c0 + c] = int(grid[r][c]) + 2
    for c in range(w):  # the row just below
        if r0 + h < canvas:
            board[r0 + h][c0 + c] = EOS
    for r in range(h):  # the column just right
        if c0 + w < canvas:
            board[r0 + r][c0 + w] = EOS
    return [t for row in board for t in row]


def oracle_crop(tokens, canvas):
    board = [tokens[r * canvas : (r + 1) * canvas] for r in range(canvas)]
    best, size, width = 0, (0, 0), canvas
    for rows in range(1, canvas + 1):
        for c in range(1, width + 1):
            if not 2 <= board[rows - 1][c - 1] <= 11:
                width = c - 1
                break
        if rows * width > best:
            best, size = rows * width, (rows, width)
    return size


def test_encode_matches_the_oracle_with_offsets():
    rng = np.random.default_rng(0)
    for _ in range(300):
        canvas = int(rng.integers(1, 31))
        h, w = rng.integers(1, canvas + 1, 2)
        offset = (int(rng.integers(0, canvas - h + 1)), int(rng.integers(0, canvas - w + 1)))
        grid = rng.integers(0, 10, (h, w)).astype(np.uint8)
        got = encode(grid, canvas, offset)
        assert got.dtype == np.uint8 and got.shape == (canvas * canvas,)
        assert got.tolist() == oracle_encode(grid.tolist(), canvas, offset)


def test_round_trip_for_every_shape_up_to_30x30():
    rng = np.random.default_rng(1)
    shapes = [(h, w) for h in range(1, 31) for w in range(1, 31)]
    grids = [rng.integers(0, 10, s).astype(np.uint8) for s in shapes]
    tokens = np.stack([encode(g, 30) for g in grids])  # (900, 900)
    assert crop_shapes(tokens).tolist() == [list(s) for s in shapes]
    for g, t in zip(grids, tokens, strict=True):
        back = decode(t)
        assert back.dtype == np.uint8 and back.shape == g.shape and (back == g).all()
    # all zeros and all nines (the extreme colour tokens 2 and 11) too
    for value in (0, 9):
        for h, w in [(1, 1), (30, 30), (1, 30), (30, 1), (17, 4)]:
            g = np.full((h, w), value, dtype=np.uint8)
            assert (decode(encode(g, 30)) == g).all()


@pytest.mark.parametrize("canvas", [1, 2, 10, 12])
def test_round_trip_on_small_canvases(canvas):
    rng = np.random.default_rng(canvas)
    for h in range(1, canvas + 1):
        for w in range(1, canvas + 1):
            g = rng.integers(0, 10, (h, w)).astype(np.uint8)
            t = encode(g, canvas)
            assert t.tolist() == oracle_encode(g.tolist(), canvas)
            assert (decode(t) == g).all()


def test_eos_marks_the_size_and_is_absent_at_the_canvas_edge():
    t = encode(np.zeros((2, 3), np.uint8), 5).reshape(5, 5)
    assert t[2, :3].tolist() == [EOS] * 3 and t[:2, 3].tolist() == [EOS] * 2
    assert t[2, 3] == PAD  # the corner is not marked
    full = encode(np.ones((5, 5), np.uint8), 5)
    assert not (full == EOS).any() and not (full == PAD).any()
    tall = encode(np.ones((5, 2), np.uint8), 5).reshape(5, 5)
    assert (tall[:, 2] == EOS).all() and (tall[:, 3:] == PAD).all()  # no row below
    assert encode(np.ones((1, 1), np.uint8), 5).max() < VOCAB_SIZE


def test_crop_of_malformed_predictions_matches_the_reference_scan():
    S = 6
    cases = {
        "PAD at (0, 0)": lambda b: b.__setitem__((0, 0), PAD),
        "EOS at (0, 0)": lambda b: b.__setitem__((0, 0), EOS),
        "EOS in the middle": lambda b: b.__setitem__((2, 2), EOS),
        "PAD in the middle": lambda b: b.__setitem__((1, 3), PAD),
        "out-of-vocabulary token": lambda b: b.__setitem__((3, 1), 12),
        "ragged right edge": lambda b: b.__setitem__((slice(2, None), slice(4, None)), EOS),
        "all colours": lambda b: b.__setitem__((slice(None), slice(None)), 5),
        "all PAD": lambda b: b.__setitem__((slice(None), slice(None)), PAD),
        "colour after EOS": lambda b: b.__setitem__((0, slice(3, None)), 7),
    }
    base = encode(np.arange(20).reshape(4, 5).astype(np.uint8) % 10, S).reshape(S, S)
    rows = []
    for name, edit in cases.items():
        b = base.copy()
        edit(b)
        rows.append(b.reshape(-1))
        want = oracle_crop(b.reshape(-1).tolist(), S)
        assert tuple(crop_shapes(b.reshape(1, -1))[0]) == want, name
        got = decode(b.reshape(-1))
        assert got.shape == want and (got == (b[: want[0], : want[1]] - 2)).all(), name
    assert tuple(decode(np.zeros(S * S, np.int64)).shape) == (0, 0)
    # random token soup, batched, numpy and torch alike
    rng = np.random.default_rng(2)
    soup = rng.choice(VOCAB_SIZE, size=(500, S * S), p=[0.02, 0.03] + [0.095] * 10)
    want = [oracle_crop(row.tolist(), S) for row in soup]
    assert [tuple(s) for s in crop_shapes(soup)] == want
    assert [tuple(s) for s in crop_shapes(torch.as_tensor(soup))] == want
    assert crop_shapes(np.stack(rows)).shape == (len(rows), 2)


def test_non_square_rows_are_refused():
    with pytest.raises(ValueError, match="square canvas"):
        crop_shapes(np.zeros((1, 10), np.int64))
