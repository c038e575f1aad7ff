"""Held-out Sudoku rows against a run's training stream: shared puzzles and shared solution
grids, under the held-out rule (holdout=2) and as runs made before it drew (holdout=1).

For each preset, the stream's rows ``draw(batch_size, step)`` for every step 1..train_steps
(what the run can draw; ACT refills draw fewer rows per step) are compared with test splits
``rimppl eval`` can build: the run's own, larger ones, and one with other blanks. It prints,
per split, the rows whose puzzle the stream drew, and the rows whose solution grid it drew.

    python benchmarks/sudoku_holdout.py                       # tiny and sudoku4-cpu, ~2 min
    python benchmarks/sudoku_holdout.py --presets sudoku6-cpu --steps 300

Measured (a 2-core machine shared with other jobs, the first command): with the rule, 0
shared puzzles for every split (own, 2,000, 5,000 rows, +2 blanks) of both presets. As runs
made before it drew (holdout=1), sudoku4-cpu's 2,000-row split shares 60 puzzles with its
500 x 64 rows and its 5,000-row split 162 (its own 512 rows: 0); tiny's 6 x 8 rows share none.
Solution grids: 4x4 has 288 grids, and sudoku4-cpu's rows hold all of them, so 100% of every
test split's solution grids were drawn in training (either rule); tiny's 48 rows hold 45
grids: 12-19% of its test rows' grids. 6x6 (second command, stopped after the first two
splits): 300 x 64 rows hold 19,194 distinct grids, and none of the 512- or 2,000-row
splits' solution grids (0 shared puzzles too).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from rimppl.tasks import TASKS
from rimppl.training.presets import PRESETS


def keys(tokens: torch.Tensor) -> set[bytes]:
    return {row.tobytes() for row in tokens.numpy().astype(np.int8)}


def measure(preset: str, steps: int | None, holdout: int) -> None:
    config = PRESETS.build(preset)
    options = {**config.task_options, "holdout": holdout}
    steps = steps or config.train_steps
    stream = TASKS.build("sudoku", **options).stream(config.seed)
    batches = [stream.draw(config.batch_size, s) for s in range(1, steps + 1)]
    puzzles = keys(torch.cat([b.inputs for b in batches]))
    grids = keys(torch.cat([b.labels for b in batches]))
    own = int(options.get("test_size", 512))
    blanks = int(options["num_blanks"])
    changes = [{}, {"test_size": 2000}, {"test_size": 5000}, {"num_blanks": blanks + 2}]
    print(f"{preset} holdout={holdout}: {steps} steps x {config.batch_size} rows, "
          f"{len(puzzles)} distinct puzzles, {len(grids)} distinct solution grids")  # fmt: skip
    for change in changes:
        split = TASKS.build("sudoku", **{**options, **change}).test_split()
        x, y = split.inputs.numpy().astype(np.int8), split.labels.numpy().astype(np.int8)
        same_puzzle = sum(r.tobytes() in puzzles for r in x)
        same_grid = sum(r.tobytes() in grids for r in y)
        name = ", ".join(f"{k}={v}" for k, v in change.items()) or f"own ({own} rows)"
        print(f"  {name:>22}: {same_puzzle:5d} of {len(x)} puzzles drawn in training, "
              f"{same_grid:5d} ({same_grid / len(y):.1%}) solution grids drawn")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--presets", nargs="*", default=["tiny", "sudoku4-cpu"])
    p.add_argument("--steps", type=int, default=None, help="default: the preset's train_steps")
    args = p.parse_args()
    torch.set_num_threads(1)
    for preset in args.presets:
        for holdout in (2, 1):
            measure(preset, args.steps, holdout)


if __name__ == "__main__":
    main()
