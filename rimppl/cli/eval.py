"""``rimppl eval``: score a checkpoint on its task's held-out split, per supervision step.

rimppl eval --checkpoint runs/s4/checkpoint.safetensors                 # EMA weights
rimppl eval --checkpoint runs/s4/checkpoint.safetensors --weights both --steps 8
rimppl eval --checkpoint C --set task.test_size=2000 --device cuda
rimppl eval --checkpoint C --interpreter smc --particles 16 --weight verifier --noise 0.3
rimppl eval --checkpoint C --interpreter smc --particles 16 --weight qhalt --baselines

The task is rebuilt from the checkpoint's config alone; ``--set task.<key>=value`` changes
evaluation-side options (a test file, its size), never the network's shape. The results
(and task reports such as ARC's submission.json) go to ``--out`` (default: a folder named
after the step beside the checkpoint), which is never overwritten without ``--overwrite``.
"""

from __future__ import annotations

import json
from pathlib import Path


def _int_at_least(low: int):
    """An argparse type: an integer >= low, refused by name otherwise."""

    def parse(text: str) -> int:
        import argparse

        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    return parse


_positive = _int_at_least(1)
_non_negative_int = _int_at_least(0)


def add_parser(sub):
    p = sub.add_parser(
        "eval",
        help="evaluate a checkpoint on its task's held-out split",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--checkpoint", required=True, help="a checkpoint.safetensors from training")
    p.add_argument(
        "--steps", type=_positive, default=None, help="supervision steps (default: the run's N_sup)"
    )
    p.add_argument("--cycles", type=_positive, default=None, help="recursions per step (T)")
    p.add_argument("--latent-steps", type=_positive, default=None, help="latent updates (n)")
    p.add_argument(
        "--weights",
        choices=["ema", "raw", "both"],
        default="ema",
        help="the EMA copy (default), the raw trained weights, or both side by side",
    )
    p.add_argument("--raw", action="store_true", help="same as --weights raw")
    p.add_argument(
        "--test-size",
        type=_positive,
        default=None,
        help="held-out rows (the task's test_size option)",
    )
    p.add_argument("--batch-size", type=_positive, default=None, help="rows per forward pass")
    p.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="task.KEY=VALUE",
        help="evaluation-side task options, e.g. task.test_path=test.csv",
    )
    p.add_argument("--device", default=None, help="cpu, cuda, ... (default: cuda if any)")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument(
        "--compile",
        choices=["auto", "on", "off"],
        default=None,
        help="torch.compile the networks (default: the run's compile setting)",
    )
    p.add_argument("--out", default=None, help="results folder (default: beside the checkpoint)")
    p.add_argument("--overwrite", action="store_true", help="replace results in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--plot", action="store_true", help="also write accuracy_per_step.png")
    g = p.add_argument_group("particles (--interpreter smc)")
    g.add_argument("--interpreter", choices=["unroll", "smc"], default="unroll",
                   help="unroll: the deterministic reasoner; smc: particles with noisy "
                        "proposals, weighed after each supervision step")  # fmt: skip
    g.add_argument("--particles", type=_positive, default=16, help="K per problem")
    g.add_argument("--weight", choices=["verifier", "qhalt", "both", "none"], default="verifier",
                   help="what weighs a particle's answer (qhalt: learned only)")  # fmt: skip
    g.add_argument("--noise", type=_non_negative, default=0.3,
                   help="sigma of the Gaussian around every output of f")  # fmt: skip
    g.add_argument("--init-noise", type=_non_negative, default=None,
                   help="sigma around z0 (default: --noise)")  # fmt: skip
    g.add_argument("--noise-decay", type=float, default=1.0, help="sigma factor per step")
    g.add_argument("--form", choices=["increment", "potential"], default="increment")
    g.add_argument("--lam", type=_non_negative, default=1.0, help="verifier inverse temperature")
    g.add_argument("--resample", choices=["adaptive", "always", "never"], default="adaptive")
    g.add_argument("--every", choices=["step", "recursion"], default="step",
                   help="weigh and resample per supervision step or per recursion")  # fmt: skip
    g.add_argument("--ess-threshold", type=float, default=0.5)
    g.add_argument("--seed", type=_non_negative_int, default=0,
                   help="seed of the noise and resampling draws")  # fmt: skip
    g.add_argument("--resampler", default="systematic")
    g.add_argument("--baselines", action="store_true",
                   help="also the unroll with K x the steps and K independent noisy runs "
                        "(best-of-K, vote, top-1, halt-first) at equal network calls")  # fmt: skip
    g.add_argument("--problems-per-batch", type=_positive, default=16,
                   help="problems run at once (x K particle rows)")  # fmt: skip
    return p


