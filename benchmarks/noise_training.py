"""Plain vs noise-trained reasoners (issue 15): train sudoku6-cpu (or maze-cpu, ``--preset``)
with and without training noise (both with a value head) at several seeds, then score each
checkpoint the same way.

Phases (``--phase``; each keeps what it finished and skips it on a restart, so an interrupted
run resumes and slices run apart merge):

- ``train``: ``rimppl train --preset sudoku6-cpu --set seed=S train_steps=600 threads=1
  value=true [noise=0.3 noise_on=both]`` (Maze: ``--preset maze-cpu``, its 3000 steps) per
  (variant, seed), one at a time, into ``--runs/<variant>-s<seed>`` (a partial run is
  resumed from its checkpoint).
- ``eval``: per checkpoint, on the 24-blank test (``task.num_blanks=24``, ``--test-size``
  rows; Maze: ``--test-size`` of the preset's test mazes): the deterministic unroll, the
  AUROC per step of the value and of q_halt against the final answer's exactness, one noisy
  run, best-of-K and SMC (K = ``--particles``) by the verifier, q_halt and the value, every
  particle method at its own sigma chosen among ``--sigmas`` on a validation split
  (``--validation`` rows drawn apart from the test), written to
  ``--results/eval/<variant>-s<seed>.json``.
- ``speed``: training steps per second with and without noise, both trainers in one
  process, alternating blocks of steps (``--results/speed.json``).
- ``report``: the per-seed table and mean +- standard error over seeds
  (``--results/report.md``).

    nice -n 5 python benchmarks/noise_training.py --phase train
    nice -n 5 python benchmarks/noise_training.py --preset maze-cpu --phase train  # 3000 steps
    nice -n 5 python benchmarks/noise_training.py --phase eval
    python benchmarks/noise_training.py --phase speed
    python benchmarks/noise_training.py --phase report
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from _paired_stats import paired  # noqa: E402

from rimppl.evaluation.decoders import NEEDS_VERIFIER  # noqa: E402
from rimppl.files import atomic_write_text  # noqa: E402
from rimppl.training.config import apply_overrides  # noqa: E402
from rimppl.training.presets import PRESETS  # noqa: E402
from rimppl.training.trained import CHECKPOINT_NAME, read_checkpoint  # noqa: E402

HERE = Path(__file__).parent
VARIANTS = {
    "plain": ["value=true"],
    "noisy": ["value=true", "noise=0.3", "noise_on=both"],
}


PRESETS_HERE = {"sudoku6-cpu": 600, "maze-cpu": None}  # default steps (None: the preset's)


def run_config(variant: str, seed: int, steps: int, preset: str = "sudoku6-cpu"):
    # fp32 on every machine: bf16=auto would pick bf16 where the CPU has bf16 units, and
    # seeds trained on two machines would then differ in precision, not only in seed
    sets = [f"seed={seed}", f"train_steps={steps}", "threads=1", "progress=false", "bf16=off",
            *VARIANTS[variant]]  # fmt: skip
    return apply_overrides(PRESETS.build(preset), sets).validate()


def run_dir(args, variant: str, seed: int) -> Path:
    return Path(args.runs) / f"{variant}-s{seed}"


def checkpoint_step(path: Path) -> int:
    return read_checkpoint(path).step if path.is_file() else 0


def train_phase(args) -> None:
    from rimppl.training.trainer import train

    for seed in args.seeds:
        for variant in args.variants:
            out = run_dir(args, variant, seed)
            ckpt = out / CHECKPOINT_NAME
            done = checkpoint_step(ckpt)
            if done >= args.steps:
                print(f"{out.name}: trained ({done} steps), skipped", flush=True)
                continue
            config = run_config(variant, seed, args.steps, args.preset)
            t = time.perf_counter()
            summary = train(config, out, resume=ckpt if done else None)
            print(f"{out.name}: {summary['step']} steps in {time.perf_counter() - t:.0f} s, "
                  f"held-out exact {summary['eval']['exact'][-1]:.4f}", flush=True)  # fmt: skip


# ---- eval ---------------------------------------------------------------------------------


def particle_rows(model, task, split, sigma: float, args, sup: int) -> list[dict]:
    """Every particle method at noise ``sigma`` on ``split``: compare()'s rows with the
    verifier weight (with the unrolls and the independent runs), SMC weighed by q_halt and
    by the value, and one noisy run (K = 1)."""
    from rimppl.evaluation.compare import compare, score_particles
    from rimppl.evaluation.particles import ParticleConfig, run_particles

    base = ParticleConfig(particles=args.particles, noise=sigma, noise_on="both", seed=11)
    rows = []
    for weight, baselines in (("verifier", True), ("qhalt", False), ("value", False)):
        rows += compare(model, task, split, replace(base, weight=weight), sup_steps=sup,
                        batch_size=32, baselines=baselines)  # fmt: skip
    one = replace(base, particles=1, weight="none", resample="never", decoders="vote")
    res = run_particles(model, task, split, one, sup_steps=sup, batch_size=64)
    rows.append(
        dict(
            method="one noisy run",
            decoder="-",
            particles=1,
            weight="none",
            calls=res.calls_per_problem,
            **score_particles(task, split, res)["vote"],
        )
    )
    for row in rows:
        row.pop("settings", None)
        row["sigma"] = sigma
    return rows


def row_key(row: dict) -> str:
    return f"{row['method']} | {row['weight']} | {row['decoder']}"


def tuned(val_rows: dict, test_rows: dict, sigmas: list[float], metric: str) -> dict:
    """{row key: the test row at the sigma whose validation row scored best (ties: the
    first sigma), with ``val_<metric>`` added}."""
    out = {}
    for key in test_rows[sigmas[0]]:
        best = max(sigmas, key=lambda s: (val_rows[s][key][metric], -sigmas.index(s)))
        out[key] = {**test_rows[best][key], f"val_{metric}": val_rows[best][key][metric]}
    return out


def eval_one(args, variant: str, seed: int) -> dict:
    from rimppl.evaluation.alignment import alignment, exact_rows
    from rimppl.evaluation.unroll import predict
    from rimppl.evaluation.validation import validation_split
    from rimppl.training.trained import load_trained

    ckpt = run_dir(args, variant, seed) / CHECKPOINT_NAME
    sets = [f"task.test_size={args.test_size}"]
    if args.preset.startswith("sudoku"):
        sets.append(f"task.num_blanks={args.blanks}")
    trained = load_trained(ckpt, sets)
    task, model = trained.task, trained.reasoner("ema")
    sup = trained.config.test_time()[0]
    test = task.test_split()
    val = validation_split(task, args.validation) if args.validation else None
    preds, q, value = predict(model, test, sup_steps=sup, batch_size=256, with_value=True)
    correct = exact_rows(test, preds[-1], task.meta.ignore_label)
    unroll = [task.score(test, preds[s], q[s])["exact"] for s in range(sup)]
    sigmas = [float(x) for x in args.sigmas.split(",")]
    if val is None and len(sigmas) > 1:
        raise SystemExit("noise_training: --validation 0 runs one sigma: give --sigmas S")
    by_split = {}
    splits = (("validation", val), ("test", test)) if val is not None else (("test", test),)
    for name, split in splits:
        by_split[name] = {
            s: {row_key(r): r for r in particle_rows(model, task, split, s, args, sup)}
            for s in sigmas
        }
    return {
        "variant": variant, "seed": seed, "checkpoint": str(ckpt), "step": trained.step,
        "preset": args.preset,
        "config": {k: getattr(trained.config, k) for k in ("noise", "noise_on", "value")},
        "blanks": args.blanks if args.preset.startswith("sudoku") else None,
        "test_rows": len(test),
        "validation_rows": len(val) if val is not None else 0,
        "sup_steps": sup,
        "sigmas": sigmas, "particles": args.particles,
        "unroll_exact_per_step": unroll,
        "alignment": {**alignment({"value": value, "q_halt": q}, correct),
                      "final_exact_rows": int(correct.sum())},
        "tuned": tuned(by_split.get("validation", by_split["test"]), by_split["test"], sigmas,
                       "exact"),
        "all": {n: {str(s): list(rows.values()) for s, rows in d.items()}
                for n, d in by_split.items()},
    }  # fmt: skip


def eval_phase(args) -> None:
    folder = Path(args.results) / "eval"
    folder.mkdir(parents=True, exist_ok=True)
    for seed in args.seeds:
        for variant in args.variants:
            path = folder / f"{variant}-s{seed}.json"
            ckpt = run_dir(args, variant, seed) / CHECKPOINT_NAME
            if path.exists():
                print(f"{path.name}: evaluated, skipped", flush=True)
                continue
            if checkpoint_step(ckpt) < args.steps:
                print(f"{path.name}: not trained to {args.steps} steps yet, skipped", flush=True)
                continue
            t = time.perf_counter()
            result = eval_one(args, variant, seed)
            result["eval_s"] = time.perf_counter() - t
            atomic_write_text(path, json.dumps(result, indent=1) + "\n")  # a kill: no torn file
            print(f"{path.name}: unroll {result['unroll_exact_per_step'][-1]:.4f} "
                  f"({result['eval_s']:.0f} s)", flush=True)  # fmt: skip


# ---- speed --------------------------------------------------------------------------------


def speed_phase(args) -> None:
    """Steps/s of a plain and a noisy trainer in one process, in alternating blocks (so
    both see the same machine load), after a few warm-up steps each."""
    from rimppl.training.trainer import Trainer

    path = Path(args.results) / "speed.json"
    if path.exists():
        print(f"{path}: measured, skipped")
        return
    blocks, steps = args.speed_blocks, args.speed_steps
    trainers = {v: Trainer(run_config(v, args.seeds[0], args.steps, args.preset))
                for v in VARIANTS}  # fmt: skip
    for t in trainers.values():
        for _ in range(5):
            t.train_step()
    spent = dict.fromkeys(trainers, 0.0)
    for _ in range(blocks):
        for v, t in trainers.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                t.train_step()
            spent[v] += time.perf_counter() - t0
    rate = {v: blocks * steps / spent[v] for v in trainers}
    result = {"steps_per_s": rate, "noisy_over_plain": rate["noisy"] / rate["plain"],
              "blocks": blocks, "steps_per_block": steps, "threads": 1,
              "configs": {v: VARIANTS[v] for v in VARIANTS}}  # fmt: skip
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result))


# ---- report -------------------------------------------------------------------------------


def mean_se(xs: list[float]) -> tuple[float, float]:
    n = len(xs)
    m = sum(xs) / n
    if n < 2:
        return m, math.nan
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1) / n)


def _fmt(xs: list[float]) -> str:
    m, se = mean_se([100 * x for x in xs])
    return f"{m:.1f} ± {se:.1f}" if not math.isnan(se) else f"{m:.1f}"


def at_sigma(run: dict, sigma: float) -> dict:
    """The run's test rows at one sigma, as its "tuned" rows (every method at that sigma)."""
    rows = run["all"]["test"][str(float(sigma))]
    return {**run, "tuned": {row_key(r): r for r in rows}, "sigmas": [sigma],
            "validation_rows": 0}  # fmt: skip


