"""Bitboards: many mazes as packed bits, for the generator's millions of breadth-first searches.

A batch of (N, S, S) bool grids becomes (N, S, W) unsigned words: row r of maze i is the W
words ``bits[i, r]``. A row fits one word of the smallest unsigned type that holds S bits
(uint8 up to S = 8, ..., uint64 up to 64: less memory to stream); wider grids use W =
ceil(S / 64) uint64 words, column c being bit c % 64 of word c // 64. One BFS
level of every maze is then a handful of whole-array shifts, ORs and ANDs: 64 cells per
machine operation, with no Python loop over mazes. Bits beyond column S-1 are always 0 in
the open-cell mask, which is what keeps shifts from leaking across the edge.

>>> import numpy as np
>>> grid = np.array([[[1, 1, 0],
...                   [0, 1, 1],
...                   [1, 0, 1]]], dtype=bool)
>>> open_ = pack(grid)
>>> start = cell_bits(np.array([0]), 3)                # the top-left cell
>>> frontier, unseen, sizes = start, open_ & ~start, []
>>> while frontier.any():
...     sizes.append(int(popcount(frontier)[0]))
...     frontier = expand(frontier, unseen)
...     unseen ^= frontier
>>> sizes                      # cells at distance 0, 1, 2, 3, 4 from the top-left corner
[1, 1, 1, 1, 1]
>>> bool((unpack(open_, 3) == grid).all())
True
"""

from __future__ import annotations

import numpy as np


def word_type(size: int) -> np.dtype:
    """The word of an S-wide grid's rows."""
    for dtype in (np.uint8, np.uint16, np.uint32):
        if size <= 8 * np.dtype(dtype).itemsize:
            return np.dtype(dtype)
    return np.dtype(np.uint64)


def words(size: int) -> int:
    """Words per row of an S-wide grid."""
    return 1 if size <= 64 else (size + 63) // 64


def pack(grid: np.ndarray) -> np.ndarray:
    """(N, S, S) bool -> (N, S, W) bitboards."""
    n, rows, size = grid.shape
    dtype, w = word_type(size), words(size)
    packed = np.packbits(grid, axis=-1, bitorder="little")  # (N, S, ceil(S/8)) bytes
    padded = np.zeros((n, rows, dtype.itemsize * w), dtype=np.uint8)
    padded[..., : packed.shape[-1]] = packed
    return padded.view(dtype.newbyteorder("<")).astype(dtype)


def cell_bits(cell: np.ndarray, size: int) -> np.ndarray:
    """(N, S, W) boards with one bit set each, at the flat cell indices ``cell`` (N,)."""
    dtype = word_type(size)
    bits = np.zeros((len(cell), size, words(size)), dtype=dtype)
    row, col = np.divmod(np.asarray(cell, dtype=np.int64), size)
    bits[np.arange(len(cell)), row, col // 64] = np.left_shift(
        dtype.type(1), (col % 64).astype(dtype)
    )
    return bits


def unpack(bits: np.ndarray, size: int) -> np.ndarray:
    """(N, S, W) uint64 -> (N, S, S) bool."""
    as_bytes = bits.astype(bits.dtype.newbyteorder("<")).view(np.uint8)  # little-endian bytes
    return np.unpackbits(as_bytes, axis=-1, bitorder="little")[..., :size].astype(bool)


def expand(frontier: np.ndarray, unseen: np.ndarray) -> np.ndarray:
    """The next BFS level: cells of ``unseen`` (open, not reached yet) next to ``frontier``."""
    one = frontier.dtype.type(1)
    new = frontier << one  # left / right neighbours within a word
    new |= frontier >> one
    if frontier.shape[-1] > 1:  # carry bits across (uint64) word boundaries
        top = frontier.dtype.type(63)
        new[..., 1:] |= frontier[..., :-1] >> top
        new[..., :-1] |= frontier[..., 1:] << top
    new[:, 1:] |= frontier[:, :-1]  # the row above / below
    new[:, :-1] |= frontier[:, 1:]
    new &= unseen
    return new


def popcount(bits: np.ndarray) -> np.ndarray:
    """(N,) number of set bits of each maze's board."""
    flat = bits.reshape(len(bits), int(np.prod(bits.shape[1:])))
    if hasattr(np, "bitwise_count"):  # numpy >= 2.0
        return np.bitwise_count(flat).sum(-1, dtype=np.int64)
    as_bytes = flat.astype(flat.dtype.newbyteorder("<")).view(np.uint8)
    return np.unpackbits(as_bytes, axis=-1).sum(-1, dtype=np.int64)
