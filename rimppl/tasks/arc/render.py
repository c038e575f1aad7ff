"""Batched rendering: many grids, each under its own augmentation, onto token canvases, and
predictions back to original grids; one vectorised gather, no loop over rows.

An augmentation is a dihedral transform k (numbered as in :mod:`rimppl.tasks.grids`) and a
colour permutation ``perm`` (augmented colour = perm[colour]). Every transform k is a flip of
the rows, a flip of the columns, then possibly a transpose: (FLIP_ROWS[k], FLIP_COLS[k],
SWAP[k]); that gives each canvas cell the source cell it reads, for any grid shape.

``render`` is what training and test rows are made of; ``unrender`` is step 1-2 of the
evaluation (crop, then undo the augmentation). Grids travel as (N, S, S) colour canvases with
the grid at the top left and (N, 2) shapes; outside the shape a canvas holds ``BLANK``.

Both read one table per canvas side, built once: for every transform and grid shape, the
source cell of each cell of the transformed canvas (or PAD / EOS). Rendering a row is then a
copy of its map, two gathers (cells, colours) and, with an offset, one shift.

>>> import numpy as np
>>> from rimppl.tasks.arc.encoding import encode
>>> from rimppl.tasks.grids import dihedral
>>> g = np.array([[1, 2, 3], [4, 5, 6]], dtype=np.uint8)
>>> board = np.full((1, 4, 4), BLANK, np.uint8); board[0, :2, :3] = g
>>> perm = np.arange(10)[None]
>>> tokens = render(board, np.array([[2, 3]]), np.array([1]), perm, np.zeros((1, 2), int))
>>> bool((tokens[0] == encode(dihedral(g, 1), canvas=4)).all())
True
>>> back, shape = unrender(tokens, np.array([1]), perm)
>>> shape.tolist(), bool((back[0, :2, :3] == g).all())
([[2, 3]], True)
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

from rimppl.tasks.arc.encoding import COLOUR_OFFSET, EOS, PAD, crop_shapes
from rimppl.tasks.grids import DIHEDRAL_INVERSE

BLANK = 255  # a canvas cell outside its grid
FLIP_ROWS = np.array([0, 0, 1, 1, 0, 1, 0, 1], dtype=bool)
FLIP_COLS = np.array([0, 1, 1, 0, 1, 0, 0, 1], dtype=bool)
SWAP = np.array([0, 1, 0, 1, 0, 0, 1, 1], dtype=bool)
CHUNK = 4096  # rows per step: bounds the temporaries to ~40 MB at S = 30
_PAD, _EOS = -1, -2  # codes of the map table


def transformed_shapes(shapes: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(N, 2) shapes after transform k (rows and columns swap where it transposes)."""
    shapes = np.asarray(shapes)
    return np.where(SWAP[np.asarray(k)][:, None], shapes[:, ::-1], shapes)


def _source(i, j, h, w, k):
    """Original cell (a, b) that transformed cell (i, j) reads, for original shape (h, w)."""
    swap = SWAP[k]
    a, b = np.where(swap, j, i), np.where(swap, i, j)
    a = np.where(FLIP_ROWS[k], h - 1 - a, a)
    b = np.where(FLIP_COLS[k], w - 1 - b, b)
    return a, b


@lru_cache(maxsize=4)
def map_table(side: int) -> np.ndarray:
    """(8, S, S, S*S) int16: ``table[k, h - 1, w - 1]`` gives, for each cell of the canvas
    holding an (h, w) grid under transform k at the top left, the flat index of the source
    cell it shows, or -1 (PAD) / -2 (EOS). 13 MB at S = 30."""
    k, h, w, i, j = np.ix_(*(np.arange(n) for n in (8, side, side, side, side)))
    h, w = h + 1, w + 1
    ht, wt = np.where(SWAP[k], w, h), np.where(SWAP[k], h, w)  # transformed shape
    a, b = _source(i, j, h, w, k)
    inside = (i < ht) & (j < wt)
    eos = ((i == ht) & (j < wt)) | ((j == wt) & (i < ht))
    table = np.where(inside, a * side + b, np.where(eos, _EOS, _PAD)).astype(np.int16)
    return table.reshape(8, side, side, side * side)


def _lookup(side: int, k: np.ndarray, shapes: np.ndarray) -> np.ndarray:
    """(n, S*S) int16 maps of rows with transforms k and source shapes (n, 2); a (0, 0)
    shape (no grid) maps to PAD everywhere."""
    h, w = np.maximum(shapes[:, 0] - 1, 0), np.maximum(shapes[:, 1] - 1, 0)
    maps = map_table(side)[k, h, w]
    maps[shapes[:, 0] == 0] = _PAD
    return maps