def report_phase(args) -> None:
    folder = Path(args.results) / "eval"
    runs = [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]
    if args.fixed_sigma is not None:
        runs = [at_sigma(r, args.fixed_sigma) for r in runs]
    by = {(r["variant"], r["seed"]): r for r in runs}
    variants = [v for v in VARIANTS if any(k[0] == v for k in by)]
    seeds = sorted({k[1] for k in by})
    if runs[0]["validation_rows"]:
        how = (f"validation {runs[0]['validation_rows']} rows apart from it; sigma of every "
               f"particle method chosen on validation among {runs[0]['sigmas']}")  # fmt: skip
    else:
        how = f"every particle method at sigma {runs[0]['sigmas'][0]} (not tuned)"
    preset = runs[0].get("preset", "sudoku6-cpu")  # records before --preset: Sudoku
    test = (f"{runs[0]['blanks']} blanks, {runs[0]['test_rows']} puzzles"
            if preset.startswith("sudoku") else f"{runs[0]['test_rows']} mazes")  # fmt: skip
    lines = [f"# Plain vs noise-trained {preset} (issue 15)", "",
             f"Test: {test}; {how}; "
             f"K = {runs[0]['particles']}; noise on both y and z. Exact %, mean ± s.e. over "
             f"seeds {seeds} (one seed: no s.e.); per seed in eval/*.json.", ""]  # fmt: skip
    keys = list(runs[0]["tuned"])
    # a row's key is "method | weight | decoder": three columns
    both = len(variants) == 2  # plain and noisy: their paired difference, seed by seed
    head = ("| method | weight | decoder | verifier? | calls | " + " | ".join(variants)
            + (" | Δ noisy − plain (paired, p)" if both else "")
            + " | σ chosen (per seed) |")  # fmt: skip
    lines += [head, "|" + "---|" * (len(variants) + 6 + both)]
    lines.append("| unroll (deterministic) | - | - | no | - | "
                 + " | ".join(_fmt(_unroll(by, v, seeds)) for v in variants)
                 + (f" | {_delta(by, seeds, lambda r: r['unroll_exact_per_step'][-1])}"
                    if both else "")
                 + " | - |")  # fmt: skip
    for key in keys:
        cells, chosen = [], []
        for v in variants:
            rows = [by[(v, s)]["tuned"][key] for s in seeds if (v, s) in by]
            cells.append(_fmt([r["exact"] for r in rows]))
            chosen.append(f"{v}: " + ",".join(f"{r['sigma']:g}" for r in rows))
        if both:
            cells.append(_delta(by, seeds, lambda r, key=key: r["tuned"][key]["exact"]))
        row = runs[0]["tuned"][key]
        verifier = row["weight"] in ("verifier", "both") or row["decoder"] in NEEDS_VERIFIER
        # the independent runs come from the verifier-weighted compare(): they rank
        # best_weight_any_step by the verifier too
        verifier |= row["method"] == "independent" and row["decoder"] == "best_weight_any_step"
        lines.append(f"| {key} | {'yes' if verifier else 'no'} | {row['calls']} | "
                     + " | ".join(cells) + f" | {'; '.join(chosen)} |")  # fmt: skip
    lines += ["", "AUROC per supervision step against the final answer's exactness "
              "(deterministic unroll on the test):", "",
              "| variant | signal | " + " | ".join(f"step {i + 1}" for i in
                                                   range(runs[0]["sup_steps"])) + " |",
              "|" + "---|" * (runs[0]["sup_steps"] + 2)]  # fmt: skip
    for v in variants:
        for sig in ("value_auroc", "q_halt_auroc"):
            per = [[by[(v, s)]["alignment"][sig][i] for s in seeds if (v, s) in by]
                   for i in range(runs[0]["sup_steps"])]  # fmt: skip
            cells = [_auroc_cell(x) for x in per]
            lines.append(f"| {v} | {sig[:-6]} | " + " | ".join(cells) + " |")
    lines += targets(by, variants, seeds, maze=not preset.startswith("sudoku"))
    speed = Path(args.results) / "speed.json"
    if speed.exists():
        sp = json.loads(speed.read_text())
        lines += ["", f"Training speed (one process, alternating blocks, 1 thread): plain "
                  f"{sp['steps_per_s']['plain']:.2f} steps/s, noisy "
                  f"{sp['steps_per_s']['noisy']:.2f} steps/s, ratio noisy/plain "
                  f"{sp['noisy_over_plain']:.3f}."]  # fmt: skip
    name = "report.md" if args.fixed_sigma is None else f"report-sigma{args.fixed_sigma:g}.md"
    out = Path(args.results) / name
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _unroll(by: dict, variant: str, seeds: list[int]) -> list[float]:
    return [by[(variant, s)]["unroll_exact_per_step"][-1] for s in seeds if (variant, s) in by]


