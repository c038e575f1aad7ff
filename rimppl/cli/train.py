"""``rimppl train``: train a recursive reasoner with deep supervision."""

from __future__ import annotations

import json


def add_parser(sub):
    from rimppl.models.reweighters import REWEIGHTERS
    from rimppl.programs import PROGRAMS
    from rimppl.training.presets import PRESETS

    p = sub.add_parser("train", help="train a recursive reasoner with deep supervision")
    p.add_argument("--program", choices=PROGRAMS.names(), default=None,
                   help="the RIM program (default: the preset's, trm)")  # fmt: skip
    p.add_argument("--task", choices=["sudoku"], default="sudoku")
    p.add_argument("--preset", choices=sorted(PRESETS), default="sudoku6-cpu")
    p.add_argument("--reweighter", choices=REWEIGHTERS.names(), default=None)
    p.add_argument("--interpreter", default=None, help="interpreter name (default unroll)")
    p.add_argument("--out", default="runs/latest", help="run directory (metrics, checkpoints)")
    p.add_argument("--resume", default=None, help="checkpoint to continue from")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="override config fields, e.g. --set lr=3e-4 train_steps=2000")  # fmt: skip
    p.add_argument("--plot", action="store_true", help="write accuracy_per_step.png at the end")
    return p


def run(args) -> None:
    from dataclasses import replace

    from rimppl.training.presets import PRESETS, apply_overrides
    from rimppl.training.trainer import train

    config = PRESETS[args.preset]
    if args.resume:  # the run's own config; only --set changes how long / how it is observed
        from rimppl.checkpoint import load_checkpoint
        from rimppl.training.presets import TrainConfig

        state, _ = load_checkpoint(args.resume)
        config = TrainConfig.from_dict(json.loads(state["config"]))
    flags = {"program": args.program, "reweighter": args.reweighter,
             "interpreter": args.interpreter, "task": args.task}  # fmt: skip
    config = replace(config, **{k: v for k, v in flags.items() if v is not None})
    config = apply_overrides(config, args.set)
    summary = train(config, args.out, resume=args.resume)
    if summary is not None and _is_main():
        ev = summary["eval"]
        print(json.dumps({"step": summary["step"], "exact": ev["exact"][-1],
                          "cell": ev["cell"][-1], "blank": ev["blank"][-1],
                          "wall_s": round(summary["wall_s"], 1)}))  # fmt: skip
        if args.plot:
            from rimppl.cli.plot import plot_run

            print(plot_run(args.out))


def _is_main() -> bool:
    import os

    return int(os.environ.get("RANK", "0")) == 0
