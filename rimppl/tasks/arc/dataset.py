"""The augmented ARC training set: every training example of every augmented puzzle, as rows
made on demand from augmentation parameters, so memory does not grow with ``num_aug``.

:class:`AugmentedPuzzles` lists every (puzzle, augmentation) of a build, the identity first
for each puzzle; the one at index g has puzzle identifier g + 1 (identifier 0 is the
reference's "<blank>" puzzle, which no row uses), so a build has ``1 + len(groups)``
identifiers. :class:`ARCTrainingSet` holds each training example once, as colour canvases,
and renders rows (dihedral, recolouring, translation, EOS) for whatever rows are asked.

Rows are drawn as the reference's sampler visits them: a puzzle with probability
proportional to its number of training examples, one of its augmentations uniformly, one of
its examples uniformly; the translation of each (augmented puzzle, example) is fixed (see
:mod:`rimppl.tasks.arc.augment`), so the set has ``len(ds)`` distinct rows, indexable with
``ds.rows``.

Memory, S the canvas side, E the training examples (3,987 for ARC-AGI-1), G the augmented
puzzles (877k for ARC-AGI-1 at ``num_aug=1000``, 1.19M for ARC-AGI-2):

- examples: 2 E S^2 + 48 E bytes (7.4 MB for ARC-AGI-1 at S = 30);
- augmentations: 19 G + 8 P bytes (17 MB for ARC-AGI-1 at ``num_aug=1000``, 23 MB for
  ARC-AGI-2), whatever the number of rows;
- the renderer's map table: 16 S^4 bytes once (13 MB at S = 30, 0.3 MB at S = 12);
- a draw of n rows: 16 n S^2 bytes of output (long tensors) plus ~40 n S^2 bytes of
  temporaries (n = 768, S = 30: 11 MB out, ~30 MB transient), independent of ``num_aug``.

So ``num_aug`` costs 19 bytes per augmented puzzle and nothing per row: the materialised
reference set (3.6M rows for ARC-AGI-1 at ``num_aug=1000``) would take 3.3 GB per uint8
array. Rendering 768 rows at S = 30 takes ~0.1 s on one core.

>>> import numpy as np
>>> from rimppl.tasks.arc.io import Pair, Puzzle
>>> from rimppl.tasks.arc.build import ARCBuild
>>> g = lambda rows: np.array(rows, dtype=np.uint8)
>>> p = Puzzle("p", (Pair(g([[1, 2]]), g([[2, 1]])),), (Pair(g([[3, 4]]), g([[4, 3]])),), "-")
>>> build = ARCBuild((p,), ("s",), (False,), "s", {})
>>> groups = AugmentedPuzzles.of(build, num_aug=3, seed=0)
>>> ds = ARCTrainingSet(build, groups, canvas=4)
>>> groups.num_identifiers, len(ds)                  # 4 augmented puzzles x 2 examples
(5, 8)
>>> batch = ds.sample(6, np.random.default_rng(0))
>>> batch.inputs.shape, int(batch.puzzle_ids.min()) >= 1
(torch.Size([6, 16]), True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rimppl.tasks.arc import augment
from rimppl.tasks.arc.build import ARCBuild
from rimppl.tasks.arc.io import Pair
from rimppl.tasks.arc.render import BLANK, render, transformed_shapes
from rimppl.tasks.base import Batch, TaskError


@dataclass(frozen=True, eq=False)
class AugmentedPuzzles:
    """Every (puzzle, augmentation) of a build; see the module docstring."""

    puzzle: np.ndarray  # (G,) int64 puzzle index
    k: np.ndarray  # (G,) uint8 dihedral transform
    perm: np.ndarray  # (G, 10) uint8 colour permutation
    start: np.ndarray  # (P + 1,) int64: puzzle p's augmentations are start[p]:start[p + 1]

    @classmethod
    def of(cls, build: ARCBuild, num_aug: int, seed: int = 0) -> AugmentedPuzzles:
        """``num_aug`` distinct augmentations besides the identity for every puzzle, each
        drawn from its own stream ``default_rng([seed, puzzle_seed(id)])`` (so selecting
        other puzzles changes none of them)."""
        ks, perms = [], []
        for i, p in enumerate(build.puzzles):
            rng = np.random.default_rng([seed, augment.puzzle_seed(p.id)])
            k, perm = augment.augmentations(build.visible_grids(i), num_aug, rng)
            ks.append(k)
            perms.append(perm)
        sizes = np.array([len(k) for k in ks], dtype=np.int64)
        return cls(
            puzzle=np.repeat(np.arange(len(ks)), sizes),
            k=np.concatenate(ks).astype(np.uint8),
            perm=np.concatenate(perms).astype(np.uint8),
            start=np.concatenate([[0], np.cumsum(sizes)]),
        )

    def __len__(self) -> int:
        return len(self.puzzle)

    @property
    def sizes(self) -> np.ndarray:
        """(P,) augmentations per puzzle, the identity included."""
        return np.diff(self.start)

    @property
    def num_identifiers(self) -> int:
        """1 (the blank identifier 0) + one per augmented puzzle."""
        return 1 + len(self)


@dataclass(frozen=True, eq=False)
class PairCanvases:
    """Pairs as colour canvases: grids at the top left, ``BLANK`` elsewhere."""

    inputs: np.ndarray  # (E, S, S) uint8
    outputs: np.ndarray  # (E, S, S) uint8 (all BLANK where the output is unknown)
    input_shapes: np.ndarray  # (E, 2) int64
    output_shapes: np.ndarray  # (E, 2) int64 ((0, 0) where unknown)

    @classmethod
    def of(cls, pairs: list[Pair], canvas: int) -> PairCanvases:
        n = len(pairs)
        ins = np.full((n, canvas, canvas), BLANK, dtype=np.uint8)
        outs = np.full((n, canvas, canvas), BLANK, dtype=np.uint8)
        shapes = np.zeros((n, 2, 2), dtype=np.int64)
        for e, pair in enumerate(pairs):
            for side, (board, grid) in enumerate(((ins, pair.input), (outs, pair.output))):
                if grid is None:
                    continue
                h, w = grid.shape
                if h > canvas or w > canvas:
                    raise TaskError(f"a {h}x{w} grid does not fit the {canvas}x{canvas} canvas")
                board[e, :h, :w] = grid
                shapes[e, side] = h, w
        return cls(ins, outs, shapes[:, 0], shapes[:, 1])

    def __len__(self) -> int:
        return len(self.inputs)


class ARCTrainingSet:
    """Rows of the augmented training set, rendered on demand (see the module docstring).

    Args:
        build: the composition (its training pairs are the examples).
        groups: its augmented puzzles.
        canvas: the canvas side S (every grid must fit it).
        translate: random top-left offsets on every example but one of each augmented puzzle.
        seed: the translation hash's seed.
    """

    def __init__(
        self,
        build: ARCBuild,
        groups: AugmentedPuzzles,
        canvas: int,
        translate: bool = True,
        seed: int = 0,
    ):
        pairs, owner, index = [], [], []
        for i in range(len(build.puzzles)):
            mine = build.training_pairs(i)
            pairs += mine
            owner += [i] * len(mine)
            index += range(len(mine))
        if not pairs:
            raise TaskError("the ARC build has no training example: select more tasks")
        self.canvas, self.translate, self.seed, self.groups = canvas, translate, seed, groups
        self.examples = PairCanvases.of(pairs, canvas)
        self.example_puzzle = np.asarray(owner, dtype=np.int64)  # (E,)
        self.example_index = np.asarray(index, dtype=np.int64)  # (E,) within its puzzle
        per_puzzle = np.bincount(self.example_puzzle, minlength=len(build.puzzles))
        self.example_count = per_puzzle  # (P,) training examples per puzzle
        self.example_start = np.concatenate([[0], np.cumsum(per_puzzle)])  # (P + 1,)
        self.row_start = np.concatenate([[0], np.cumsum(per_puzzle * groups.sizes)])

    def __len__(self) -> int:
        """Rows of the augmented set: sum over puzzles of augmentations x examples."""
        return int(self.row_start[-1])

    def render(self, group: np.ndarray, example: np.ndarray) -> Batch:
        """The rows of augmented puzzles ``group`` (n,) on training examples ``example`` (n,)
        (indices into the example table)."""
        g, e = np.asarray(group, np.int64), np.asarray(example, np.int64)
        ex, k, perm = self.examples, self.groups.k[g], self.groups.perm[g]
        ins, outs = ex.input_shapes[e], ex.output_shapes[e]
        offsets = np.zeros((len(g), 2), dtype=np.int64)
        if self.translate:
            room = self.canvas - np.maximum(transformed_shapes(ins, k), transformed_shapes(outs, k))
            count = self.example_count[self.example_puzzle[e]]
            offsets = augment.translations(self.seed, g, self.example_index[e], count, room)
        x = render(ex.inputs[e], ins, k, perm, offsets, self.canvas)
        y = render(ex.outputs[e], outs, k, perm, offsets, self.canvas)
        ids = torch.as_tensor(g + 1, dtype=torch.long)
        return Batch(torch.as_tensor(x).long(), torch.as_tensor(y).long(), ids)

    def rows(self, index: np.ndarray) -> Batch:
        """Rows ``index`` (n,) of the set, ordered by puzzle, augmentation, example."""
        r = np.asarray(index, dtype=np.int64)
        if r.size and (r.min() < 0 or r.max() >= len(self)):
            raise IndexError(f"ARC training rows are 0..{len(self) - 1}")
        p = np.searchsorted(self.row_start, r, side="right") - 1
        local = r - self.row_start[p]
        count = self.example_start[p + 1] - self.example_start[p]
        group = self.groups.start[p] + local // count
        return self.render(group, self.example_start[p] + local % count)

    def sample(self, n: int, rng: np.random.Generator) -> Batch:
        """n rows drawn as the reference's sampler visits them (see the module docstring)."""
        e = rng.integers(0, len(self.examples), n)
        p = self.example_puzzle[e]
        g = self.groups.start[p] + rng.integers(0, self.groups.sizes[p])
        return self.render(g, e)


class ARCStream:
    """The training stream: the rows of step ``step`` on ``rank`` come from
    ``numpy.random.default_rng([seed, step, rank])``, so a resumed run draws what the
    uninterrupted one would."""

    def __init__(self, data: ARCTrainingSet, seed: int):
        self.data, self.seed = data, seed

    def draw(self, n: int, step: int, rank: int = 0) -> Batch:
        return self.data.sample(n, np.random.default_rng([self.seed, step, rank]))