def _delta(by: dict, seeds: list[int], value, a: str = "noisy", b: str = "plain") -> str:
    """value(a's run) - value(b's run) in points, paired over the seeds both have."""
    have = [s for s in seeds if (a, s) in by and (b, s) in by]
    if not have:
        return "-"
    d = paired([100 * value(by[(a, s)]) for s in have], [100 * value(by[(b, s)]) for s in have])
    return _paired_text(d)


def _paired_text(d) -> str:
    if d.n < 2:
        return f"{d.mean:+.1f} (n=1: no s.e.)"
    return f"{d.mean:+.1f} ± {d.se:.1f} (n={d.n}, p {d.p:.3f})"


def chosen_on_validation(run: dict, method: str, weight: str, allowed) -> dict:
    """The test row of (method, weight) at the sigma and decoder whose validation exact was
    best among the decoders ``allowed`` takes (ties: the first listed), so a decoder is
    chosen as honestly as sigma is (never on the test rows)."""
    val = run["all"].get("validation") or run["all"]["test"]  # none: the test (targets says)
    best = None
    for sigma in run["sigmas"]:
        test_rows = {row_key(r): r for r in run["all"]["test"][str(float(sigma))]}
        for r in val[str(float(sigma))]:
            if r["method"] == method and r["weight"] == weight and allowed(r["decoder"]):
                if best is None or r["exact"] > best[0]:
                    best = (r["exact"], test_rows[row_key(r)])
    if best is None:
        raise KeyError(f"no {method} row weighed by {weight}")
    return best[1]