def render(
    colours: np.ndarray,  # (N, S, S) uint8: each grid at the top left
    shapes: np.ndarray,  # (N, 2) their (h, w)
    k: np.ndarray,  # (N,) dihedral transforms
    perm: np.ndarray,  # (N, 10) colour permutations
    offsets: np.ndarray,  # (N, 2) top-left offsets of the transformed grids
    canvas: int | None = None,
) -> np.ndarray:
    """(N, S*S) uint8 tokens: each grid transformed, recoloured, placed at its offset, with
    EOS below and right of it (see :mod:`rimppl.tasks.arc.encoding`). The canvas side S is
    that of ``colours`` (``canvas``, if given, must equal it)."""
    n, side = colours.shape[0], colours.shape[-1]
    if canvas is not None and canvas != side:
        raise ValueError(f"render: colour canvases are {side} wide, not {canvas}")
    out = np.empty((n, side * side), dtype=np.uint8)
    k, shapes, offsets = (np.asarray(a, np.int64) for a in (k, shapes, offsets))
    for lo in range(0, n, CHUNK):
        sl = slice(lo, lo + CHUNK)
        out[sl] = _render(colours[sl], shapes[sl], k[sl], np.asarray(perm[sl]), offsets[sl])
    return out


def _render(colours, shapes, k, perm, offsets):
    n, side = colours.shape[0], colours.shape[-1]
    maps = _lookup(side, k, shapes)  # (n, S*S)
    cells = np.take_along_axis(colours.reshape(n, -1), np.maximum(maps, 0).astype(np.intp), 1)
    tokens_of = (perm.astype(np.int64) + COLOUR_OFFSET).astype(np.uint8)  # (n, 10)
    tokens = np.take_along_axis(tokens_of, np.minimum(cells, 9).astype(np.intp), 1)
    tokens[maps == _PAD] = PAD
    tokens[maps == _EOS] = EOS
    if not offsets.any():
        return tokens
    # shift by (r, c): cell (I, J) shows cell (I - r, J - c), PAD where that is off the canvas
    grid = np.arange(side)
    i = grid[None, :, None] - offsets[:, 0, None, None]  # (n, S, 1)
    j = grid[None, None, :] - offsets[:, 1, None, None]  # (n, 1, S)
    on = (i >= 0) & (j >= 0)  # (n, S, S)
    flat = (np.maximum(i, 0) * side + np.maximum(j, 0)).reshape(n, -1)
    shifted = np.take_along_axis(tokens, flat, 1)
    return np.where(on.reshape(n, -1), shifted, PAD).astype(np.uint8)


def unrender(
    tokens: np.ndarray | torch.Tensor,  # (N, S*S) predicted tokens, augmented frame
    k: np.ndarray,  # (N,) the dihedral transform each row was made with
    perm: np.ndarray,  # (N, 10) its colour permutation
) -> tuple[np.ndarray, np.ndarray]:
    """Crop each row and undo its augmentation: (N, S, S) uint8 colour canvases (``BLANK``
    outside) and (N, 2) shapes of the grids in the original frame ((0, 0): empty crop)."""
    t = tokens.cpu().numpy() if isinstance(tokens, torch.Tensor) else np.asarray(tokens)
    n, side = t.shape[0], int(round(t.shape[-1] ** 0.5))
    k = np.asarray(k, dtype=np.int64)
    crop = crop_shapes(t)  # (N, 2) in the augmented frame
    shapes = transformed_shapes(crop, k)  # the inverse transform swaps back
    out = np.empty((n, side * side), dtype=np.uint8)
    inverse = np.argsort(np.asarray(perm), axis=-1)  # (N, 10): original colour of each
    inv_k = np.asarray(DIHEDRAL_INVERSE)[k]
    for lo in range(0, n, CHUNK):
        sl = slice(lo, lo + CHUNK)
        # the original grid is the inverse transform of the crop: the map of inv_k on the
        # crop's shape gives the crop cell each original cell shows
        maps = _lookup(side, inv_k[sl], crop[sl])
        cells = np.take_along_axis(t[sl], np.maximum(maps, 0).astype(np.intp), 1).astype(np.int64)
        colours = np.take_along_axis(inverse[sl], np.clip(cells - COLOUR_OFFSET, 0, 9), 1)
        out[sl] = np.where(maps >= 0, colours, BLANK)
    return out.reshape(n, side, side), shapes
