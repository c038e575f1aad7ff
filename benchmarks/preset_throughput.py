"""Training throughput of the CPU presets: optimizer steps/s and puzzles (samples)/s.

Runs each preset's trainer for ``--steps`` optimizer steps after a few warm-up steps and
prints steps/s, row-steps/s (batch rows x supervision steps) and samples/s (new puzzles
started per second; each puzzle stays in the batch for up to N_sup steps).

    python benchmarks/preset_throughput.py                     # sudoku4-cpu, sudoku6-cpu
    python benchmarks/preset_throughput.py --presets tiny --steps 20
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _timing import parse_with_threads  # noqa: E402

from rimppl.training.presets import PRESETS  # noqa: E402
from rimppl.training.trainer import Trainer  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="*", default=["sudoku4-cpu", "sudoku6-cpu"])
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    args = parse_with_threads(parser)
    for name in args.presets:
        cfg = replace(PRESETS.build(name), threads=0, progress=False, test_size=16)
        tr = Trainer(cfg, None)
        for _ in range(args.warmup):
            tr.train_step()
        s0, t0 = tr.samples, time.perf_counter()
        for _ in range(args.steps):
            tr.train_step()
        dt = time.perf_counter() - t0
        rows = cfg.batch_size * args.steps / dt
        samples = (tr.samples - s0) / dt
        print(f"{name:>12}: {args.steps / dt:6.2f} steps/s, {rows:8.1f} row-steps/s, "
              f"{samples:7.1f} samples/s (batch {cfg.batch_size}, D={cfg.dim}, "
              f"T={cfg.cycles}, n={cfg.steps})")  # fmt: skip


if __name__ == "__main__":
    main()
