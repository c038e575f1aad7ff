"""``rimppl eval``: score a checkpoint on its task's held-out split, per supervision step.

rimppl eval --checkpoint runs/s4/checkpoint.safetensors                 # EMA weights
rimppl eval --checkpoint runs/s4/checkpoint.safetensors --weights both --sup-steps 8
rimppl eval --checkpoint C --set task.test_size=2000 --device cuda
rimppl eval --checkpoint C --interpreter smc --particles 16 --weight verifier --noise 0.3
rimppl eval --checkpoint C --interpreter smc --particles 16 --weight qhalt --baselines

The task is rebuilt from the checkpoint's config alone; ``--set task.<key>=value`` changes
evaluation-side options (a test file, its size), never the network's shape. The results
(and task reports such as ARC's submission.json) go to ``--out`` (default: a folder named
after the step beside the checkpoint), which is never overwritten without ``--overwrite``,
never another command's folder (a run, a data set), and locked while the eval runs.

The particle flags (--particles, --weight, --noise, ..., --baselines) act only with
``--interpreter smc``; given without it they are refused in one line. Under SMC the table
shows a few columns with a legend under it (every field is in results.json), ``--plot``
writes particles.png, and the task's reports (ARC's submission.json) are made from each
row's weighted particle vote (:data:`SUBMITTED_DECODER`), voted across augmentations as
after an unroll.
"""

from __future__ import annotations

import argparse
import json
import math
from contextlib import ExitStack
from dataclasses import fields, replace
from pathlib import Path

import torch

from rimppl.cli.app import UsageError
from rimppl.cli.devices import check_device
from rimppl.cli.eval_checks import eval_parser, refuse_ignored_flags
from rimppl.cli.particle_table import legend_lines, table_lines
from rimppl.cli.plot import plot_accuracy, plot_particles
from rimppl.evaluation import memory
from rimppl.evaluation.alignment import alignment, exact_rows
from rimppl.evaluation.compare import compare
from rimppl.evaluation.particles import NO_VALUE_HEAD, ParticleConfig
from rimppl.evaluation.unroll import predict, score_steps
from rimppl.evaluation.validation import validation_split
from rimppl.files import FolderLock, atomic_write, check_writable
from rimppl.folderkind import claim, refuse_foreign
from rimppl.settings import NOT_GIVEN, add_arguments, from_args
from rimppl.training.compiling import compile_for_eval
from rimppl.training.config import TrainConfig, resolve_device
from rimppl.training.trained import load_trained, resolve_checkpoint


