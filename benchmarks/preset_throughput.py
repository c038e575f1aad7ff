"""Training throughput of task presets in fp32 and bf16 autocast: samples/s side by side.

Runs each preset's trainer for ``--steps`` optimizer steps after a few warm-up steps, for
each precision, the contenders interleaved round by round (medians over ``--repeats``), and
prints optimizer steps/s, row-steps/s (batch rows x supervision steps) and samples/s (new
rows started per second; each stays in the batch for up to N_sup steps), and the bf16/fp32
speed ratio.

    python benchmarks/preset_throughput.py                             # the CPU presets
    python benchmarks/preset_throughput.py --presets sudoku6-cpu --precisions off on
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _timing import parse_with_threads  # noqa: E402

from rimppl.training.presets import PRESETS  # noqa: E402
from rimppl.training.trainer import Trainer  # noqa: E402

CPU_PRESETS = [n for n in ("sudoku4-cpu", "sudoku6-cpu", "maze-cpu", "arc-cpu") if n in PRESETS]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="*", default=CPU_PRESETS)
    parser.add_argument("--precisions", nargs="*", default=["off", "on"], help="bf16 off/on")
    parser.add_argument("--steps", type=int, default=10, help="timed steps per repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=3)
    args = parse_with_threads(parser)
    for name in args.presets:
        trainers = {}
        for bf16 in args.precisions:
            cfg = replace(PRESETS.build(name), threads=args.threads, progress=False, bf16=bf16)
            trainers[bf16] = Trainer(cfg, None)
            for _ in range(args.warmup):
                trainers[bf16].train_step()
        times = {b: [] for b in trainers}
        samples = {b: [] for b in trainers}
        for r in range(args.repeats):
            order = list(trainers) if r % 2 == 0 else list(trainers)[::-1]
            for b in order:
                tr = trainers[b]
                s0, t0 = tr.samples, time.perf_counter()
                for _ in range(args.steps):
                    tr.train_step()
                times[b].append(time.perf_counter() - t0)
                samples[b].append(tr.samples - s0)
        cfg = trainers[args.precisions[0]].config
        for b in trainers:
            dt = statistics.median(times[b])
            rows = cfg.batch_size * args.steps / dt
            per_s = statistics.median(s / t for s, t in zip(samples[b], times[b], strict=True))
            print(f"{name:>12} bf16={b:>3}: {args.steps / dt:6.2f} steps/s, {rows:8.1f} "
                  f"row-steps/s, {per_s:7.1f} samples/s (batch {cfg.batch_size}, D={cfg.dim}, "
                  f"T={cfg.cycles}, n={cfg.steps}, mixer {cfg.mixer})")  # fmt: skip
        if {"off", "on"} <= set(trainers):
            ratio = statistics.median(times["off"]) / statistics.median(times["on"])
            print(f"{name:>12} bf16 speed-up over fp32: {ratio:.2f}x")


if __name__ == "__main__":
    main()