def targets(by: dict, variants: list[str], seeds: list[int], maze: bool = False) -> list[str]:
    """Issue 15's targets, each as the paired difference over seeds (points). The value's
    SMC is held to verifier SMC (within 3 points) on Sudoku, to the unroll given K times the
    steps (above it) on Maze."""
    if "noisy" not in variants:
        return []
    noisy = [s for s in seeds if ("noisy", s) in by]
    tuned_on = (
        "validation"
        if all(by[k]["validation_rows"] for k in by)
        else "THE TEST ROWS (a run without a validation split: not an honest choice)"
    )
    out = ["", "Issue 15's targets on this task (paired over seeds; points; a method's decoder "
           f"and sigma chosen on {tuned_on}):", ""]  # fmt: skip

    def line(text: str, a: list[float], b: list[float], goal: float, above=False) -> str:
        d = paired(a, b)
        verdict = "met" if (d.mean > goal if above else d.mean >= goal) else "missed"
        sign = ">" if above else ">="
        return f"- {text}: {_paired_text(d)}; goal {sign} {goal:+g} (the mean): {verdict}"

    one = [100 * by[("noisy", s)]["tuned"]["one noisy run | none | -"]["exact"] for s in noisy]
    unroll = [100 * x for x in _unroll(by, "noisy", noisy)]
    out.append(line("noise-trained, one noisy run minus its deterministic unroll", one,
                    unroll, 0.0))  # fmt: skip
    if "plain" in variants:
        have = [s for s in noisy if ("plain", s) in by]
        out.append(line("noise-trained unroll minus plain unroll",
                        [100 * x for x in _unroll(by, "noisy", have)],
                        [100 * x for x in _unroll(by, "plain", have)], -1.0))  # fmt: skip
    free = lambda d: d not in NEEDS_VERIFIER  # noqa: E731 (a decoder with no verifier)
    for v in variants:
        runs = [by[(v, s)] for s in seeds if (v, s) in by]
        val = [100 * chosen_on_validation(r, "smc", "value", free)["exact"] for r in runs]
        if maze:  # above the unroll with K times the steps (the most calls of the unrolls)
            longest = [max((r for r in run["tuned"].values() if r["method"] == "unroll"),
                           key=lambda r: r["calls"]) for run in runs]  # fmt: skip
            out.append(line(f"{v}: SMC by the value alone (no verifier anywhere) minus the "
                            f"unroll of {longest[0]['decoder']}", val,
                            [100 * r["exact"] for r in longest], 0.0, above=True))  # fmt: skip
            continue
        ver = [100 * chosen_on_validation(r, "smc", "verifier", lambda d: True)["exact"]
               for r in runs]  # fmt: skip
        out.append(line(f"{v}: SMC by the value alone (no verifier anywhere) minus SMC by the "
                        "verifier", val, ver, -3.0))  # fmt: skip
    for v in variants:
        runs = [by[(v, s)] for s in seeds if (v, s) in by]
        steps = len(runs[0]["alignment"]["value_auroc"])
        gaps = []
        for i in range(steps):  # a step where every row is right (or wrong) has no AUROC
            pairs = [(r["alignment"]["value_auroc"][i], r["alignment"]["q_halt_auroc"][i])
                     for r in runs]  # fmt: skip
            pairs = [(a, b) for a, b in pairs if _number(a) and _number(b)]
            if pairs:
                gaps.append(paired([a for a, _ in pairs], [b for _, b in pairs]))
        if not gaps:
            out.append(f"- {v}: no step has an AUROC for both signals")
            continue
        worst = min(gaps, key=lambda d: d.mean)
        verdict = "met" if worst.mean > 0 else "missed"
        out.append(f"- {v}: value AUROC minus q_halt's at the step where it is smallest "
                   f"({len(gaps)} steps): {worst.mean:+.4f} ± {worst.se:.4f}; goal > 0 at every "
                   f"step: {verdict}")  # fmt: skip
    return out


