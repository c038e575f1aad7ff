"""bf16 autocast against fp32: training speed, held-out accuracy, and SMC's log-weights.

Three figures, each precision side by side in one process:

1. speed: training steps/s of ``--speed-preset`` (sudoku6-cpu) in bf16 and fp32, eager,
   the two trainers alternating round by round; medians of ``--repeats`` rounds of
   ``--steps`` steps, ratio of CPU-time medians (wall-clock in brackets);
2. accuracy: held-out exact after a short run of ``--quality-preset`` (sudoku4-cpu, its own
   500 steps) per seed and precision, the EMA weights, at the last supervision step; the
   bf16 run scored as trained (under autocast) and in fp32 (as ``rimppl eval`` scores it);
3. SMC: the bf16-trained reasoner under SMC (halting-head potentials, no resampling, so the
   particles of the two runs stay paired) in fp32 and under autocast at the same seed:
   |difference| of the log-evidence and of the final q_halt.

    python benchmarks/bf16_training.py                    # ~6 min on one thread
    python benchmarks/bf16_training.py --seeds 0 --quality-steps 200 --repeats 3   # quick

bf16 runs everywhere (``bf16=on``): a CPU without bf16 units emulates it, slowly, so there the
speed figure says what ``bf16=auto`` avoids.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
from dataclasses import replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from _timing import median_wall_and_cpu, parse_with_threads  # noqa: E402

from rimppl.evaluation.particles import ParticleConfig, episode_machine  # noqa: E402
from rimppl.programs import PROGRAMS  # noqa: E402
from rimppl.seeding import seeded  # noqa: E402
from rimppl.training.precision import cpu_bf16_features  # noqa: E402
from rimppl.training.presets import PRESETS  # noqa: E402
from rimppl.training.trainer import Trainer  # noqa: E402

BF16 = dict(device_type="cpu", dtype=torch.bfloat16)


def speed(preset: str, steps: int, repeats: int, threads: int) -> None:
    trainers = {}
    for bf16 in ("on", "off"):
        cfg = replace(PRESETS.build(preset), bf16=bf16, compile="off", threads=threads,
                      progress=False)  # fmt: skip
        trainers[bf16] = Trainer(cfg, None)

    def run(tr):
        return lambda: [tr.train_step() for _ in range(steps)]

    wall, cpu = median_wall_and_cpu({b: run(t) for b, t in trainers.items()}, repeats, warmup=1)
    sps = {b: steps / cpu[b] for b in cpu}
    print(f"speed, {preset} eager, one thread, median of {repeats} rounds of {steps} steps:")
    ratio, wall_ratio = cpu["off"] / cpu["on"], wall["off"] / wall["on"]
    print(f"  fp32 {sps['off']:.2f} steps/s, bf16 {sps['on']:.2f} steps/s (CPU time): "
          f"bf16/fp32 {ratio:.2f}x ({wall_ratio:.2f}x wall)")  # fmt: skip


def smc_compare(trainer: Trainer, problems: int, particles: int) -> str:
    """|log Z| and |q_halt| differences, fp32 vs bf16 autocast, on one reasoner and seed."""
    model, task = trainer.eval_model.eval(), trainer.task
    tokens, ids = trainer.test.inputs[:problems], trainer.test.puzzle_ids[:problems]
    sup = trainer.config.test_time()[0]
    cfg = ParticleConfig(particles=particles, weight="qhalt", form="potential", noise=0.1,
                         resample="never")  # fmt: skip
    out = {}
    for bf in (False, True):
        record: dict = {}
        machine = episode_machine(model, task, cfg, record=record, weighted_steps=sup)
        with torch.no_grad(), seeded(0), torch.autocast(**BF16, enabled=bf):
            x = model.trm.embed(tokens, ids)
            y0, z0 = model.initial_carry(len(tokens))
            res = machine.run(cfg.interpreter(), x, y0, z0, tokens,
                              inner=PROGRAMS.build(model.program_name).program, sup_steps=sup,
                              cycles=model.cycles, steps=model.steps)  # fmt: skip
        out[bf] = (res.log_evidence.double(), torch.stack(record["q_halt"]).double())
    dz = (out[True][0] - out[False][0]).abs()
    dq = (out[True][1] - out[False][1]).abs()
    return (f"log Z {out[False][0].mean():.2f} (mean), |dlog Z| median {dz.median():.4f} max "
            f"{dz.max():.4f}; |dq_halt| median step 1 {dq[0].median():.4f}, last step "
            f"{dq[-1].median():.4f} (q_halt mean {out[False][1][-1].mean():.2f})")  # fmt: skip


def quality(preset: str, seeds: list[int], steps: int | None, threads: int, smc: bool) -> None:
    print(f"accuracy, {preset}{f' {steps} steps' if steps else ''}, EMA weights, held-out exact "
          "at the last supervision step:")  # fmt: skip
    results: dict[str, list[float]] = {"fp32": [], "bf16": [], "bf16, scored in fp32": []}
    for seed in seeds:
        row = []
        for bf16 in ("off", "on"):
            cfg = replace(PRESETS.build(preset), bf16=bf16, seed=seed, threads=threads,
                          progress=False, eval_every=0)  # fmt: skip
            if steps:
                cfg = replace(cfg, train_steps=steps)
            tr = Trainer(cfg, None)
            exact = tr.fit()["eval"]["exact"][-1]
            results["bf16" if bf16 == "on" else "fp32"].append(exact)
            row.append(f"{'bf16' if bf16 == 'on' else 'fp32'} {exact:.4f}")
            if bf16 == "on":
                fp32 = tr.evaluate(autocast=contextlib.nullcontext)["exact"][-1]
                results["bf16, scored in fp32"].append(fp32)
                row.append(f"(scored in fp32 {fp32:.4f})")
                if smc:
                    row.append(f"\n    SMC K=16, 32 problems: {smc_compare(tr, 32, 16)}")
        print(f"  seed {seed}: " + " ".join(row), flush=True)
    for name, v in results.items():
        sd = statistics.stdev(v) if len(v) > 1 else float("nan")
        print(f"  {name}: mean {statistics.mean(v):.4f} (sd {sd:.4f}, {len(v)} seeds)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed-preset", default="sudoku6-cpu")
    parser.add_argument("--steps", type=int, default=3, help="timed steps per round")
    parser.add_argument("--repeats", type=int, default=9, help="alternating rounds")
    parser.add_argument("--quality-preset", default="sudoku4-cpu")
    parser.add_argument("--quality-steps", type=int, default=0, help="0: the preset's own")
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1])
    parser.add_argument("--no-smc", action="store_true", help="skip the SMC comparison")
    args = parse_with_threads(parser)
    units = [k for k, v in cpu_bf16_features().items() if v] or ["none: emulated"]
    print(f"bf16 units: {', '.join(units)}; torch {torch.__version__}")
    speed(args.speed_preset, args.steps, args.repeats, args.threads)
    quality(args.quality_preset, args.seeds, args.quality_steps or None, args.threads,
            not args.no_smc)  # fmt: skip


if __name__ == "__main__":
    main()
