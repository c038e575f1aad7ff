"""ARC-AGI-1 and ARC-AGI-2 as a task, the reference pipeline of TRM's
``build_arc_dataset.py`` and ``evaluators/arc.py`` in small pieces:

==============  ==========================================================================
io              readers: one JSON per task, Kaggle challenges + solutions, arckit
build           named subsets, the reference compositions, CPU-sized cuts, the leak check
encoding        grids <-> tokens on a canvas (PAD 0, EOS 1, colour c -> c + 2), the crop
augment         per-puzzle dihedral x colour permutations (deduplicated), translations
render          batched, vectorised rendering of augmented grids and its inverse
dataset         augmented puzzles (identifiers) and the on-demand training rows
testset         the held-out split: every test input under every augmentation
vote            crop, un-augment, vote, pass@K (TRM's and HRM's aggregations)
submission      ARC Prize submission.json and its score
task            ARCTask, the Task protocol
==============  ==========================================================================

>>> from rimppl.tasks.arc import encode, decode
>>> import numpy as np
>>> decode(encode(np.array([[7, 0]], dtype=np.uint8), canvas=3)).tolist()
[[7, 0]]
"""

from rimppl.tasks.arc.build import SUBSETS, VERSIONS, ARCBuild, ARCLeakError, compose, load_subset
from rimppl.tasks.arc.dataset import ARCStream, ARCTrainingSet, AugmentedPuzzles
from rimppl.tasks.arc.encoding import EOS, PAD, VOCAB_SIZE, crop_shapes, decode, encode
from rimppl.tasks.arc.io import (
    ARCFormatError,
    Pair,
    Puzzle,
    Subset,
    load_arckit,
    load_challenges,
    load_task_dir,
    load_task_file,
)
from rimppl.tasks.arc.submission import make_submission, score_submission, write_submission
from rimppl.tasks.arc.task import ARCOptions, ARCTask
from rimppl.tasks.arc.testset import make_test_split
from rimppl.tasks.arc.vote import Votes, pass_at_k, vote

__all__ = [
    "EOS",
    "PAD",
    "SUBSETS",
    "VERSIONS",
    "VOCAB_SIZE",
    "ARCBuild",
    "ARCFormatError",
    "ARCLeakError",
    "ARCOptions",
    "ARCStream",
    "ARCTask",
    "ARCTrainingSet",
    "AugmentedPuzzles",
    "Pair",
    "Puzzle",
    "Subset",
    "Votes",
    "compose",
    "crop_shapes",
    "decode",
    "encode",
    "load_arckit",
    "load_challenges",
    "load_subset",
    "load_task_dir",
    "load_task_file",
    "make_submission",
    "make_test_split",
    "pass_at_k",
    "score_submission",
    "vote",
    "write_submission",
]
