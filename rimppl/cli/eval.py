"""``rimppl eval``: score a checkpoint on held-out puzzles, per supervision step."""

from __future__ import annotations

import json
from pathlib import Path


def add_parser(sub):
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
    return p


def run(args) -> None:
    import torch

    from rimppl.checkpoint import load_checkpoint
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
        from rimppl.cli.plot import plot_accuracy

        print(plot_accuracy(res, args.plot, title=f"{config.program} step {res['step']}"))
