"""The cost of each Reweighter: training-step time of every RIM variant against TRM's, timed
side by side in one process (issue 16's "wall time per run, ratio to TRM, one machine").

The variant-quality runs record their own step seconds, but runs of one table ran at different
times beside different work, so their "time x TRM" column measures the load as much as the
Reweighter. Here every variant's trainer is built on the same preset (the same config the
quality runs train, ``_variant_runs.resolve``), warmed up, then timed in interleaved rounds of
``--steps`` optimizer steps (the order alternating between rounds), so all contenders share
the load of each moment; medians of CPU time (one thread: the step's own work) and of wall
time, per step, and their ratios to TRM.

    python benchmarks/variant_step_time.py --preset maze-cpu
    python benchmarks/variant_step_time.py --preset sudoku6-cpu --variants trm rima hrm --steps 5
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _timing import median_wall_and_cpu, parse_with_threads  # noqa: E402
from _variant_runs import BASELINE, GROUPS, VARIANTS, base_config, resolve  # noqa: E402

from rimppl.files import atomic_write_text  # noqa: E402
from rimppl.training.presets import PRESETS  # noqa: E402
from rimppl.training.trainer import Trainer  # noqa: E402


def step_times(preset: str, variants: list[str], steps: int, repeats: int, warmup: int,
               overrides: list[str]) -> dict[str, dict[str, float]]:  # fmt: skip
    """{variant: {"wall": s/step, "cpu": s/step}} timed side by side (see the module doc)."""
    base = base_config(preset, 0, overrides)
    trainers = {v: Trainer(resolve(v, base, seed=0)) for v in variants}

    def run(tr):
        return lambda: [tr.train_step() for _ in range(steps)]

    wall, cpu = median_wall_and_cpu({v: run(t) for v, t in trainers.items()}, repeats, warmup)
    return {v: {"wall": wall[v] / steps, "cpu": cpu[v] / steps} for v in variants}


def report(preset: str, times: dict[str, dict[str, float]], steps: int, repeats: int) -> str:
    base = times.get(BASELINE)
    lines = [
        f"**{preset}**: seconds per optimizer step, medians of {repeats} interleaved rounds "
        f"of {steps} steps, one thread",
        "",
        "| variant | CPU s/step | x TRM | wall s/step | x TRM |",
        "|---|---|---|---|---|",
    ]
    for v, t in times.items():
        rc = f"{t['cpu'] / base['cpu']:.2f}" if base else "-"
        rw = f"{t['wall'] / base['wall']:.2f}" if base else "-"
        lines.append(f"| {v} | {t['cpu']:.3f} | {rc} | {t['wall']:.3f} | {rw} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", choices=sorted(PRESETS.names()), default="maze-cpu")
    p.add_argument("--variants", nargs="*", choices=sorted(VARIANTS), default=GROUPS["q13"])
    p.add_argument("--steps", type=int, default=10, help="optimizer steps per timed round")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--warmup", type=int, default=1, help="untimed rounds first")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None, help="also write the figures as JSON (a new file)")
    args = parse_with_threads(p)
    if args.steps < 1 or args.repeats < 1 or args.warmup < 0:
        p.error("--steps and --repeats must be at least 1, --warmup at least 0")
    if args.out and Path(args.out).exists():
        p.error(f"--out {args.out} exists: give a new file")
    times = step_times(args.preset, args.variants, args.steps, args.repeats, args.warmup,
                       args.set)  # fmt: skip
    print(report(args.preset, times, args.steps, args.repeats))
    if args.out:
        record = {"preset": args.preset, "steps": args.steps, "repeats": args.repeats,
                  "set": args.set, "seconds_per_step": times}  # fmt: skip
        atomic_write_text(Path(args.out), json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