def _int_at_least(low: int):
    """An argparse type: an integer >= low, refused by name otherwise."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    return parse


_positive = _int_at_least(1)


def add_parser(sub):
    p = sub.add_parser(
        "eval",
        help="evaluate a checkpoint on its task's held-out split",
        description=__doc__.split("\n\n")[0].replace("``", ""),  # plain text, not rst
    )
    p.add_argument("--checkpoint", required=True, help="a checkpoint.safetensors from training")
    _compute_flags(p)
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
    p.add_argument(
        "--validation",
        type=_positive,
        default=None,
        metavar="N",
        help="score N held-out rows drawn apart from the test split (for tuning: the rows "
        "after it in a larger generated split) instead of the test",
    )
    p.add_argument("--batch-size", type=_positive, default=None, help="rows per forward pass")
    p.add_argument(
        "--set",
        nargs="*",
        action="extend",  # --set a=1 --set b=2 sets both (the second would drop the first)
        default=[],
        metavar="task.KEY=VALUE",
        help="evaluation-side task options, e.g. task.test_path=test.csv",
    )
    p.add_argument("--device", default=None, help="cpu, cuda, ... (default: cuda if any)")
    p.add_argument("--out", default=None, help="results folder (default: beside the checkpoint)")
    p.add_argument("--overwrite", action="store_true", help="replace results in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--plot", action="store_true", help="also write accuracy_per_step.png")
    _particle_flags(p.add_argument_group("particles (--interpreter smc)"))
    return p


def _compute_flags(p) -> None:
    """Test-time compute, each flag typed by the TrainConfig field it overrides (None: the
    run's own value)."""
    add_arguments(p, TrainConfig,
                  only=("max_sup_steps", "cycles", "latent_steps", "threads", "compile"),
                  defaults=False, flags={"max_sup_steps": "--sup-steps"},
                  extra_help={"max_sup_steps": " (default: the run's eval_sup_steps or N_sup)",
                              "cycles": " (default: the run's)",
                              "latent_steps": " (default: the run's)",
                              "compile": " (default: the run's)"})  # fmt: skip
    p.add_argument("--steps", action=_Renamed, help=argparse.SUPPRESS)


class _Renamed(argparse.Action):
    """The old ``--steps``: one line naming the flags that replaced it."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs="?", **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        raise argparse.ArgumentError(
            self, "renamed: --sup-steps N (supervision steps, N_sup); --latent-steps is n"
        )


def _particle_flags(g) -> None:
    """The particle group: one flag per ParticleConfig field, built from its description."""
    g.add_argument("--interpreter", choices=["unroll", "smc"], default="unroll",
                   help="unroll: the deterministic reasoner; smc: particles with noisy "
                        "proposals, weighed after each supervision step")  # fmt: skip
    own = [f.name for f in fields(ParticleConfig) if f.name not in TRAINED_DEFAULTS]
    add_arguments(g, ParticleConfig, only=own)
    add_arguments(g, ParticleConfig, only=TRAINED_DEFAULTS, defaults=False, not_given=NOT_GIVEN,
                  extra_help={n: f" (default: the run's training {n} when it trained with "
                              f"noise, else {getattr(ParticleConfig(), n)})"
                              for n in TRAINED_DEFAULTS})  # fmt: skip
    g.add_argument("--baselines", action="store_true",
                   help="also the unroll with K x the steps and K independent noisy runs "
                        "(best-of-K, vote, top-1, halt-first) at equal network calls")  # fmt: skip
    g.add_argument("--problems-per-batch", type=_positive, default=16,
                   help="problems run at once (x K particle rows)")  # fmt: skip


def load_for_eval(args):
    """(trained reasoner, held-out split) for the checkpoint and flags; mistakes are one line.

    ``--checkpoint`` may name a run folder: its checkpoint.safetensors is used, and
    ``args.checkpoint`` becomes that file (the results sit beside it and name it)."""
    sets = list(args.set or [])
    bad = [s for s in sets if not s.strip().startswith("task.")]
    if bad:
        raise UsageError(
            f"--set {bad[0]}: rimppl eval takes only task.<key>=value (the model is the "
            "checkpoint's); use --sup-steps/--cycles/--latent-steps for test-time compute"
        )
    path = resolve_checkpoint(args.checkpoint)
    args.checkpoint_folder = str(args.checkpoint) if str(path) != str(args.checkpoint) else None
    args.checkpoint = str(path)
    trained = load_trained(path)
    if args.test_size:
        options = trained.task.options_dict()
        if "test_size" not in options:
            raise UsageError(
                f"--test-size: task {trained.task.name!r} fixes its held-out rows by its own "
                f"options ({', '.join(sorted(options))}), not by a count: drop --test-size, "
                "or pass --set task.KEY=VALUE"
            )
        if any(s.split("=", 1)[0].strip() == "task.test_size" for s in sets):
            raise UsageError("pass --test-size or --set task.test_size, not both")
        sets.append(f"task.test_size={args.test_size}")
    own_task = trained.task  # the task the run trained on, before evaluation's options
    trained = trained.with_task_overrides(sets)
    if args.device is not None:
        trained = replace(trained, config=replace(trained.config, device=args.device))
    split = trained.task.test_split()
    note = trained.task.holdout_note(own_task)
    if getattr(args, "validation", None):
        split = validation_split(trained.task, args.validation)
        note = f"{split.info['provenance']}; {note}"
    split.info["provenance"] = note  # for the header
    return trained, split


def run(args) -> None:
    with ExitStack() as held:  # the results folder's lock, released however the eval ends
        return _run(args, held)


def _run(args, held) -> None:
    if args.raw:
        args.weights = "raw"
    refuse_ignored_flags(args, eval_parser())  # before any work: nothing ignored silently
    check_device(args.device)
    trained, split = load_for_eval(args)
    config = trained.config
    particles = None
    if args.interpreter == "smc":
        particles = particle_config(args, trained.task, trained.config)
        if particles.weight == "value" and not trained.config.value:
            raise UsageError(f"--weight value {NO_VALUE_HEAD}")
        # a decoder that needs the value head is refused here too, before any work
        particles.chosen_decoders(trained.task, independent=False, value=trained.config.value)
    out = _results_folder(args, trained, particles, held)
    threads = args.threads if args.threads is not None else config.threads
    if threads:
        torch.set_num_threads(threads)
    device = resolve_device(config)
    kinds = _weight_kinds(args, trained)
    sup_steps, cycles, latent_steps = config.test_time(
        args.sup_steps, args.cycles, args.latent_steps
    )
    print(_header(args, trained, split, kinds, device, (sup_steps, cycles, latent_steps)))
    if args.interpreter == "smc":
        return _run_particles(args, trained, split, kinds, sup_steps, device, out, particles)
    _run_unroll(args, trained, split, kinds, device, out, (sup_steps, cycles, latent_steps))


def _results_folder(args, trained, particles, held) -> Path:
    """--out (or a folder named after the step beside the checkpoint), checked writable,
    locked for the eval, its results.json and the task's reports (ARC's submission.json, also
    in ema/ and raw/) kept without --overwrite, then claimed as an eval folder."""
    name = f"eval-step{trained.step}"
    if particles is not None:  # its own folder: an unroll eval of the same step stays
        name += f"-smc-K{particles.particles}-{particles.weight}"
    out = Path(args.out) if args.out else Path(args.checkpoint).resolve().parent / name
    check_writable(out, "results folder")
    held.enter_context(FolderLock(out))  # a second eval into this folder is refused
    refuse_foreign(out, "eval")  # never into a run folder or a data set
    reports = [out / sub / f for f in trained.task.report_files for sub in ("", "ema", "raw")]
    kept = [p for p in [out / "results.json", *reports] if p.exists()]
    if kept and not args.overwrite:  # before the mark: a refused folder is left unmarked
        raise UsageError(f"{kept[0]} exists: pass --overwrite or another --out")
    claim(out, "eval")
    return out


def _weight_kinds(args, trained) -> list[str]:
    """The weights --weights asks for; EMA without an EMA copy falls back to raw (said)."""
    kinds = ["ema", "raw"] if args.weights == "both" else [args.weights]
    if "ema" in kinds and not trained.has_ema:
        if args.weights == "ema":
            print("note: this run kept no EMA copy (ema_rate=0): evaluating the raw weights")
        kinds = ["raw"]
    return kinds


def _header(args, trained, split, kinds, device, compute) -> str:
    """What is evaluated: program, task, checkpoint, weights, split, compute, device."""
    config, task = trained.config, trained.task
    sup_steps, cycles, latent_steps = compute
    return (
        f"rimppl eval: {config.program} on {config.task} {task.options_dict()}\n"
        f"  checkpoint {args.checkpoint} (step {trained.step}"
        + (f", the one in run folder {args.checkpoint_folder}" if args.checkpoint_folder else "")
        + "); weights: "
        + " and ".join(_describe(k, config) for k in kinds)
        + f"\n  {task.describe_split(split)}, {sup_steps} supervision steps x "
        f"{cycles} recursions x {latent_steps} "
        f"latent updates; device {device}\n  held-out split: {split.info['provenance']}"
        + (f"\n  {note}" if (note := task.data_note()) else "")
    )


def _run_unroll(args, trained, split, kinds, device, out, compute) -> None:
    """The unroll's accuracy per supervision step for every weights kind: the table, the
    task's reports, results.json and --plot."""
    config, task = trained.config, trained.task
    sup_steps, cycles, latent_steps = compute
    results = {}
    batch = args.batch_size or config.eval_batch_size
    passes = -(-len(split) // batch) * sup_steps
    for kind in kinds:
        model = trained.reasoner(kind, device)
        _compile(args, config, model, kind, device, passes=passes)
        preds, q_halt, value = predict(
            model,
            split,
            sup_steps=sup_steps,
            batch_size=args.batch_size or config.eval_batch_size,
            cycles=args.cycles,
            steps=args.latent_steps,
            progress=not args.no_progress,
            with_value=True,
        )
        results[kind] = score_steps(task, split, preds, q_halt)
        results[kind]["alignment"] = _alignment(task, split, preds, q_halt, value)
        report_dir = out if len(kinds) == 1 else out / kind
        reports = task.report(split, preds[-1], q_halt[-1], report_dir)
        results[kind]["reports"] = [str(p) for p in reports]
    _print_table(results)
    _print_alignment(results)
    payload = {
        "checkpoint": str(args.checkpoint),
        "step": trained.step,
        "task": config.task,
        "task_options": task.options_dict(),
        "program": config.program,
        "sup_steps": sup_steps,
        "cycles": cycles,
        "latent_steps": latent_steps,
        "results": results,
    }
    results_path = out / "results.json"
    atomic_write(results_path, (json.dumps(payload, indent=2) + "\n").encode())
    print(f"wrote {results_path}")
    for kind in kinds:
        for report in results[kind]["reports"]:
            print(f"wrote {report}")
    if args.plot:
        title = f"{config.program} on {config.task}, step {trained.step}"
        print(plot_accuracy(results, out / "accuracy_per_step.png", title=title))


def _alignment(task, split, preds, q_halt, value) -> dict:
    """AUROC per supervision step of q_halt (and the value head's logit) against whether the
    row's final answer (the last step's) is exactly right; None (JSON null, not NaN) where
    the rows hold one class only, or where a step's signal is NaN on some row (a diverged
    head ranks nothing), with ``na`` saying why."""
    correct = exact_rows(split, preds[-1], task.meta.ignore_label)
    signals = {"q_halt": q_halt} if value is None else {"value": value, "q_halt": q_halt}
    out, why = {}, []
    for name, per_step in signals.items():
        nan = torch.isnan(per_step.double()).sum(-1).tolist()  # (S,) NaN rows per step
        why += [f"{name} is NaN on {k} of {len(correct)} rows at step {s + 1}"
                for s, k in enumerate(nan) if k]  # fmt: skip
        finite = {name: torch.nan_to_num(per_step.double(), nan=0.0)}  # NaN steps: None below
        aurocs = alignment(finite, correct)[f"{name}_auroc"]
        cells = zip(aurocs, nan, strict=True)
        out[f"{name}_auroc"] = [None if k or math.isnan(a) else a for a, k in cells]
    right = int(correct.sum())
    out["final_exact_rows"] = right
    if right in (0, len(correct)):
        which = "no row's final answer is right" if right == 0 else "every row's is right"
        why.insert(0, f"{which}: an AUROC ranks right rows against wrong ones, and needs both")
    if why:
        out["na"] = "; ".join(why)
    return out


def _print_alignment(results: dict) -> None:
    """The alignment table: AUROC per step against final correctness (n/a: one class)."""
    for kind, res in results.items():
        al = res["alignment"]
        names = [k for k in al if k.endswith("_auroc")]
        print(f"alignment ({kind}): AUROC at each step against the final answer being exactly "
              f"right ({al['final_exact_rows']} of {res['n']} rows right)")  # fmt: skip
        print("sup_step  " + "  ".join(f"{n:>12}" for n in names))
        for s in range(len(al[names[0]])):
            cells = ("n/a" if al[n][s] is None else f"{al[n][s]:.4f}" for n in names)
            print(f"{s + 1:8d}  " + "  ".join(f"{c:>12}" for c in cells))
        if "na" in al:
            print(f"  n/a: {al['na']}")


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


# The particle settings that default to what the run was trained with (when it trained with
# noise): the model then runs under SMC with the proposals it learned under.
TRAINED_DEFAULTS = ("noise", "noise_on", "init_noise", "init_on")
_UPDATE, _INITIAL = ("noise", "noise_on"), ("init_noise", "init_on")


def trained_defaults(args, config: TrainConfig | None) -> dict[str, str]:
    """{setting: where its value came from} for the :data:`TRAINED_DEFAULTS` not given on the
    command line; fills them in ``args``. The update noise: the run's last training sigma and
    placement when it drew update noise that did not end at 0. The initial-state noise: the
    run's last initial sigma and placement when it drew one. Else the field's default."""
    noisy = config is not None and config.noise > 0 and config.final_noise > 0
    init = config is not None and config.init_noise > 0
    said = {}
    for name in TRAINED_DEFAULTS:
        if getattr(args, name, NOT_GIVEN) is NOT_GIVEN:
            # a given sigma of 0 has no noise to place: the placement's default then
            if name in _UPDATE:
                run = noisy and not (name == "noise_on" and args.noise == 0)
            else:
                run = init and not (name == "init_on" and args.init_noise == 0)
            if run and name == "noise":
                value = config.final_noise
            elif run and name == "init_noise":
                value = config.init_noise * _factor(config)
            elif run:  # a placement
                value = getattr(config, name)
            else:
                value = getattr(ParticleConfig(), name)
            setattr(args, name, value)
            said[name] = "the run's training noise" if run else "the default"
    return said


def _factor(config: TrainConfig) -> float:
    """The factor on the run's sigmas at its last step (anneal scales the initial one too)."""
    return config.noise_factor(config.train_steps) if config.noise > 0 else 1.0


def particle_config(args, task, config: TrainConfig | None = None):
    """The particle settings of the flags (each already in its bounds: the flags are typed
    from the fields; ``--noise``/``--noise-on`` not given: the run's training noise when
    ``config`` trained with noise), checked against the task before any work: the one
    check."""
    args.noise_from = trained_defaults(args, config)
    return from_args(ParticleConfig, args).validate(task)


def _run_particles(args, trained, split, kinds, sup_steps, device, out, cfg) -> None:
    """The particle rows of every weights kind: one table each, one legend, results.json,
    the task's reports of the SMC answers (see :data:`SUBMITTED_DECODER`), and --plot."""
    config, task = trained.config, trained.task

    print(
        f"  particles: K={cfg.particles}, weight {cfg.weight} ({cfg.form}), noise "
        f"{cfg.noise} on {cfg.noise_on} (z0 {cfg.sigma0}), resample {cfg.resample}"
        + (f" at ESS < {cfg.ess_threshold} K" if cfg.resample == "adaptive" else "")
    )
    line = _noise_line(args, config, cfg)
    if line:
        print(line)
    payload = {
        "checkpoint": str(args.checkpoint),
        "step": trained.step,
        "task": config.task,
        "program": config.program,
        "particles": cfg.__dict__,
        "sup_steps": sup_steps,
        "submitted_decoder": SUBMITTED_DECODER,
        "results": {},
        "reports": {},
    }
    for kind in kinds:
        model = trained.reasoner(kind, device)
        batch = _problems_per_batch(args, model, device, cfg.particles, len(split))
        _compile(args, config, model, kind, device, passes=-(-len(split) // batch) * sup_steps)
        runs: dict = {}
        rows = compare(
            model,
            task,
            split,
            cfg,
            sup_steps=sup_steps,
            cycles=args.cycles,
            steps=args.latent_steps,
            batch_size=batch,
            eval_batch_size=args.batch_size or config.eval_batch_size,
            progress=not args.no_progress,
            baselines=args.baselines,
            results=runs,
        )
        payload["results"][kind] = rows
        if len(kinds) > 1:  # the header named the weights once; two tables need a title
            print(f"{_describe(kind, config)}:")
        print("\n".join(table_lines(rows, task.headline)))
        smc = runs["smc"]
        report_dir = out if len(kinds) == 1 else out / kind
        reports = task.report(
            split, smc.answers[SUBMITTED_DECODER], smc.q_halt[SUBMITTED_DECODER], report_dir
        )
        payload["reports"][kind] = [str(p) for p in reports]
    print("\n".join(legend_lines(rows)))
    _write_particle_results(args, out, payload)


def _noise_line(args, config, cfg) -> str:
    """Where the particles' noise came from, for a run trained with noise ('' otherwise):
    the update noise (the run's, the default or as given), and the initial-state noise (the
    run's, or the particles' own beside the run's)."""
    if not config.trained_with_noise:
        return ""
    if config.noise > 0:
        trained = f"sigma {config.noise} on {config.noise_on}"
        if config.noise_schedule == "anneal":
            trained += f" annealed to {config.final_noise}"
    else:
        trained = "no update noise"
    source = getattr(args, "noise_from", {}).get("noise")
    if source == "the run's training noise":
        text = f"  noise: the run's own training noise ({trained}; --noise overrides)"
    elif source == "the default":
        text = (f"  noise: the default (sigma {cfg.noise} on {cfg.noise_on}; the run trained "
                f"with {trained}; --noise sets it)")  # fmt: skip
    else:
        text = f"  noise: as given (the run trained with {trained})"
    if config.noise_schedule == "learned":
        text += "; its learned per-row scale multiplies sigma"
    if config.init_noise > 0:
        run = f"sigma {config.init_noise * _factor(config)} on {config.init_on}"
        if getattr(args, "noise_from", {}).get("init_noise") == "the run's training noise":
            text += f"; initial states: the run's ({run}; --init-noise overrides)"
        else:
            text += (f"; initial states at sigma {cfg.sigma0} on {cfg.init_on} (the run drew "
                     f"{run})")  # fmt: skip
    return text


def _write_particle_results(args, out: Path, payload: dict) -> None:
    """results.json, the lines naming it and the task's reports, and --plot's bars."""
    path = out / "results.json"
    atomic_write(path, (json.dumps(payload, indent=2) + "\n").encode())
    print(f"wrote {path}")
    for reports in payload["reports"].values():
        for report in reports:
            print(f"wrote {report}")
    if args.plot:
        title = f"{payload['program']} on {payload['task']}, step {payload['step']}"
        print(plot_particles(payload["results"], out / "particles.png", title))


def _compile(args, config, model, kind: str, device, *, passes: int) -> None:
    """Compile ``model``'s networks in place when it pays for ``passes`` episode batches
    (``--compile``, else the run's setting); one line says what was chosen and why."""
    decision = compile_for_eval(model, args.compile or config.compile, passes=passes,
                                device=device)  # fmt: skip
    print(f"  {kind}: compile {decision}")


# The SMC decoder whose answers go into the task's reports (ARC's submission.json): per row
# (one augmentation of one test input) the answer holding the most particle weight; the
# task then votes those answers across the augmentations exactly as after an unroll (count,
# ties by the chosen particle's halting confidence), so the submission scores what the
# table's smc/vote row says.
SUBMITTED_DECODER = "vote"


def _problems_per_batch(args, model, device, particles: int, problems: int) -> int:
    """--problems-per-batch, shrunk to what the device's free memory holds (one line says
    so); refused in one line when one problem's particles alone do not fit."""
    wanted = min(args.problems_per_batch, max(problems, 1))
    per_particle = memory.particle_bytes(model)
    per_problem = particles * per_particle
    free = memory.available_bytes(device)
    fit = memory.problems_that_fit(per_problem, wanted=wanted, available=free)
    if fit == 0:
        most = int(free * memory.BUDGET) // per_particle
        raise UsageError(
            f"--particles {particles}: one problem's particles need about "
            f"{memory.gib(per_problem)} and {device} has {memory.gib(free)} free: lower "
            f"--particles (about {most} fit) or run on a device with more memory"
        )
    if fit < wanted:
        print(
            f"note: --problems-per-batch {wanted} x {particles} particles would need about "
            f"{memory.gib(wanted * per_problem)} of the {memory.gib(free)} free on {device}: "
            f"running {fit} problems at a time"
        )
    return fit