def _number(x) -> bool:
    return x is not None and not math.isnan(x)


def _auroc_cell(xs: list[float]) -> str:
    xs = [x for x in xs if _number(x)]
    if not xs:
        return "n/a"
    m, se = mean_se(xs)
    return f"{m:.3f} ± {se:.3f}" if not math.isnan(se) else f"{m:.3f}"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--phase", choices=["train", "eval", "speed", "report"], required=True)
    p.add_argument("--seeds", type=int, nargs="+", default=[7, 8, 9])
    p.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    p.add_argument("--preset", choices=list(PRESETS_HERE), default="sudoku6-cpu")
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help="optimizer steps (default: 600 on sudoku6-cpu, the preset's on Maze)",
    )
    p.add_argument("--runs", default=None, help="checkpoints (default: <results>/runs)")
    p.add_argument(
        "--results",
        default=None,
        help="default: benchmarks/results/"
        "noise_training (sudoku6-cpu), .../noise_training/maze-cpu (Maze)",
    )
    p.add_argument("--test-size", type=int, default=256)
    p.add_argument("--blanks", type=int, default=24, help="blanks of the test puzzles")
    p.add_argument("--validation", type=int, default=128, help="0: no tuning (one sigma)")
    p.add_argument("--particles", type=int, default=16)
    p.add_argument("--sigmas", default="0.3,0.6")
    p.add_argument("--speed-blocks", type=int, default=4, help="speed: alternating blocks")
    p.add_argument("--speed-steps", type=int, default=20, help="speed: steps per block")
    p.add_argument("--fixed-sigma", type=float, default=None,
                   help="report: every run's test rows at this sigma (no tuning)")  # fmt: skip
    args = p.parse_args(argv)
    if args.steps is None:
        args.steps = PRESETS_HERE[args.preset] or PRESETS.build(args.preset).train_steps
    if args.results is None:
        args.results = str(HERE / "results" / "noise_training"
                           / ("" if args.preset == "sudoku6-cpu" else args.preset))  # fmt: skip
    args.runs = args.runs or str(Path(args.results) / "runs")
    torch.set_num_threads(1)
    phases = {"train": train_phase, "eval": eval_phase, "speed": speed_phase,
              "report": report_phase}  # fmt: skip
    phases[args.phase](args)


if __name__ == "__main__":
    main()
