"""``rimppl demo``: a recursive reasoner trained and run under SMC in about a minute, then the
interpreters against exact answers.

1. A Tiny Recursive Model (TRM) learns 4x4 Sudoku under Unroll for a short budget, then the
   same trained weights run as particles: the deterministic unroll (with as many network
   calls as the particles use), 16 independent noisy runs picked by the verifier or by vote,
   and SMC that weighs every particle's answer by the Sudoku verifier after each
   supervision step and resamples.
2. SMC on a linear-Gaussian state-space model: the log-evidence and the filtering mean against
   the Kalman filter, for every resampling scheme.
3. Gibbs on a small Bayesian network observed through noisy channels (TabRIM's semantics):
   P(Y | e) by the weighted chain, by the folded chain and by exact enumeration.

``rimppl demo --out runs/demo`` keeps the trained run; ``--skip-exact`` stops after part 1.
"""

from __future__ import annotations

import itertools
import math
import sys
import tempfile
import time
from dataclasses import replace

import torch
from torch.distributions import Bernoulli, Categorical, Normal

import rimppl as rim
from rimppl.cli.eval import _positive as positive
from rimppl.evaluation.compare import compare
from rimppl.evaluation.lgssm import A, Q, R, kalman, lgssm
from rimppl.evaluation.particles import ParticleConfig
from rimppl.training.presets import PRESETS


def smc_demo(particles: int = 2000, steps: int = 50) -> None:
    torch.manual_seed(0)
    xs = torch.zeros(steps + 1)
    for t in range(steps):
        xs[t + 1] = A * xs[t] + math.sqrt(Q) * torch.randn(())
    ys = xs[1:] + math.sqrt(R) * torch.randn(steps)
    machine = rim.Machine(
        lgssm,
        solve={"init": lambda x0: Normal(x0, 1.0), "x": lambda x: Normal(A * x, math.sqrt(Q))},
        reweight=lambda c, p, y: rim.Weighted(c, Normal(c, math.sqrt(R)).log_prob(y)),
    )
    log_z, mean = kalman(ys)
    print(f"SMC on a linear-Gaussian SSM, {steps} steps, {particles} particles, 8 replicates")
    print(f"  Kalman filter:          log Z = {log_z:9.3f}   E[x_T | y] = {mean:7.3f}")
    for scheme in ("multinomial", "stratified", "systematic", "residual"):
        t0 = time.perf_counter()
        res = machine.run(
            rim.SMC(particles=particles, resampler=scheme), torch.zeros(8), ys.expand(8, steps)
        )
        dt = time.perf_counter() - t0
        est = res.log_evidence
        print(
            f"  {scheme:<11} SMC:        log Z = {est.mean():9.3f} +- {est.std():.3f}   "
            f"E[x_T | y] = {res.estimate().mean():7.3f}   "
            f"resampled {res.resampled.float().mean():.0%} of steps   {dt:.2f} s"
        )


EPS = 0.2
P_Y = torch.tensor([[0.05, 0.5], [0.6, 0.95]])  # P(Y = 1 | x2, x3)


def log_joint(x: torch.Tensor) -> torch.Tensor:
    """A 3-feature Bayesian network: X1 -> X2, (X1, X2) -> X3."""
    x1, x2, x3 = x.unbind(-1)
    p1 = torch.full_like(x1, 0.3, dtype=torch.float32)
    p2 = torch.tensor([0.2, 0.8])[x1]
    p3 = torch.tensor([[0.1, 0.6], [0.5, 0.9]])[x1, x2]
    return sum(torch.where(v == 1, p, 1 - p).log() for v, p in ((x1, p1), (x2, p2), (x3, p3)))


def conditional(x: torch.Tensor, i: int) -> Categorical:
    """The exact full conditional P(x_i | x_-i), by enumerating x_i."""
    both = x[:, None, :].repeat(1, 2, 1)
    both[:, 0, i], both[:, 1, i] = 0, 1
    return Categorical(logits=log_joint(both))