def _non_negative(text: str) -> float:
    import argparse
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def load_for_eval(args):
    """(config, task, split, state) for the checkpoint and flags; mistakes are one line."""
    from dataclasses import replace

    from rimppl.cli.app import UsageError
    from rimppl.cli.checkpoints import read_training_checkpoint
    from rimppl.training.config import apply_overrides

    config, state = read_training_checkpoint(args.checkpoint)
    sets = list(args.set or [])
    bad = [s for s in sets if not s.strip().startswith("task.")]
    if bad:
        raise UsageError(
            f"--set {bad[0]}: rimppl eval takes only task.<key>=value (the model is the "
            "checkpoint's); use --steps/--cycles/--latent-steps for test-time compute"
        )
    trained = config.build_task()
    if args.test_size:
        if "test_size" not in trained.options_dict():
            raise UsageError(
                f"--test-size: task {trained.name!r} fixes its held-out rows by its own options "
                f"({', '.join(sorted(trained.options_dict()))}), not by a count: drop "
                "--test-size, or pass --set task.KEY=VALUE"
            )
        sets.append(f"task.test_size={args.test_size}")
    trained_meta = trained.meta
    config = apply_overrides(config, sets)
    if args.device is not None:
        config = replace(config, device=args.device)
    task = config.build_task()
    if task.meta != trained_meta:
        raise UsageError(
            f"those task options change the network's shape ({trained_meta} -> {task.meta}): "
            "evaluation can only change the held-out rows"
        )
    return config, task, task.test_split(), state


