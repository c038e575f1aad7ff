"""Grid operations tasks share: the 8 dihedral transforms with their inverses, colour
permutations, and padding / cropping onto a fixed canvas.

Grids are numpy arrays or torch tensors whose last two axes are (rows, columns); leading axes
are a batch. The dihedral numbering (the reference ARC pipeline's):

====  =======================  =======
k     transform                inverse
====  =======================  =======
0     identity                 0
1     rotate 90 (anticlockwise) 3
2     rotate 180               2
3     rotate 270               1
4     flip left-right          4
5     flip up-down             5
6     transpose                6
7     anti-transpose           7
====  =======================  =======

>>> import numpy as np
>>> g = np.arange(6).reshape(2, 3)
>>> dihedral(g, 1)
array([[2, 5],
       [1, 4],
       [0, 3]])
>>> all(np.array_equal(dihedral(dihedral(g, k), DIHEDRAL_INVERSE[k]), g) for k in range(8))
True
>>> perm = colour_permutation(np.random.default_rng(0))     # colour 0 stays 0
>>> int(perm[0]), sorted(perm.tolist()) == list(range(10))
(0, True)
>>> np.array_equal(permute_colours(permute_colours(g, perm), invert_permutation(perm)), g)
True
"""

from __future__ import annotations

import numpy as np
import torch

DIHEDRAL_INVERSE = (0, 3, 2, 1, 4, 5, 6, 7)
NUM_DIHEDRAL = 8

Grid = np.ndarray | torch.Tensor


def _check_k(k: int) -> int:
    k = int(k)
    if not 0 <= k < NUM_DIHEDRAL:
        raise ValueError(f"dihedral transform index must be in 0..7, got {k}")
    return k


def dihedral(grid: Grid, k: int) -> Grid:
    """Apply dihedral transform ``k`` (see the table) to the last two axes."""
    k = _check_k(k)
    if isinstance(grid, torch.Tensor):
        rot = lambda g, n: torch.rot90(g, n, dims=(-2, -1))  # noqa: E731
        flip = lambda g, ax: torch.flip(g, dims=(ax,))  # noqa: E731
        swap = lambda g: g.transpose(-2, -1)  # noqa: E731
    else:
        rot = lambda g, n: np.rot90(g, n, axes=(-2, -1))  # noqa: E731
        flip = lambda g, ax: np.flip(g, axis=ax)  # noqa: E731
        swap = lambda g: np.swapaxes(g, -2, -1)  # noqa: E731
    if k == 0:
        out = grid
    elif k <= 3:
        out = rot(grid, k)
    elif k == 4:
        out = flip(grid, -1)
    elif k == 5:
        out = flip(grid, -2)
    elif k == 6:
        out = swap(grid)
    else:  # anti-transpose: mirror across the anti-diagonal
        out = flip(rot(grid, 1), -1)
    if isinstance(out, torch.Tensor):
        return out.contiguous()
    return np.ascontiguousarray(out)


def inverse_dihedral(grid: Grid, k: int) -> Grid:
    """Undo dihedral transform ``k``."""
    return dihedral(grid, DIHEDRAL_INVERSE[_check_k(k)])


def dihedral_batch(grids: Grid, ks: Grid) -> Grid:
    """Transform square grids (N, S, S) row by row, ``ks`` (N,) the transform of each row.

    One vectorised call per distinct transform (at most 8), never a loop over rows.
    """
    if grids.shape[-1] != grids.shape[-2]:
        raise ValueError(
            f"dihedral_batch needs square grids to keep one shape, got {tuple(grids.shape)}"
        )
    ks_np = np.asarray(ks.cpu() if isinstance(ks, torch.Tensor) else ks).astype(np.int64)
    if ks_np.shape != (grids.shape[0],):
        raise ValueError(f"need one transform per grid: {ks_np.shape} for {grids.shape[0]} grids")
    out = grids.clone() if isinstance(grids, torch.Tensor) else grids.copy()
    for k in np.unique(ks_np):
        rows = np.nonzero(ks_np == k)[0]
        idx = rows
        if isinstance(grids, torch.Tensor):
            idx = torch.as_tensor(rows, device=grids.device)
        out[idx] = dihedral(grids[idx], int(k))
    return out


def colour_permutation(rng: np.random.Generator, colours: int = 10) -> np.ndarray:
    """A random permutation of colours 1..colours-1; colour 0 (the background) stays."""
    return np.concatenate([[0], 1 + rng.permutation(colours - 1)]).astype(np.int64)


def invert_permutation(perm: np.ndarray) -> np.ndarray:
    """The permutation that undoes ``perm`` (inverse[perm[c]] = c)."""
    perm = np.asarray(perm, dtype=np.int64)
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(len(perm))
    return inverse


def permute_colours(grid: Grid, perm: np.ndarray | torch.Tensor) -> Grid:
    """Recolour every cell c as perm[c]."""
    if isinstance(grid, torch.Tensor):
        return torch.as_tensor(perm, device=grid.device)[grid.long()].to(grid.dtype)
    return np.asarray(perm)[grid]


def pad(grid: np.ndarray, size: int, fill: int, offset: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Place ``grid`` (h, w) on a ``size`` x ``size`` canvas of ``fill`` at ``offset``."""
    h, w = grid.shape[-2:]
    r, c = offset
    if r < 0 or c < 0 or r + h > size or c + w > size:
        raise ValueError(f"a {h}x{w} grid at offset {offset} does not fit a {size}x{size} canvas")
    canvas = np.full(grid.shape[:-2] + (size, size), fill, dtype=grid.dtype)
    canvas[..., r : r + h, c : c + w] = grid
    return canvas


def crop(canvas: np.ndarray, shape: tuple[int, int], offset: tuple[int, int] = (0, 0)):
    """The (h, w) block of ``canvas`` at ``offset`` (the inverse of :func:`pad`)."""
    (h, w), (r, c) = shape, offset
    return canvas[..., r : r + h, c : c + w]
