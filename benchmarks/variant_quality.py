"""Held-out quality of the RIM family under one budget, paired against TRM over seeds.

Variants (same preset, optimizer steps and held-out split; only the program and the
Reweighter change; ``benchmarks/_variant_runs.py`` lists them): group ``q13`` (the paper's Q1
and Q3) is trm, rima (gated EMA), rimformer-k1 / -k4 / -kall (the whole history of a
supervision step, k = T * n) and hrm; group ``q2`` (its appendix ablation) is trm, rima,
fixed-alpha EMAs 0.2 / 0.4 / 0.6 / 0.8, learnable (one scalar alpha per site), and the gate on
z only / y only.

Each (variant, seed) is one training run, one thread, EMA weights, evaluated 6 times (the
learning curve; the last is the result). Every finished run is its own JSON record under
``--results`` keyed by (preset, variant, seed, steps, --set): a stopped benchmark resumes from
the runs that finished, and ``--merge`` joins record folders made at different times or on
different machines into the same table. Runs go seed-major (every variant of seed 0, then of
seed 1, ...), so a partial table stays paired. ``--jobs 2`` runs two side by side.

The report (``_variant_report.py``): per variant mean ± s.e. of the task's metrics, the paired
difference to TRM per seed with its s.e. and a paired t-test p-value, the seeds a difference
of the measured size and spread would need, the training time per run as a ratio to TRM, and
learning curves (CSV, and a PNG per preset when matplotlib is installed).

    python benchmarks/variant_quality.py --preset sudoku6-cpu --steps 450 --seeds 0 1 2 3 4
    python benchmarks/variant_quality.py --preset sudoku6-cpu --steps 450 --group q2
    python benchmarks/variant_quality.py --preset maze-cpu --seeds 0 1 2 3 4 --jobs 2
    python benchmarks/variant_quality.py --merge benchmarks/results/variant-quality other/
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _pool import exit_with_parent  # noqa: E402
from _timing import parse_with_threads  # noqa: E402
from _variant_report import RecordError, report  # noqa: E402
from _variant_runs import (  # noqa: E402
    GROUPS,
    VARIANTS,
    base_config,
    load_records,
    record_path,
    resolve,
    run_one,
    store,
    table_dir,
)

from rimppl.training.config import ConfigError  # noqa: E402
from rimppl.training.presets import PRESETS  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "variant-quality"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="sudoku6-cpu", choices=PRESETS.names())
    p.add_argument("--group", default="q13", choices=list(GROUPS), help="a set of variants")
    p.add_argument("--variants", nargs="*", default=None, choices=list(VARIANTS),
                   help="instead of --group")  # fmt: skip
    p.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2, 3, 4])
    p.add_argument("--steps", type=int, default=0, help="optimizer steps (0: the preset's)")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="KEY=VALUE")
    p.add_argument("--jobs", type=int, default=1, help="runs side by side (one thread each)")
    p.add_argument("--results", type=Path, default=RESULTS, help="the run records' folder")
    p.add_argument("--runs", default=None, help="where run folders live while training "
                   "(default: the system's temporary folder; deleted after each run)")  # fmt: skip
    p.add_argument("--keep", type=Path, default=None,
                   help="keep run folders (checkpoints) as KEEP/<variant>-s<seed>")  # fmt: skip
    p.add_argument("--report", type=Path, default=None,
                   help="write the table (.md), curves (.csv) and plots (.png) here")  # fmt: skip
    p.add_argument("--merge", nargs="*", type=Path, default=None,
                   help="only report: the records in these files or folders")  # fmt: skip
    return p


def distinct(variants: list[str], base) -> list[str]:
    """The variants whose configs differ on this preset; a repeat is dropped, said (on
    maze-cpu, T * n = 4: rimformer-kall is rimformer-k4)."""
    seen: dict[str, str] = {}
    kept = []
    for v in variants:
        cfg = json.dumps(resolve(v, base, seed=0).to_dict(), sort_keys=True)
        if cfg in seen:
            print(f"{v} is {seen[cfg]} on this preset: run and reported once, as {seen[cfg]}")
        else:
            seen[cfg] = v
            kept.append(v)
    return kept


def pending(args, steps: int) -> list[dict]:
    """The keys of the runs still to do, seed-major; finished runs are skipped (said)."""
    base = base_config(args.preset, steps, args.set)
    variants = distinct(args.variants or GROUPS[args.group], base)
    keys, done = [], 0
    for seed in args.seeds:
        for variant in variants:
            key = dict(preset=args.preset, variant=variant, seed=seed, steps=steps,
                       set=sorted(args.set))  # fmt: skip
            if record_path(args.results, args.preset, steps, key["set"], variant, seed).exists():
                done += 1
            else:
                keys.append(key)
    print(f"{done} run(s) already recorded, {len(keys)} to do", flush=True)
    return keys


def _finish(args, record: dict) -> None:
    k = record["key"]
    store(record_path(args.results, k["preset"], k["steps"], k["set"], k["variant"], k["seed"]),
          record)  # fmt: skip
    shown = "  ".join(f"{m} {v:.4f}" for m, v in record["final"].items())
    print(f"{k['variant']:>15} seed {k['seed']}: {shown}  ({record['wall_s']:.0f} s)", flush=True)


def run_all(args, keys: list[dict]) -> None:
    if args.jobs <= 1:
        for key in keys:
            _finish(args, run_one(key, args.runs, args.keep))
        return
    spawn = get_context("spawn")  # workers end with this process, however it is stopped
    with ProcessPoolExecutor(args.jobs, spawn, exit_with_parent, (os.getpid(),)) as pool:
        futures = [pool.submit(run_one, key, args.runs, args.keep) for key in keys]  # seed-major
        try:
            for future in as_completed(futures):  # stored as each finishes: none is lost
                _finish(args, future.result())
        except BaseException:
            for future in futures:  # a failed run (or ^C) stops the runs not yet started
                future.cancel()
            raise


def main() -> None:
    parser = _parser()
    args = parse_with_threads(parser)
    if args.jobs < 1:
        parser.error(f"--jobs {args.jobs}: runs side by side must be at least 1")
    if not args.seeds or min(args.seeds) < 0:
        parser.error(f"--seeds {args.seeds}: give one or more seeds >= 0")
    try:
        if args.merge:
            print(report(load_records(args.merge), args.report))
            return
        steps = base_config(args.preset, args.steps, args.set).train_steps
        keys = pending(args, steps)
        for key in keys if args.keep else []:  # refused before any run starts
            if (args.keep / f"{key['variant']}-s{key['seed']}").exists():
                raise FileExistsError(f"--keep {args.keep}: {key['variant']}-s{key['seed']} "
                                      "exists there: keep runs in a new folder")  # fmt: skip
        run_all(args, keys)
        folder = table_dir(args.results, args.preset, steps, sorted(args.set))
        print(report(load_records([folder]), args.report or folder))
    except (RecordError, FileNotFoundError, FileExistsError, ConfigError) as err:
        parser.error(str(err))


if __name__ == "__main__":
    main()
