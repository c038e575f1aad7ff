"""How close each preset's training step is to this machine's matmul peak, eager and compiled.

Per preset: matmul FLOPs per training step counted from the config
(rimppl.training.flops.step_flops, checked against torch.utils.flop_counter by
tests/test_flops.py), steps/s eager and compiled (benchmarks/compile_speed.py's side-by-side
timing), the achieved GFLOP/s, and its fraction of the machine's measured matmul peak at the
same precision (fp32: the steps run fp32, as ``bf16=auto`` picks on a CPU without bf16
units) and thread count: the best of square matmuls of a few sizes.

    python benchmarks/speed_of_light.py                                 # the CPU presets
    python benchmarks/speed_of_light.py --presets sudoku4-cpu --repeats 5
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import torch  # noqa: E402
from _timing import parse_with_threads  # noqa: E402
from compile_speed import CPU_PRESETS, train_row  # noqa: E402

from rimppl.training.flops import step_flops  # noqa: E402
from rimppl.training.precision import matmul_seconds  # noqa: E402
from rimppl.training.presets import PRESETS  # noqa: E402


def matmul_peak(dtype: torch.dtype, sizes=(512, 1024, 2048), repeats: int = 5) -> float:
    """The machine's matmul rate in FLOP/s: the best median over square sizes (each timed as
    the bf16 decision times it, :func:`rimppl.training.precision.matmul_seconds`)."""
    return max(2 * n**3 / matmul_seconds((n, n, n), dtype, repeats) for n in sizes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="*", default=CPU_PRESETS)
    parser.add_argument("--program", default="trm")
    parser.add_argument("--steps", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--warmup", type=int, default=2)
    args = parse_with_threads(parser)
    peak = matmul_peak(torch.float32)
    print(f"matmul peak, fp32, {torch.get_num_threads()} thread(s): {peak / 1e9:.1f} GFLOP/s")
    print(f"{'preset':>12} {'GFLOP/step':>10} {'eager/s':>8} {'comp/s':>8} {'eager GF/s':>10} "
          f"{'comp GF/s':>9} {'eager %':>7} {'comp %':>6}")  # fmt: skip
    for name in args.presets:
        cfg = PRESETS.build(name)
        flops = step_flops(cfg, cfg.build_task().meta)
        r = train_row(name, args.program, args)
        ge, gc = flops * r["eager"], flops * r["compiled"]
        print(f"{name:>12} {flops / 1e9:10.2f} {r['eager']:8.2f} {r['compiled']:8.2f} "
              f"{ge / 1e9:10.1f} {gc / 1e9:9.1f} {100 * ge / peak:6.1f}% "
              f"{100 * gc / peak:5.1f}%", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
