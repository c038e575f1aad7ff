"""Training steps/s eager vs torch.compile, per preset and program, side by side in one process.

For each preset and program: two Trainers on the same config, ``compile=off`` and ``on``; the
compiled one's first step (which compiles) is timed as the compile time; both then run
``--warmup`` steps, and ``--repeats`` rounds of ``--steps`` steps (one each by default, so a
change in the machine's load hits both alike), alternating which runs first.
Prints median steps/s and their ratio (wall clock), the ratio of CPU-time medians (what the
other processes on shared cores took left out), the compile time and the number of steps after which
compiling has paid for itself (compile time / seconds saved per step), and whether anything
recompiled after the warm-up (it must not).

    python benchmarks/compile_speed.py                                  # CPU presets, trm
    python benchmarks/compile_speed.py --presets sudoku4-cpu --programs trm hrm rima rimformer
    python benchmarks/compile_speed.py --smc --presets sudoku4-cpu      # SMC per network call
    python benchmarks/compile_speed.py --smc --whole    # ... f's calls whole, not in row chunks
    python benchmarks/compile_speed.py --presets sudoku4-cpu --mode max-autotune-no-cudagraphs
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import torch  # noqa: E402
from _timing import median_wall_and_cpu, parse_with_threads  # noqa: E402

from rimppl.evaluation.particles import ParticleConfig, run_particles  # noqa: E402
from rimppl.training import trainer as trainer_module  # noqa: E402
from rimppl.training.compiling import compile_reasoner  # noqa: E402
from rimppl.training.presets import PRESETS  # noqa: E402
from rimppl.training.trained import build_reasoner  # noqa: E402
from rimppl.training.trainer import Trainer  # noqa: E402

CPU_PRESETS = [n for n in ("sudoku4-cpu", "sudoku6-cpu", "maze-cpu", "arc-cpu") if n in PRESETS]


def train_row(name: str, program: str, args) -> dict:
    cfg = replace(PRESETS.build(name), program=program, threads=args.threads, progress=False,
                  bf16="off", eval_every=0, checkpoint_every=0)  # fmt: skip
    trainers = {c: Trainer(replace(cfg, compile=c), None) for c in ("off", "on")}
    t0 = time.perf_counter()
    trainers["on"].train_step()
    first = time.perf_counter() - t0
    trainers["off"].train_step()
    for tr in trainers.values():
        for _ in range(args.warmup):
            tr.train_step()
    warm_graphs = trainers["on"].compiled_graphs()
    steps = {c: (lambda tr=tr: [tr.train_step() for _ in range(args.steps)])
             for c, tr in trainers.items()}  # fmt: skip
    # CPU time beside wall: on shared cores the wall ratio moves with the neighbours' load
    wall, cpu = median_wall_and_cpu(steps, repeats=args.repeats, warmup=0)
    eager, comp = wall["off"] / args.steps, wall["on"] / args.steps
    compile_s = first - comp
    saved = eager - comp
    return dict(preset=name, program=program, eager=1 / eager, compiled=1 / comp,
                ratio=eager / comp, cpu_ratio=cpu["off"] / cpu["on"], compile_s=compile_s,
                pays_after=compile_s / saved if saved > 0 else float("inf"),
                graphs=warm_graphs,
                recompiles=trainers["on"].compiled_graphs() - warm_graphs)  # fmt: skip


def smc_row(name: str, args) -> None:
    """SMC over the preset's (untrained) reasoner: seconds per network call, eager vs compiled.

    Speed does not depend on the weights, so a fresh reasoner times the same as a trained one.
    """
    cfg = PRESETS.build(name)
    task = cfg.build_task()
    split = task.test_split()
    b = min(len(split), args.smc_rows)
    sub = type(split)(split.name, split.inputs[:b], split.labels[:b], split.puzzle_ids[:b])
    pcfg = ParticleConfig(particles=args.particles, weight="qhalt", noise=0.3)
    S = cfg.eval_sup_steps or cfg.max_sup_steps
    calls = args.particles * S * cfg.cycles * (cfg.latent_steps + 1) * b
    models = {}
    for c in ("eager", "compiled"):
        torch.manual_seed(0)
        models[c] = build_reasoner(cfg, task.meta).eval()
        if args.whole:  # every no-grad call of f at once, as before the row chunks
            for m in models[c].modules():
                if hasattr(m, "chunk_rows"):
                    m.chunk_rows = b * args.particles
    trainer_module.compile_reasoner(models["compiled"])
    runs = {c: (lambda m=m: run_particles(m, task, sub, pcfg, sup_steps=S, batch_size=b))
            for c, m in models.items()}  # fmt: skip
    t0 = time.perf_counter()
    runs["compiled"]()
    first = time.perf_counter() - t0
    # CPU time beside wall: on shared cores the wall ratio moves with the neighbours' load
    t, cpu = median_wall_and_cpu(runs, repeats=args.repeats, warmup=1)
    print(f"SMC {name}: {b} rows x K={args.particles} x {S} sup steps = {calls} network calls")
    for c, sec in t.items():
        print(f"  {c:>8}: {sec:.3f} s wall, {1e6 * sec / calls:.1f} us per network call; "
              f"{cpu[c]:.3f} s CPU")  # fmt: skip
    wall = t["eager"] / t["compiled"]
    print(f"  ratio eager / compiled: {cpu['eager'] / cpu['compiled']:.2f}x CPU time "
          f"({wall:.2f}x wall); compile {first - t['compiled']:.1f} s; load average "
          f"{os.getloadavg()[0]:.1f}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="*", default=CPU_PRESETS)
    parser.add_argument("--programs", nargs="*", default=["trm"])
    parser.add_argument("--steps", type=int, default=1, help="timed steps per round")
    parser.add_argument("--repeats", type=int, default=15, help="rounds (medians over them)")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument(
        "--mode", default=None, help="inductor mode, e.g. max-autotune-no-cudagraphs"
    )
    parser.add_argument(
        "--dynamic",
        default="false",
        choices=["false", "none"],
        help="torch.compile dynamic= (rimppl uses False)",
    )
    parser.add_argument("--smc", action="store_true", help="time SMC instead of training")
    parser.add_argument("--particles", type=int, default=8)
    parser.add_argument("--smc-rows", type=int, default=16)
    parser.add_argument("--whole", action="store_true",
                        help="SMC: run f's no-grad calls whole, not in row chunks "
                             "(rimppl.models.trm.CHUNK_ELEMENTS)")  # fmt: skip
    args = parse_with_threads(parser)
    options = dict(mode=args.mode, dynamic=False if args.dynamic == "false" else None)
    trainer_module.compile_reasoner = functools.partial(compile_reasoner, **options)
    print(f"compile options: {options}; {torch.get_num_threads()} thread(s)")
    if args.smc:
        for name in args.presets:
            smc_row(name, args)
        return
    print(f"{'preset':>12} {'program':>9} {'eager/s':>8} {'comp/s':>8} {'ratio':>6} "
          f"{'cpu_ratio':>9} {'compile_s':>9} {'pays_after':>10} {'graphs':>6} "
          f"{'recompiles':>10}")  # fmt: skip
    for name in args.presets:
        for program in args.programs:
            r = train_row(name, program, args)
            print(f"{r['preset']:>12} {r['program']:>9} {r['eager']:8.2f} {r['compiled']:8.2f} "
                  f"{r['ratio']:5.2f}x {r['cpu_ratio']:8.2f}x {r['compile_s']:9.1f} "
                  f"{r['pays_after']:10.0f} {r['graphs']:6d} {r['recompiles']:10d}",
                  flush=True)  # fmt: skip
    print(
        f"load average {os.getloadavg()[0]:.1f}; steps/s and ratio from wall-clock medians, "
        "cpu_ratio from CPU-time medians (process_time) of the same rounds"
    )


if __name__ == "__main__":
    main()
