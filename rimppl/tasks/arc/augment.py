"""Augmentations of ARC puzzles, as the reference draws them.

Per puzzle, ``num_aug`` augmentations besides the identity (which always comes first): each is
one random dihedral transform k in 0..7 and one random permutation of colours 1-9 (colour 0,
the background, stays), applied to every grid of the puzzle. Draws that give a puzzle already
made are dropped, with up to ``RETRIES * num_aug`` draws in all (the reference's factor 5), so
a puzzle with few colours or symmetric grids may get fewer.

"Already made" is decided exactly without building any grid: a puzzle under (k, perm) equals
``perm o q_k^-1`` applied to C_k, the canonical recolouring of the puzzle under k (colours
1-9 renumbered by first appearance, q_k the renumbering). Two draws agree iff their C_k are
equal and they send each canonical colour to the same colour. Equality is of the grids the
model sees, in order: demonstrations, test inputs and test outputs of training subsets. The
reference hashes the examples as a set and includes held-out test outputs; here nothing of a
held-out output shapes training, and two copies whose examples match only in another order
stay distinct (rare: it needs examples that are transforms of one another).

Translation (a top-left offset that keeps the transformed input and output inside the canvas)
is for training rows only, fixed per (augmented puzzle, example) by a counter-based hash of
``seed`` so the augmented set is one fixed set of rows, as the reference's built dataset is;
one example of every augmented puzzle, chosen by the same hash, stays at (0, 0) (the
reference picks it at random too).

>>> import numpy as np
>>> grids = [np.array([[0, 1], [2, 0]], dtype=np.uint8), np.array([[1, 1, 2]], dtype=np.uint8)]
>>> ks, perms = augmentations(grids, num_aug=5, rng=np.random.default_rng(0))
>>> len(ks), int(ks[0]), perms[0].tolist() == list(range(10))       # identity first
(6, 0, True)
>>> g = apply(grids[0], int(ks[3]), perms[3])
>>> bool((invert(g, int(ks[3]), perms[3]) == grids[0]).all())
True
"""

from __future__ import annotations

import hashlib

import numpy as np

from rimppl.tasks import grids as G

RETRIES = 5  # draws per wanted augmentation (the reference's ARCAugmentRetriesFactor)
IDENTITY = np.arange(10, dtype=np.int64)


def apply(grid: np.ndarray, k: int, perm: np.ndarray) -> np.ndarray:
    """Grid under augmentation (k, perm): transform k, then recolour c -> perm[c] (the
    grid's dtype is kept)."""
    return G.permute_colours(G.dihedral(grid, k), perm).astype(grid.dtype, copy=False)


def invert(grid: np.ndarray, k: int, perm: np.ndarray) -> np.ndarray:
    """Undo :func:`apply`: the inverse colour permutation, then the inverse transform."""
    back = G.inverse_dihedral(G.permute_colours(grid, G.invert_permutation(perm)), k)
    return back.astype(grid.dtype, copy=False)


def puzzle_seed(task_id: str) -> int:
    """A stable 63-bit number of a task id (the puzzle's own augmentation stream)."""
    return int.from_bytes(hashlib.sha256(task_id.encode()).digest()[:8], "little") >> 1


def _canonical(grids: list[np.ndarray], k: int) -> tuple[bytes, np.ndarray]:
    """(C_k as bytes, colours 1-9 in order of first appearance) of the grids under k."""
    moved = [G.dihedral(g, k) for g in grids]
    flat = np.concatenate([m.reshape(-1) for m in moved]) if moved else np.zeros(0, np.uint8)
    colours, first = np.unique(flat, return_index=True)
    order = colours[np.argsort(first)]
    order = order[order != 0].astype(np.int64)
    relabel = np.zeros(10, dtype=np.uint8)
    relabel[order] = np.arange(1, len(order) + 1)
    shapes = np.array([m.shape for m in moved], dtype=np.int64).tobytes()
    return shapes + relabel[flat].tobytes(), order


