"""``rimppl train``: train a recursive reasoner with deep supervision on any task.

rimppl train --task sudoku --preset sudoku4-cpu --out runs/s4
rimppl train --program rima --reweighter gated --task maze --out runs/maze --set lr=3e-4
rimppl train --config runs/s4/config.json --out runs/s4-again --seed 1
rimppl train --resume runs/s4/checkpoint.safetensors --set train_steps=900
torchrun --nproc_per_node 2 -m rimppl.cli train --preset sudoku4-cpu --out runs/s4-ddp

The configuration is built in this order: ``--config FILE`` (a run's config.json) or the
preset (``--preset``, or the default preset of ``--task``), then the flags, then ``--set``.
With ``--resume`` the run's own config is the base and only run-length and logging settings
may change; the output folder defaults to the checkpoint's.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

from rimppl.cli.app import UsageError
from rimppl.cli.devices import check_device
from rimppl.cli.plot import plot_run
from rimppl.cli.runhints import Interrupted, last_checkpoint, resume_command, resume_hint
from rimppl.files import DiskFullError, is_disk_full
from rimppl.models.reweighters import REWEIGHTERS
from rimppl.programs import PROGRAMS
from rimppl.settings import add_arguments
from rimppl.tasks import TASKS
from rimppl.training.config import TrainConfig, apply_overrides, help_text
from rimppl.training.presets import PRESETS, default_preset, preset_task
from rimppl.training.trained import read_checkpoint, resolve_checkpoint


def add_parser(sub):
    p = sub.add_parser(
        "train",
        help="train a recursive reasoner with deep supervision",
        description="Train a RIM (TRM, HRM, RIMA, RIMformer) with deep supervision and ACT. "
        "The defaults listed below are the base config's, not a preset's: `rimppl presets` "
        "lists the presets, `rimppl presets NAME` shows one's values, and --show-config "
        "prints the config a command would train.",
        epilog=help_text(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _what_flags(p)
    # typed by their TrainConfig fields; None: the preset's (or --config's) value
    add_arguments(p, TrainConfig, only=("seed", "device", "threads"), defaults=False)
    _run_flags(p)
    return p


def _what_flags(p) -> None:
    """What is trained: the program, task, preset or config file, reweighter."""
    p.add_argument(
        "--program",
        choices=PROGRAMS.names(),
        default=None,
        help="the RIM program (default: the preset's)",
    )
    p.add_argument(
        "--task",
        choices=TASKS.names(),
        default=None,
        help="the task (default: the preset's; alone, picks the task's preset)",
    )
    p.add_argument(
        "--preset",
        choices=PRESETS.names(),
        default=None,
        help="a named configuration (default: the task's, sudoku6-cpu)",
    )
    p.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="start from a run's config.json instead of a preset",
    )
    p.add_argument(
        "--reweighter",
        choices=REWEIGHTERS.names(),
        default=None,
        help="the Reweighter at the program's reweight sites (default: the preset's; "
        "rimppl.models.reweighters)",
    )
    p.add_argument(
        "--interpreter",
        default=None,
        help="training runs under unroll; other interpreters are for rimppl eval",
    )


def _run_flags(p) -> None:
    """Where the run goes and how it is shown: --out, --resume, --set, --plot, ..."""
    p.add_argument(
        "--out",
        default=None,
        help="run folder (default runs/<preset or task>; with --resume the checkpoint's folder)",
    )
    p.add_argument(
        "--resume",
        default=None,
        metavar="CHECKPOINT",
        help="continue a run (its checkpoint or folder)",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace a run found in --out (its files only)"
    )
    p.add_argument(
        "--set",
        nargs="*",
        action="extend",  # --set a=1 --set b=2 sets both (the second would drop the first)
        default=[],
        metavar="KEY=VALUE",
        help="config fields, e.g. --set lr=3e-4 task.grid=4x4 (keys listed below)",
    )
    p.add_argument("--plot", action="store_true", help="write the accuracy plots at the end")
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar: one plain line per log interval and evaluation (progress=false)",
    )
    p.add_argument(
        "--show-config", action="store_true", help="print the resolved config (JSON) and exit"
    )


def build_config(args, checkpoint=None):
    """The TrainConfig of these arguments (see the module docstring for the order);
    ``checkpoint``: the one ``--resume`` names, read already."""
    if args.interpreter not in (None, "unroll"):
        raise UsageError(
            f"--interpreter {args.interpreter}: training differentiates through the unrolled "
            "program; run other interpreters at evaluation (rimppl eval --checkpoint C "
            "--interpreter smc)"
        )
    if args.resume:
        if args.config or args.preset:
            raise UsageError("--resume continues a run with its own config: drop --config/--preset")
        config = (checkpoint or _read(args.resume)).config
    elif args.config:
        path = Path(args.config)
        if path.is_dir():  # a run folder stands for its config.json (as for --resume)
            if not (path / "config.json").is_file():
                raise UsageError(
                    f"--config {path} is a folder without a config.json: pass a run's "
                    "config.json (or the run folder that holds it)"
                )
            path = path / "config.json"
        if not path.is_file():
            raise UsageError(f"--config {path}: no such file (pass a run's config.json)")
        try:
            data = json.loads(path.read_text())
        except ValueError as err:
            raise UsageError(f"--config {path} is not valid JSON ({err})") from None
        config = TrainConfig.from_dict(data, f"--config {path}")
        if args.preset:
            raise UsageError("pass either --config or --preset, not both")
    else:
        name = args.preset or default_preset(args.task or "sudoku")
        if args.task and preset_task(name) != args.task:
            raise UsageError(
                f"preset {name!r} trains task {preset_task(name)!r}, not {args.task!r}: drop "
                f"--task or pick a {args.task} preset (presets: {PRESETS.names()})"
            )
        config = PRESETS.build(name)
    flags = {
        "program": args.program,
        "reweighter": args.reweighter,
        "seed": args.seed,
        "device": args.device,
        "threads": args.threads,
        "progress": False if getattr(args, "no_progress", False) else None,
    }
    changes = {k: v for k, v in flags.items() if v is not None}
    if args.task and args.task != config.task:
        changes.update(task=args.task, task_options={})
    config = replace(config, **changes)
    config = apply_overrides(config, args.set)
    return config.validate()


def config_origin(args) -> str:
    """Where the config came from, for the run's header: the preset, file or checkpoint, and
    the flags and --set values applied on top."""
    if args.resume:
        origin = f"the checkpoint {args.resume}"
    elif args.config:
        origin = f"--config {args.config}"
    else:
        name = args.preset or default_preset(args.task or "sudoku")
        origin = f"preset {name} ({PRESETS.help(name)})"
    flags = [
        f"--{k.replace('_', '-')} {getattr(args, k)}"
        for k in ("program", "reweighter", "interpreter", "seed", "device", "threads")
        if getattr(args, k) is not None
    ]
    if getattr(args, "no_progress", False):
        flags.append("--no-progress")
    if args.set:
        flags.append("--set " + " ".join(args.set))
    return origin + (", then " + " ".join(flags) if flags else "")


def default_out(args, config) -> Path:
    if args.out:
        return Path(args.out)
    if args.resume:
        return Path(args.resume).resolve().parent
    return Path("runs") / (args.preset or config.task)


def run(args) -> None:
    from rimppl.training.trainer import train

    # --resume's checkpoint is read once: its config is the base, the Trainer takes its state.
    if args.resume:  # a run folder stands for the checkpoint in it (as in rimppl eval)
        args.resume = str(resolve_checkpoint(args.resume))
    checkpoint = _read(args.resume) if args.resume else None
    config = build_config(args, checkpoint)
    if args.show_config:
        print(config.to_json())
        return
    check_device(config.device)
    out = default_out(args, config)
    # A resumed session's target is named in the command that goes on: the checkpoint on
    # disk may be the one it resumed, whose config holds the shorter target.
    target = config.train_steps if args.resume else None
    try:
        summary = train(
            config,
            out,
            resume=checkpoint,
            overwrite=args.overwrite,
            echo=sys.stdout,
            origin=config_origin(args),
        )
    except KeyboardInterrupt:
        raise Interrupted(resume_hint(out, args.resume, target)) from None
    except OSError as err:
        if not is_disk_full(err):
            raise
        raise DiskFullError(disk_full_message(out, args.resume, err, target)) from None
    if summary is not None and _is_main():
        ev = summary["eval"]
        line = {"step": summary["step"], "weights": summary["weights"]}
        line.update({k: round(ev[k][-1], 4) for k in ev["metrics"]})
        line.update(out=str(out), wall_s=round(summary["wall_s"], 1))
        print(json.dumps(line))
        if args.plot:
            for message in plot_run(out):
                print(message)


def disk_full_message(
    out: Path, resume: str | None, err: OSError, train_steps: int | None = None
) -> str:
    """What a full disk left (the last checkpoint on disk, intact: writes are atomic) and the
    exact command that continues from it."""
    head = f"{out}: the disk is full (writing {err.filename or 'the run files'})"
    found = last_checkpoint(out, resume)
    if found is None:
        return (
            f"{head}; no checkpoint was saved (the folder holds this run's metrics only): free "
            "space, then run the same command again with --overwrite"
        )
    ckpt, step = found
    command = resume_command(ckpt, out, train_steps)
    return f"{head}; the last checkpoint, step {step}, is intact: free space, then {command}"


def _is_main() -> bool:
    return int(os.environ.get("RANK", "0")) == 0


def _read(path):
    return read_checkpoint(path)
