"""The ``rimppl`` command line: ``demo``, ``train``, ``eval`` and ``plot``.

rimppl train --program trm --task sudoku --preset sudoku4-cpu --out runs/s4
rimppl train --program rima --preset sudoku4-cpu --reweighter gated_z --set lr=3e-4
rimppl train --resume runs/s4/checkpoint.safetensors --out runs/s4 --set train_steps=9000
rimppl eval --checkpoint runs/s4/checkpoint.safetensors --steps 8 --cycles 4
rimppl plot runs/s4                      # accuracy per supervision step -> PNG
torchrun --nproc_per_node 2 -m rimppl.cli train --preset sudoku4-cpu --out runs/s4-ddp
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _train_parser(sub) -> None:
    from rimppl.training.presets import PRESETS
    from rimppl.training.reasoner import REWEIGHTERS

    p = sub.add_parser("train", help="train a recursive reasoner with deep supervision")
    p.add_argument("--program", choices=["trm", "hrm", "rima", "rimformer"], default=None,
                   help="the RIM program (default: the preset's, trm)")  # fmt: skip
    p.add_argument("--task", choices=["sudoku"], default="sudoku")
    p.add_argument("--preset", choices=sorted(PRESETS), default="sudoku6-cpu")
    p.add_argument("--reweighter", choices=REWEIGHTERS, default=None)
    p.add_argument("--interpreter", default=None, help="interpreter name (default unroll)")
    p.add_argument("--out", default="runs/latest", help="run directory (metrics, checkpoints)")
    p.add_argument("--resume", default=None, help="checkpoint to continue from")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="override config fields, e.g. --set lr=3e-4 train_steps=2000")  # fmt: skip
    p.add_argument("--plot", action="store_true", help="write accuracy_per_step.png at the end")


def _eval_parser(sub) -> None:
    p = sub.add_parser("eval", help="evaluate a checkpoint's EMA weights on held-out puzzles")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--steps", type=int, default=None, help="supervision steps (default N_sup)")
    p.add_argument("--cycles", type=int, default=None, help="recursions per step (T)")
    p.add_argument("--latent-steps", type=int, default=None, help="latent updates (n)")
    p.add_argument("--interpreter", default=None)
    p.add_argument("--raw", action="store_true", help="the trained weights, not the EMA copy")
    p.add_argument("--test-size", type=int, default=None)
    p.add_argument("--out", default=None, help="write the result as JSON here")
    p.add_argument("--plot", default=None, help="write accuracy per supervision step PNG here")


def _plot_parser(sub) -> None:
    p = sub.add_parser("plot", help="accuracy per supervision step PNG from a run directory")
    p.add_argument("run", help="run directory (with metrics.jsonl) or an eval JSON")
    p.add_argument("--out", default=None, help="PNG path (default RUN/accuracy_per_step.png)")


def cmd_train(args) -> None:
    from dataclasses import replace

    from rimppl.training.presets import PRESETS, apply_overrides
    from rimppl.training.trainer import train

    config = PRESETS[args.preset]
    if args.resume:  # the run's own config; only --set changes how long / how it is observed
        from rimppl.training.checkpoint import load_checkpoint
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
            print(plot_run(args.out))


def _is_main() -> bool:
    import os

    return int(os.environ.get("RANK", "0")) == 0


def cmd_eval(args) -> None:
    import torch

    from rimppl.training.checkpoint import load_checkpoint
    from rimppl.training.evaluate import evaluate
    from rimppl.training.presets import TrainConfig
    from rimppl.training.trainer import build_reasoner, build_test_set

    state, _ = load_checkpoint(args.checkpoint)
    config = TrainConfig.from_dict(json.loads(state["config"]))
    if args.test_size:
        config = config.__class__(**{**config.to_dict(), "test_size": args.test_size})
    torch.set_num_threads(max(1, config.threads or torch.get_num_threads()))
    model = build_reasoner(config)
    weights = state["model"] if args.raw or not state["ema"] else state["ema"]
    model.load_state_dict(weights)
    test = build_test_set(config)
    res = evaluate(
        model,
        test.inputs,
        test.labels,
        sup_steps=args.steps or config.eval_sup_steps or config.max_sup_steps,
        batch_size=config.eval_batch_size,
        cycles=args.cycles,
        steps=args.latent_steps,
        interpreter=args.interpreter,
    )
    res.update(
        checkpoint=str(args.checkpoint),
        step=int(state["step"]),
        cycles=args.cycles or config.cycles,
        latent_steps=args.latent_steps or config.steps,
    )
    print("sup_step  exact   cell    blank")
    for s, row in enumerate(zip(res["exact"], res["cell"], res["blank"], strict=True), 1):
        print(f"{s:8d}  " + "  ".join(f"{v:.4f}" for v in row))
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=2))
    if args.plot:
        print(plot_accuracy(res, args.plot, title=f"{config.program} step {res['step']}"))


def plot_accuracy(result: dict, path, title: str = "") -> str:
    """Exact match and cell accuracies against the supervision step, as a PNG (matplotlib,
    the ``plot`` extra); without matplotlib says where the numbers are instead."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return (
            "matplotlib is not installed (pip install 'rimppl[plot]'); the numbers are in eval.csv"
        )
    steps = range(1, len(result["exact"]) + 1)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for key in ("exact", "cell", "blank"):
        if key in result:
            ax.plot(steps, result[key], marker="o", label=key)
    ax.set_xlabel("supervision step")
    ax.set_ylabel("held-out accuracy")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return f"wrote {path}"


def plot_run(run, out=None) -> str:
    from rimppl.training.metrics import read_records

    run = Path(run)
    if run.suffix == ".json":
        result = json.loads(run.read_text())
        return plot_accuracy(result, out or run.with_suffix(".png"))
    evals = [r for r in read_records(run / "metrics.jsonl") if r["kind"] == "eval"]
    if not evals:
        raise SystemExit(f"no eval records in {run / 'metrics.jsonl'}")
    last = evals[-1]
    return plot_accuracy(last, out or run / "accuracy_per_step.png", f"step {last['step']}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="rimppl", description="Recursive Inference Machines")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("demo", help="SMC and Gibbs on problems with exact answers")
    _train_parser(sub)
    _eval_parser(sub)
    _plot_parser(sub)
    # --- tabular (TabRIM benchmark): arguments live in rimppl/tabular_cli.py ---
    from rimppl import tabular_cli

    tabular_cli.add_parser(sub)
    # --- end tabular ---
    args = parser.parse_args(argv)
    if args.command == "demo":
        from rimppl import demo

        demo.main()
    elif args.command == "train":
        cmd_train(args)
    elif args.command == "eval":
        cmd_eval(args)
    elif args.command == "plot":
        print(plot_run(args.run, args.out))
    elif args.command == "tabular":  # TabRIM benchmark (rimppl/tabular_cli.py)
        tabular_cli.main(args)


if __name__ == "__main__":
    main(sys.argv[1:])