def run(args) -> None:
    import torch

    from rimppl.cli.app import UsageError
    from rimppl.cli.devices import check_device
    from rimppl.files import check_writable
    from rimppl.training.compiling import compile_for_eval
    from rimppl.training.config import resolve_device
    from rimppl.training.evaluate import predict, score_steps
    from rimppl.training.trainer import build_reasoner

    if args.raw:
        args.weights = "raw"
    check_device(args.device)
    config, task, split, state = load_for_eval(args)
    particles = particle_config(args, task) if args.interpreter == "smc" else None
    step = int(state["step"])
    name = f"eval-step{step}"
    if particles is not None:  # its own folder: an unroll eval of the same step stays
        name += f"-smc-K{particles.particles}-{particles.weight}"
    out = Path(args.out) if args.out else Path(args.checkpoint).resolve().parent / name
    results_path = out / "results.json"
    if results_path.exists() and not args.overwrite:
        raise UsageError(f"{results_path} exists: pass --overwrite or another --out")
    check_writable(out, "results folder")
    threads = args.threads if args.threads is not None else config.threads
    if threads:
        torch.set_num_threads(threads)
    device = resolve_device(config)
    has_ema = bool(state.get("ema"))
    kinds = ["ema", "raw"] if args.weights == "both" else [args.weights]
    if "ema" in kinds and not has_ema:
        if args.weights == "ema":
            print("note: this run kept no EMA copy (ema_rate=0): evaluating the raw weights")
        kinds = ["raw"]
    sup_steps = args.steps or config.eval_sup_steps or config.max_sup_steps
    print(
        f"rimppl eval: {config.program} on {config.task} {task.options_dict()}\n"
        f"  checkpoint {args.checkpoint} (step {step}); weights: "
        + " and ".join(_describe(k, config) for k in kinds)
        + f"\n  {len(split)} held-out rows, {sup_steps} supervision steps x "
        f"{args.cycles or config.cycles} recursions x {args.latent_steps or config.steps} "
        f"latent updates; device {device}"
    )
    if args.interpreter == "smc":
        return _run_particles(args, config, task, split, state, kinds, sup_steps, device, out,
                              particles)  # fmt: skip
    results = {}
    batch = args.batch_size or config.eval_batch_size
    passes = -(-len(split) // batch) * sup_steps
    for kind in kinds:
        model = build_reasoner(config, task.meta).to(device)
        decision = compile_for_eval(model, args.compile or config.compile, passes=passes,
                                    device=device)  # fmt: skip
        print(f"  {kind}: compile {decision}")
        try:
            model.load_state_dict(state["ema"] if kind == "ema" else state["model"])
        except (KeyError, RuntimeError, TypeError) as err:
            raise UsageError(
                f"{args.checkpoint}: the {kind} weights do not fit the checkpoint's config "
                f"({' '.join(str(err).split())[:160]}); the file is damaged or not from this "
                "rimppl"
            ) from None
        preds, q_halt = predict(
            model,
            split,
            sup_steps=sup_steps,
            batch_size=args.batch_size or config.eval_batch_size,
            cycles=args.cycles,
            steps=args.latent_steps,
            progress=not args.no_progress,
        )
        results[kind] = score_steps(task, split, preds, q_halt)
        report_dir = out if len(kinds) == 1 else out / kind
        reports = task.report(split, preds[-1], q_halt[-1], report_dir)
        results[kind]["reports"] = [str(p) for p in reports]
    _print_table(results)
    payload = {
        "checkpoint": str(args.checkpoint),
        "step": step,
        "task": config.task,
        "task_options": task.options_dict(),
        "program": config.program,
        "sup_steps": sup_steps,
        "cycles": args.cycles or config.cycles,
        "latent_steps": args.latent_steps or config.steps,
        "results": results,
    }
    from rimppl.files import atomic_write

    atomic_write(results_path, (json.dumps(payload, indent=2) + "\n").encode())
    print(f"wrote {results_path}")
    for kind in kinds:
        for report in results[kind]["reports"]:
            print(f"wrote {report}")
    if args.plot:
        from rimppl.cli.plot import plot_accuracy

        print(
            plot_accuracy(
                results,
                out / "accuracy_per_step.png",
                title=f"{config.program} on {config.task}, step {step}",
            )
        )


def _describe(kind: str, config) -> str:
    if kind == "raw":
        return "raw (the trained weights)"
    warm = ", warmed up" if config.ema_warmup else ""
    return f"EMA (rate {config.ema_rate}{warm})"


def _print_table(results: dict) -> None:
    kinds = list(results)
    metrics = results[kinds[0]]["metrics"]
    cols = [f"{k}:{m}" if len(kinds) > 1 else m for k in kinds for m in metrics]
    print("sup_step  " + "  ".join(f"{c:>12}" for c in cols))
    for s in range(len(results[kinds[0]][metrics[0]])):
        values = [results[k][m][s] for k in kinds for m in metrics]
        print(f"{s + 1:8d}  " + "  ".join(f"{v:12.4f}" for v in values))


def particle_config(args, task):
    """The particle settings of the flags, checked against the task (before any work)."""
    from rimppl.training.particles import ParticleConfig

    return ParticleConfig(
        particles=args.particles, weight=args.weight, form=args.form, lam=args.lam,
        noise=args.noise, noise_decay=args.noise_decay, init_noise=args.init_noise,
        resample=args.resample, ess_threshold=args.ess_threshold, resampler=args.resampler,
        every=args.every, seed=args.seed,
    ).validate(task)  # fmt: skip


def _run_particles(args, config, task, split, state, kinds, sup_steps, device, out, cfg) -> None:
    from rimppl.files import atomic_write
    from rimppl.training.compiling import compile_for_eval
    from rimppl.training.particles import compare, run_particles, score_particles
    from rimppl.training.trainer import build_reasoner

    print(f"  particles: K={cfg.particles}, weight {cfg.weight} ({cfg.form}), noise "
          f"{cfg.noise} (z0 {cfg.sigma0}), resample {cfg.resample} at ESS < "
          f"{cfg.ess_threshold} K")  # fmt: skip
    payload = {"checkpoint": str(args.checkpoint), "step": int(state["step"]),
               "task": config.task, "particles": cfg.__dict__,
               "sup_steps": sup_steps, "results": {}}  # fmt: skip
    passes = -(-len(split) // args.problems_per_batch) * sup_steps
    for kind in kinds:
        model = build_reasoner(config, task.meta).to(device)
        model.load_state_dict(state["ema"] if kind == "ema" else state["model"])
        decision = compile_for_eval(model, args.compile or config.compile, passes=passes,
                                    device=device)  # fmt: skip
        print(f"  {kind}: compile {decision}")
        common = dict(sup_steps=sup_steps, cycles=args.cycles, steps=args.latent_steps,
                      batch_size=args.problems_per_batch)  # fmt: skip
        progress = not args.no_progress
        if args.baselines:
            eval_batch = args.batch_size or config.eval_batch_size
            rows = compare(
                model, task, split, cfg, eval_batch_size=eval_batch, progress=progress, **common
            )
        else:
            res = run_particles(model, task, split, cfg, progress=progress, **common)
            rows = [dict(method="smc", decoder=d, particles=cfg.particles, weight=cfg.weight,
                         calls=res.calls_per_problem, **m)
                    for d, m in score_particles(task, split, res).items()]  # fmt: skip
        payload["results"][kind] = rows
        print(f"weights: {_describe(kind, config)}")
        _print_rows(rows, task)
    path = out / "results.json"
    atomic_write(path, (json.dumps(payload, indent=2) + "\n").encode())
    print(f"wrote {path}")


def _print_rows(rows: list[dict], task) -> None:
    from rimppl.training.particles import ROW_FIELDS

    skip = set(ROW_FIELDS)
    metrics = [k for k in rows[0] if k not in skip]
    extra = sorted({k for r in rows for k in r} - skip - set(metrics))
    metrics += extra
    head = f"{'method':>11} {'decoder':>10} {'K':>4} {'weight':>8} {'calls':>7}  "
    widths = [max(8, len(m)) for m in metrics]  # whole names: a cut name reads as a typo
    print(head + "  ".join(f"{m:>{w}}" for m, w in zip(metrics, widths, strict=True)))
    for r in rows:
        cells = "  ".join(
            f"{r[m]:{w}.4f}" if isinstance(r.get(m), float) else " " * w
            for m, w in zip(metrics, widths, strict=True)
        )
        print(f"{r['method']:>11} {r['decoder']:>10} {r['particles']:>4} {r['weight']:>8} "
              f"{r['calls']:>7}  " + cells)  # fmt: skip