def emission(x: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
    same = (x == e).float()
    return (same * math.log(1 - EPS) + (1 - same) * math.log(EPS)).sum(-1)


@rim.program
def sweep(x, e):
    """One Gibbs sweep: resample each feature, weigh the state by P(e | x), predict Y."""
    for i in range(x.shape[1]):
        x = x.clone()
        x[:, i] = rim.solve("x", x, i, e)
    x = rim.reweight("e", x, x, e)
    rim.generate("y", x)
    return x


def gibbs_demo(chains: int = 2000) -> None:
    evidence = torch.tensor([[1, 0, 1], [0, 0, 0], [1, 1, 1]])
    states = torch.tensor(list(itertools.product([0, 1], repeat=3)))
    post = torch.softmax(log_joint(states)[None] + emission(states[None], evidence[:, None]), -1)
    exact = (post * P_Y[states[:, 1], states[:, 2]]).sum(-1)
    predictive = lambda x: Bernoulli(probs=P_Y[x[:, 1], x[:, 2]])  # noqa: E731
    weighted = rim.Machine(
        sweep,
        solve=lambda x, i, e: conditional(x, i),
        reweight=lambda c, p, e: rim.Weighted(c, emission(c, e)),
        generate=predictive,
    )

    def folded_conditional(x, i, e):
        table = torch.where(torch.tensor([0, 1]) == e[:, i : i + 1], 1 - EPS, EPS).log()
        return rim.fold(conditional(x, i), table)

    folded = rim.Machine(sweep, solve=folded_conditional, generate=predictive)
    gibbs = rim.Gibbs(chains=chains, burn_in=5, samples=10)
    w = weighted.run(gibbs, evidence.clone(), evidence)
    f = folded.run(gibbs, evidence.clone(), evidence)
    print(f"\nGibbs on a Bayesian network with noisy evidence (eps={EPS}), {chains} chains")
    print("  evidence    exact P(Y|e)   weighted chain (ESS)    folded chain")
    for b in range(len(evidence)):
        print(
            f"  {evidence[b].tolist()}   {exact[b]:.4f}         {w.estimate()[b]:.4f} "
            f"({w.ess[b]:6.0f})       {f.estimate()[b]:.4f}"
        )


def reasoner_demo(out=None, train_steps: int = 200, particles: int = 16, test_size: int = 128):
    """Part 1: train a 4x4 Sudoku TRM, then compare it with particles at equal calls."""
    from rimppl.training.trainer import Trainer

    base = PRESETS.build("sudoku4-cpu")
    # bars only on a terminal: in a log file tqdm's carriage returns make one huge line, and the
    # demo's own lines already say what ran and how long it took
    bars = sys.stdout.isatty()
    cfg = replace(
        base,
        train_steps=train_steps,
        eval_every=0,
        checkpoint_every=0,
        task_options={**base.task_options, "test_size": test_size},
        progress=bars,
    )
    print(
        f"Training TRM on 4x4 Sudoku ({cfg.task_options['num_blanks']} blanks) for "
        f"{train_steps} steps under Unroll..."
    )
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, out or tmp)
        summary = trainer.fit()
    print(
        f"  trained in {time.perf_counter() - t0:.0f} s; held-out exact match "
        f"{summary['eval']['exact'][-1]:.3f} after {cfg.max_sup_steps} supervision "
        "steps"
    )
    pcfg = ParticleConfig(particles=particles, weight="verifier", noise=0.3)
    t0 = time.perf_counter()
    rows = compare(
        trainer.eval_model,
        trainer.task,
        trainer.test,
        pcfg,
        sup_steps=cfg.max_sup_steps,
        progress=bars,
    )
    dt = time.perf_counter() - t0
    print(f"\nThe same weights on {test_size} held-out puzzles ({dt:.0f} s)")
    print(f"  {'how':<44} {'network calls':>13} {'exact match':>12}")
    labels = {
        ("unroll", f"{cfg.max_sup_steps} steps"): "deterministic unroll",
        ("unroll", f"{particles * cfg.max_sup_steps} steps"): "deterministic unroll, K x the steps",
        ("independent", "verifier"): f"{particles} noisy runs, best by the verifier",
        ("independent", "vote"): f"{particles} noisy runs, majority vote",
        ("independent", "qhalt"): f"{particles} noisy runs, best by q_halt",
        ("smc", "verified"): f"SMC, {particles} particles, verifier weights",
    }
    for r in rows:
        label = labels.get((r["method"], r["decoder"]))
        if label:
            print(f"  {label:<44} {r['calls']:>13} {r['exact']:>12.3f}")
    if out:
        print(
            f"  the run is in {out}: rimppl eval --checkpoint {out}/checkpoint.safetensors "
            "--interpreter smc --baselines"
        )
    print()


def add_parser(sub):
    p = sub.add_parser(
        "demo",
        help="train a small reasoner, run it under SMC, check the interpreters",
        description="Part 1: a TRM learns 4x4 Sudoku under Unroll, then its weights run under "
        "SMC beside the deterministic unroll and independent noisy runs at equal network "
        "calls. Part 2: SMC and Gibbs against exact answers (a Kalman filter, enumeration).",
    )
    p.add_argument(
        "--out",
        default=None,
        help="keep the trained run in this folder (default: a temporary one, removed)",
    )
    p.add_argument(
        "--train-steps", type=_positive, default=200, help="optimizer steps of part 1 (200)"
    )
    p.add_argument("--particles", type=_positive, default=16, help="K of part 1 (16)")
    p.add_argument(
        "--test-size", type=_positive, default=128, help="held-out puzzles of part 1 (128)"
    )
    p.add_argument("--skip-exact", action="store_true", help="only part 1 (no exact checks)")
    return p


def _positive(text: str) -> int:
    return positive(text)


def run(args=None) -> None:
    torch.manual_seed(0)
    reasoner_demo(
        getattr(args, "out", None),
        getattr(args, "train_steps", 200),
        getattr(args, "particles", 16),
        getattr(args, "test_size", 128),
    )
    if not getattr(args, "skip_exact", False):
        smc_demo()
        gibbs_demo()