def augmentations(
    grids: list[np.ndarray], num_aug: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(G,) transforms and (G, 10) colour permutations of one puzzle's distinct augmentations,
    the identity first, then up to ``num_aug`` others in the order drawn (see the module)."""
    if num_aug < 0:
        raise ValueError(f"num_aug must be >= 0, got {num_aug}")
    forms = [_canonical(grids, k) for k in range(G.NUM_DIHEDRAL)]
    classes = {}
    cls = np.array([classes.setdefault(f, len(classes)) for f, _ in forms], dtype=np.int64)
    order = np.stack([o for _, o in forms])  # (8, m): the colours used, in each k's order
    ks, perms = np.zeros(1, np.int64), IDENTITY[None].copy()
    if num_aug == 0:
        return ks, perms
    trials = RETRIES * num_aug
    k_draw = rng.integers(0, G.NUM_DIHEDRAL, trials)
    p_draw = np.concatenate(
        [np.zeros((trials, 1), np.int64), rng.permuted(np.tile(IDENTITY[1:], (trials, 1)), axis=1)],
        axis=1,
    )  # (T, 10)
    # one int64 per draw: the class, then the image of each used colour as a base-10 digit
    # (at most 9 colours: 8 * 10**9 fits easily)
    digits = 10 ** np.arange(order.shape[1], dtype=np.int64)
    keys = (
        cls[k_draw] * 10 ** order.shape[1] + np.take_along_axis(p_draw, order[k_draw], 1) @ digits
    )
    identity = cls[0] * 10 ** order.shape[1] + order[0] @ digits
    _, first = np.unique(keys, return_index=True)
    first = np.sort(first)
    first = first[keys[first] != identity][:num_aug]
    return np.concatenate([ks, k_draw[first]]), np.concatenate([perms, p_draw[first]])


# ---------------------------------------------------------------- translation


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser: uint64 -> well-mixed uint64 (elementwise, wrapping)."""
    x = x.astype(np.uint64)
    with np.errstate(over="ignore"):
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def _group_key(seed: int, group: np.ndarray) -> np.ndarray:
    base = _mix(np.full(1, seed & 0xFFFFFFFFFFFFFFFF, dtype=np.uint64))
    with np.errstate(over="ignore"):
        return _mix(base ^ _mix(np.asarray(group, np.uint64) * np.uint64(2) + np.uint64(1)))


def anchors(seed: int, group: np.ndarray, count: np.ndarray) -> np.ndarray:
    """(n,) the example (in 0..count-1) of each augmented puzzle left untranslated."""
    key = _mix(_group_key(seed, group) ^ np.uint64(0xD1B54A32D192ED03))
    return (key % np.maximum(np.asarray(count), 1).astype(np.uint64)).astype(np.int64)


def translations(
    seed: int,
    group: np.ndarray,  # (n,) augmented puzzle of each row
    example: np.ndarray,  # (n,) example index within its puzzle
    count: np.ndarray,  # (n,) training examples of that puzzle
    room: np.ndarray,  # (n, 2) free rows and columns: canvas - max(input, output) per axis
) -> np.ndarray:
    """(n, 2) top-left offsets, uniform in [0, room] per axis, fixed by (seed, group, example);
    the anchor example of each group (see :func:`anchors`) gets (0, 0)."""
    with np.errstate(over="ignore"):
        key = _mix(_group_key(seed, group) ^ np.asarray(example, np.uint64))
    rows = _mix(key ^ np.uint64(0x9E3779B97F4A7C15))
    room = np.asarray(room, np.int64)
    span = (room + 1).astype(np.uint64)
    off = np.stack([key % span[:, 0], rows % span[:, 1]], -1).astype(np.int64)
    anchor = np.asarray(example) == anchors(seed, group, count)
    return np.where(anchor[:, None], 0, off)
