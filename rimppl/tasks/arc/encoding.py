"""ARC grids as token rows (TRM's ``build_arc_dataset.py`` encoding) and back.

A grid is placed at a top-left offset on a ``canvas`` x ``canvas`` square (30 in the
reference; smaller canvases suit CPU subsets of small tasks) and flattened row by row, so a
row has canvas**2 tokens from a vocabulary of 12:

====  ======================================================================
0     PAD: outside the grid (the ignore label of the loss)
1     EOS: the row just below the grid and the column just right of it, over the grid's own
      width and height (not the corner cell); absent on a side where the grid touches the
      canvas edge. It marks the size of the output, and is supervised.
2-11  colour c as c + 2
====  ======================================================================

Decoding is the reference's crop: the largest top-left rectangle whose tokens are all colours
(the first largest if several tie). A well-formed row decodes to its grid; a malformed
prediction decodes to whatever rectangle of colours it starts with (possibly empty).

>>> import numpy as np
>>> grid = np.array([[3, 0, 1], [0, 9, 0]], dtype=np.uint8)
>>> encode(grid, canvas=4).reshape(4, 4)
array([[ 5,  2,  3,  1],
       [ 2, 11,  2,  1],
       [ 1,  1,  1,  0],
       [ 0,  0,  0,  0]], dtype=uint8)
>>> decode(encode(grid, canvas=4)).tolist() == grid.tolist()
True
>>> crop_shapes(encode(grid, canvas=4)[None]).tolist()
[[2, 3]]
"""

from __future__ import annotations

import numpy as np
import torch

from rimppl.tasks import grids

PAD, EOS, COLOUR_OFFSET = 0, 1, 2
VOCAB_SIZE = 12
DEFAULT_CANVAS = 30


def encode(grid: np.ndarray, canvas: int = DEFAULT_CANVAS, offset=(0, 0)) -> np.ndarray:
    """(canvas**2,) uint8 tokens of one (h, w) colour grid placed at ``offset``."""
    grid = np.asarray(grid)
    h, w = grid.shape
    r, c = offset
    board = grids.pad((grid + COLOUR_OFFSET).astype(np.uint8), canvas, PAD, offset)
    if r + h < canvas:
        board[r + h, c : c + w] = EOS
    if c + w < canvas:
        board[r : r + h, c + w] = EOS
    return board.reshape(-1)


def crop_shapes(tokens: np.ndarray | torch.Tensor) -> np.ndarray:
    """(N, 2) rows and columns of the crop of each of (N, L) token rows (L a square).

    Row i of the crop holds the leading colour tokens common to rows 0..i; the crop is the
    (i + 1) x width of largest area, the first one if several tie (as the reference scans).
    """
    t = tokens.cpu().numpy() if isinstance(tokens, torch.Tensor) else np.asarray(tokens)
    n, length = t.shape
    side = _side(length)
    colour = ((t >= COLOUR_OFFSET) & (t < VOCAB_SIZE)).view(np.uint8)  # (N, L)
    # (N, S) leading colours of each canvas row (uint8 products stay 0/1: no int64 copy)
    lead = np.cumprod(colour.reshape(n, side, side), axis=-1, dtype=np.uint8).sum(-1)
    width = np.minimum.accumulate(lead, axis=-1)  # (N, S): widest crop with i + 1 rows
    area = width * np.arange(1, side + 1)
    rows = area.argmax(-1)  # the first maximum
    best = np.take_along_axis(width, rows[:, None], -1)[:, 0]
    rows = np.where(best > 0, rows + 1, 0)
    return np.stack([rows, best], axis=-1).astype(np.int64)


def decode(tokens: np.ndarray | torch.Tensor) -> np.ndarray:
    """The (h, w) uint8 colour grid of one token row (its crop; (0, 0) if it has none)."""
    t = tokens.cpu().numpy() if isinstance(tokens, torch.Tensor) else np.asarray(tokens)
    (h, w), side = crop_shapes(t[None])[0], _side(t.shape[-1])
    return (grids.crop(t.reshape(side, side), (h, w)) - COLOUR_OFFSET).astype(np.uint8)


def _side(length: int) -> int:
    side = int(round(length**0.5))
    if side * side != length:
        raise ValueError(f"an ARC token row is a flattened square canvas; got length {length}")
    return side
