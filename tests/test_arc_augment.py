"""ARC augmentations: every inverse restores the original, the batched renderer equals the
per-grid path (grids.py transforms + encode), the deduplication is exact against brute-force
hashing of the augmented grids, and everything is fixed by its seed."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rimppl.tasks import grids as G
from rimppl.tasks.arc import augment
from rimppl.tasks.arc.encoding import encode
from rimppl.tasks.arc.render import BLANK, render, transformed_shapes, unrender


def _random_grid(rng, max_side=8):
    h, w = rng.integers(1, max_side + 1, 2)
    return rng.integers(0, 10, (h, w)).astype(np.uint8)


def _canvas(grids, side):
    board = np.full((len(grids), side, side), BLANK, dtype=np.uint8)
    for i, g in enumerate(grids):
        board[i, : g.shape[0], : g.shape[1]] = g
    return board, np.array([g.shape for g in grids], dtype=np.int64)


def test_every_augmentation_inverse_restores_grid_and_colours():
    rng = np.random.default_rng(0)
    for _ in range(200):
        g = _random_grid(rng)
        for k in range(8):
            perm = G.colour_permutation(rng)
            a = augment.apply(g, k, perm)
            assert a.shape == (g.shape[::-1] if k in (1, 3, 6, 7) else g.shape)
            assert (augment.invert(a, k, perm) == g).all()
            # colours: the histogram moves by perm, 0 stays 0
            assert (
                np.bincount(a.ravel(), minlength=10)[perm] == np.bincount(g.ravel(), minlength=10)
            ).all()
            assert ((a == 0) == (G.dihedral(g, k) == 0)).all()


def test_dihedral_table_is_a_group_with_the_stated_inverses():
    """Oracle: the 8 transforms composed pairwise on a generic grid stay in the set, and
    DIHEDRAL_INVERSE composes to the identity (numpy's rot90 / flips directly)."""
    g = np.arange(12).reshape(3, 4)
    direct = {
        0: g, 1: np.rot90(g, 1), 2: np.rot90(g, 2), 3: np.rot90(g, 3), 4: np.fliplr(g),
        5: np.flipud(g), 6: g.T, 7: np.rot90(g, 2).T,
    }  # fmt: skip
    for k in range(8):
        assert (G.dihedral(g, k) == direct[k]).all(), k
        assert (G.dihedral(G.dihedral(g, k), G.DIHEDRAL_INVERSE[k]) == g).all()


@pytest.mark.parametrize("side", [10, 30])
def test_batched_render_equals_transform_then_encode(side):
    rng = np.random.default_rng(side)
    n = 400
    grids = [_random_grid(rng, side) for _ in range(n)]
    board, shapes = _canvas(grids, side)
    k = rng.integers(0, 8, n)
    perm = np.stack([G.colour_permutation(rng) for _ in range(n)])
    moved = transformed_shapes(shapes, k)
    offsets = np.stack(
        [rng.integers(0, side - moved[:, 0] + 1), rng.integers(0, side - moved[:, 1] + 1)], -1
    )
    tokens = render(board, shapes, k, perm, offsets)
    for i, g in enumerate(grids):
        want = encode(augment.apply(g, int(k[i]), perm[i]), side, tuple(offsets[i]))
        assert (tokens[i] == want).all(), i
    # and back: unrender of the untranslated rows restores every grid
    flat = render(board, shapes, k, perm, np.zeros_like(offsets))
    back, back_shapes = unrender(flat, k, perm)
    for i, g in enumerate(grids):
        assert tuple(back_shapes[i]) == g.shape
        assert (back[i, : g.shape[0], : g.shape[1]] == g).all()
        assert (back[i, g.shape[0] :] == BLANK).all() and (back[i, :, g.shape[1] :] == BLANK).all()


def test_unrender_undoes_the_augmentation_of_a_foreign_prediction():
    """A prediction made directly in the augmented frame (by augment.apply) comes back as
    the original grid, whatever shape the crop has."""
    rng = np.random.default_rng(3)
    for _ in range(100):
        g = _random_grid(rng, 12)
        k, perm = int(rng.integers(0, 8)), G.colour_permutation(rng)
        row = encode(augment.apply(g, k, perm), 12)
        back, shape = unrender(row[None], np.array([k]), perm[None])
        assert tuple(shape[0]) == g.shape and (back[0, : g.shape[0], : g.shape[1]] == g).all()


def _brute_key(grids, k, perm):
    """The augmented puzzle itself, as bytes (the reference's content hash, minus sha256)."""
    return b"|".join(
        np.array(a.shape).tobytes() + a.tobytes()
        for a in (augment.apply(g, k, perm) for g in grids)
    )


def _all_distinct(grids):
    """Every distinct augmented puzzle, by enumerating k and the images of the used colours."""
    used = sorted({int(c) for g in grids for c in np.unique(g)} - {0})
    found = set()
    for k in range(8):
        for image in itertools.permutations(range(1, 10), len(used)):
            perm = np.arange(10)
            rest = [c for c in range(1, 10) if c not in image]
            free = [c for c in range(1, 10) if c not in used]
            perm[used] = image
            perm[free] = rest
            found.add(_brute_key(grids, k, perm))
    return found


PUZZLES = {
    "one colour, asymmetric": [np.array([[1, 0, 0], [0, 0, 0]], np.uint8)],
    "one colour, fully symmetric": [np.array([[1, 0, 1], [0, 1, 0], [1, 0, 1]], np.uint8)],
    "two colours, flip symmetric": [
        np.array([[2, 1, 2]], np.uint8),
        np.array([[1, 2, 1], [1, 2, 1]], np.uint8),
    ],
    "two colours swapped by a rotation": [np.array([[1, 2], [2, 1]], np.uint8)],
    "background only": [np.zeros((2, 2), np.uint8), np.zeros((1, 3), np.uint8)],
}


@pytest.mark.parametrize("name", sorted(PUZZLES))
def test_deduplication_is_exact(name):
    grids = PUZZLES[name]
    everything = _all_distinct(grids)
    ks, perms = augment.augmentations(grids, num_aug=1000, rng=np.random.default_rng(0))
    keys = [_brute_key(grids, int(k), p) for k, p in zip(ks, perms, strict=True)]
    assert len(set(keys)) == len(keys)  # pairwise distinct puzzles
    assert set(keys) == everything  # and all of them (the draws cover these small sets)
    assert int(ks[0]) == 0 and (perms[0] == np.arange(10)).all()
    assert (perms[:, 0] == 0).all() and (np.sort(perms, 1) == np.arange(10)).all()


def test_augmentations_are_distinct_deterministic_and_capped():
    rng = np.random.default_rng(5)
    grids = [_random_grid(rng) for _ in range(4)]
    ks, perms = augment.augmentations(grids, 50, np.random.default_rng(7))
    assert len(ks) == 51
    keys = {_brute_key(grids, int(k), p) for k, p in zip(ks, perms, strict=True)}
    assert len(keys) == 51
    ks2, perms2 = augment.augmentations(grids, 50, np.random.default_rng(7))
    assert (ks == ks2).all() and (perms == perms2).all()
    ks3, _ = augment.augmentations(grids, 50, np.random.default_rng(8))
    assert not (ks == ks3).all()
    k0, p0 = augment.augmentations(grids, 0, np.random.default_rng(7))
    assert k0.tolist() == [0] and p0.tolist() == [list(range(10))]
    with pytest.raises(ValueError, match="num_aug"):
        augment.augmentations(grids, -1, np.random.default_rng(0))


def test_translations_stay_inside_are_fixed_and_leave_one_example_per_group():
    n = 20000
    rng = np.random.default_rng(0)
    group = rng.integers(0, 1000, n)
    count = (group % 5) + 1  # a puzzle's example count, the same for all rows of a group
    example = rng.integers(0, count)
    room = rng.integers(0, 6, (n, 2))
    off = augment.translations(3, group, example, count, room)
    assert (off >= 0).all() and (off <= room).all()
    anchor = augment.anchors(3, group, count)
    assert ((anchor >= 0) & (anchor < count)).all()
    assert (off[example == anchor] == 0).all()
    assert (augment.translations(3, group, example, count, room) == off).all()
    assert (augment.translations(4, group, example, count, room) != off).any()
    # the anchor is spread over the examples, not always the first
    five = np.unique(group[count == 5])
    assert len(np.unique(augment.anchors(3, five, np.full(len(five), 5)))) == 5
    # every offset in range is reached, about uniformly
    some = (example != anchor) & (room[:, 0] == 5)
    counts = np.bincount(off[some, 0], minlength=6)
    assert counts.min() > 0.7 * counts.mean()
