"""SMC over a trained reasoner against its baselines at equal network calls, and its overhead.

For each K in ``--particles`` and each weight in ``--weights``: the deterministic unroll (and
with K x the supervision steps), K independent noisy runs picked by the verifier, q_halt,
majority vote, mean top-1 probability and halt-first, and SMC (weights after every
supervision step, adaptive resampling) decoded by its best particle, weighted vote and first
verified particle; held-out exact match on the checkpoint's task with evaluation-side task
options (``--set task.num_blanks=21``: harder puzzles than training's, so the unroll leaves
headroom). ``--overhead`` times SMC per network call against the same batched network calls in
a plain loop.

    python benchmarks/smc_reasoner.py --checkpoint runs/s6/checkpoint.safetensors \\
        --set task.num_blanks=21 task.test_size=256 --particles 4 16 --weights verifier qhalt
    python benchmarks/smc_reasoner.py --checkpoint C --overhead
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import torch  # noqa: E402
from _timing import median_times, parse_with_threads  # noqa: E402

from rimppl.evaluation.compare import compare  # noqa: E402
from rimppl.evaluation.particles import ParticleConfig, run_particles  # noqa: E402
from rimppl.programs import PROGRAMS  # noqa: E402
from rimppl.training.trained import load_trained  # noqa: E402


def load(args):
    trained = load_trained(args.checkpoint, args.set)
    model = trained.reasoner("ema" if trained.has_ema else "raw")
    return trained.config, trained.task, trained.task.test_split(), model.eval()


def overhead(args, config, task, split, model) -> None:
    """Seconds per network call: rimppl SMC against plain batched PyTorch doing the same work.

    Two pairs, each timed side by side: independent runs (no weights) against the bare
    network loop, and the tuned SMC setting (``--weights``' first, ``--form``, ``--lam``,
    ``--soft``, adaptive systematic resampling, every decoder's per-step record) against a
    plain loop that also verifies every step's answers, weighs them in log space and
    resamples by the same rule, so the ratio is the interpreter's own cost.
    """
    K, (S, T, n) = args.particles[-1], config.test_time()
    b = min(len(split), args.problems_per_batch)
    rows = slice(0, b)
    sub = type(split)(split.name, split.inputs[rows], split.labels[rows], split.puzzle_ids[rows])
    calls = K * S * T * (n + 1) * b
    tokens = sub.inputs.repeat_interleave(K, 0)  # (b K, L)
    ids = sub.puzzle_ids.repeat_interleave(K, 0)
    net = model.trm.net
    gen = model.net_h if model.net_h is not None else net
    weight = args.weights[0]
    if weight not in ("none", "verifier"):
        raise SystemExit(f"--overhead times weight none or verifier, not {weight!r}")

    @torch.no_grad()
    def plain(weighed: bool):
        x = model.trm.embed(tokens, ids)
        y, z = model.initial_carry(b * K)
        z = z + args.noise * torch.randn_like(z)
        logw = torch.zeros(b, K)
        previous = torch.zeros(b, K)
        answers = []
        for _ in range(S):
            for _ in range(T):
                for _ in range(n):
                    z = net(z, y + x) + args.noise * torch.randn_like(z)
                y = gen(y, z) + args.noise * torch.randn_like(y)
            if not weighed:
                continue
            answer = model.trm.logits(y).argmax(-1)  # (b K, L)
            answers.append(answer)
            defects = task.verify(tokens, answer).float().view(b, K)
            potential = -args.lam * defects
            logw = logw + (potential - previous if args.form == "increment" else potential)
            previous = potential
            w = torch.softmax(logw, -1)  # (b, K)
            ess = 1.0 / (w * w).sum(-1)
            redo = ess < 0.5 * K  # (b,)
            if redo.any():
                q = (1 - args.soft) * w + args.soft / K
                u = torch.rand(b, 1)
                idx = torch.searchsorted(q.cumsum(-1), (torch.arange(K) + u) / K).clamp(max=K - 1)
                keep = torch.arange(K).expand(b, K)
                idx = torch.where(redo[:, None], idx, keep)  # (b, K) ancestors
                flat = (idx + K * torch.arange(b)[:, None]).reshape(-1)
                y, z = y[flat], z[flat]
                corrected = (w / q).log().gather(1, idx)
                logw = torch.where(redo[:, None], corrected, logw)
                previous = previous.gather(1, idx)
        return model.trm.logits(y).argmax(-1), answers

    def smc(cfg):
        return run_particles(model, task, sub, cfg, sup_steps=S, cycles=T, steps=n,
                             batch_size=b, checked=True)  # fmt: skip

    assert PROGRAMS.build(config.program).generator in ("shared", "separate")
    bare = ParticleConfig(particles=K, weight="none", resample="never", noise=args.noise)
    pairs = {"independent": (bare, False)}
    if weight == "verifier":
        tuned = ParticleConfig(particles=K, weight="verifier", noise=args.noise, lam=args.lam,
                               form=args.form, soft=args.soft)  # fmt: skip
        pairs[f"SMC verifier, {args.form}, soft {args.soft}"] = (tuned, True)
    print(f"{b} problems x {K} particles x {S} supervision steps = {calls} network calls, "
          f"noise {args.noise}, {torch.get_num_threads()} thread(s)")  # fmt: skip
    for name, (cfg, weighed) in pairs.items():
        cfg.validate(task)
        t = median_times(
            {"plain": lambda w=weighed: plain(w), "rimppl": lambda c=cfg: smc(c)},
            repeats=args.repeats,
        )
        ratio = t["rimppl"] / t["plain"]
        us = {k: 1e6 * v / calls for k, v in t.items()}
        print(f"  {name}: plain {us['plain']:.1f} us, rimppl {us['rimppl']:.1f} us "
              f"per network call, ratio {ratio:.3f}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--set", nargs="*", action="extend", default=[], metavar="task.KEY=VALUE")
    parser.add_argument("--particles", nargs="*", type=int, default=[1, 4, 16, 64])
    parser.add_argument("--weights", nargs="*", default=["verifier", "qhalt"])
    parser.add_argument("--noise", type=float, default=0.3)
    parser.add_argument("--lam", type=float, default=1.0)
    parser.add_argument("--form", default="increment")
    parser.add_argument("--soft", type=float, default=0.5, help="soft resampling (--overhead)")
    parser.add_argument("--problems-per-batch", type=int, default=32)
    parser.add_argument("--overhead", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None, help="write every row as JSON here")
    args = parse_with_threads(parser)
    config, task, split, model = load(args)
    if args.overhead:
        overhead(args, config, task, split, model)
        return
    S = config.test_time()[0]
    print(f"{config.program} on {config.task} {task.options_dict()}: {len(split)} held-out rows, "
          f"{S} supervision steps, noise {args.noise}")  # fmt: skip
    all_rows = []
    for K in args.particles:
        for weight in args.weights:
            t = time.perf_counter()
            # --lam is the verifier's: a weight without it takes the default (ParticleConfig
            # refuses a lambda that would do nothing)
            lam = args.lam if weight in ("verifier", "both") else ParticleConfig().lam
            cfg = ParticleConfig(particles=K, weight=weight, noise=args.noise, lam=lam,
                                 form=args.form)  # fmt: skip
            rows = compare(model, task, split, cfg, sup_steps=S, batch_size=args.problems_per_batch,
                           baselines=weight == args.weights[0])  # fmt: skip
            for r in rows:
                r.update(K=K, smc_weight=weight, seconds=time.perf_counter() - t)
            all_rows += rows
            print(f"\nK={K}, SMC weight {weight} ({time.perf_counter() - t:.0f} s)")
            print(f"  {'method':>11} {'decoder':>10} {'calls':>6} {'exact':>7} {'distinct':>8}")
            for r in rows:
                print(f"  {r['method']:>11} {r['decoder']:>10} {r['calls']:>6} "
                      f"{r[task.headline]:7.4f} {r.get('distinct_answers', 1.0):8.2f}")  # fmt: skip
    if args.out:
        Path(args.out).write_text(json.dumps(all_rows, indent=2))


if __name__ == "__main__":
    main()
