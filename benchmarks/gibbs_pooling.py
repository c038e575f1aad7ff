"""Weighted Gibbs with few chains: the pooled self-normalised estimate vs the average of
per-sweep normalised estimates, against the exact posterior.

The model is the Bayesian network of tests/test_gibbs.py (binary X1 -> X2, (X1, X2) -> X3, a
target Y | X2, X3, each feature seen through a channel that flips it with probability 0.2),
run in its weighted form: the sweep samples P(X) one coordinate at a time and a reweight site
gives w(x) = P(e | x). ``rim.Gibbs`` pools every kept (sweep, chain) state into one
self-normalised estimate; averaging the estimates normalised within each sweep instead keeps
a self-normalisation bias of order 1/chains that more sweeps do not remove. Printed: the RMSE
of P(Y = 1 | e) over the four evidence rows and ``--reps`` independent runs (one batched run:
every repetition is a problem of the batch), for each number of chains.

    python benchmarks/gibbs_pooling.py                   # chains 4, 16, 64; 500 repetitions
    python benchmarks/gibbs_pooling.py --chains 4 --reps 2000 --seed 1
"""

from __future__ import annotations

import argparse
import itertools
import math

import torch
from torch.distributions import Bernoulli, Categorical

import rimppl as rim

EPS, P_X1 = 0.2, 0.3
P_X2 = torch.tensor([0.2, 0.8])  # P(X2 = 1 | X1)
P_X3 = torch.tensor([[0.1, 0.6], [0.5, 0.9]])  # P(X3 = 1 | X1, X2)
P_Y = torch.tensor([[0.05, 0.5], [0.6, 0.95]])  # P(Y = 1 | X2, X3)
STATES = torch.tensor(list(itertools.product([0, 1], repeat=3)))
EVIDENCE = torch.tensor([[1, 0, 1], [0, 0, 0], [1, 1, 1], [0, 1, 0]])


def log_joint(x: torch.Tensor) -> torch.Tensor:
    x1, x2, x3 = x.unbind(-1)
    lp = torch.where(x1 == 1, math.log(P_X1), math.log(1 - P_X1))
    p2, p3 = P_X2[x1], P_X3[x1, x2]
    lp = lp + torch.where(x2 == 1, p2.log(), (1 - p2).log())
    return lp + torch.where(x3 == 1, p3.log(), (1 - p3).log())


def emission(x: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
    same = (x == e).float()
    return (same * math.log(1 - EPS) + (1 - same) * math.log(EPS)).sum(-1)


def exact(e: torch.Tensor) -> torch.Tensor:
    """P(Y = 1 | e) by enumerating the 8 states."""
    post = torch.softmax(log_joint(STATES)[None] + emission(STATES[None], e[:, None]), -1)
    return (post * P_Y[STATES[:, 1], STATES[:, 2]][None]).sum(-1)


def conditional(x: torch.Tensor, i: int) -> Categorical:
    both = x[:, None, :].repeat(1, 2, 1)
    both[:, 0, i], both[:, 1, i] = 0, 1
    return Categorical(logits=log_joint(both))


@rim.program
def sweep(x, e):
    for i in range(3):
        x = x.clone()
        x[:, i] = rim.solve("x", x, i)
    x = rim.reweight("e", x, x, e)
    rim.generate("y", x)
    return x


MACHINE = rim.Machine(
    sweep,
    solve=conditional,
    reweight=lambda c, p, e: rim.Weighted(c, emission(c, e)),
    generate=lambda x: Bernoulli(probs=P_Y[x[:, 1], x[:, 2]]),
)


def rmse(chains: int, reps: int, burn_in: int, samples: int) -> tuple[float, float]:
    """(pooled, per-sweep average) RMSE over the evidence rows and repetitions."""
    e = EVIDENCE.repeat(reps, 1)
    res = MACHINE.run(rim.Gibbs(chains=chains, burn_in=burn_in, samples=samples), e.clone(), e)
    truth = exact(e)
    pooled = res.estimate()
    per_sweep = (torch.softmax(res.log_weights, -1) * res.samples["y"]).sum(-1).mean(0)
    return (
        (pooled - truth).square().mean().sqrt().item(),
        (per_sweep - truth).square().mean().sqrt().item(),
    )


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--chains", type=int, nargs="+", default=[4, 16, 64])
    p.add_argument("--reps", type=int, default=500)
    p.add_argument("--burn-in", type=int, default=5)
    p.add_argument("--samples", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    print(f"burn-in {args.burn_in}, {args.samples} kept sweeps, {args.reps} repetitions\n")
    print("| chains | pooled RMSE | per-sweep average RMSE |")
    print("|---|---|---|")
    for chains in args.chains:
        pooled, per_sweep = rmse(chains, args.reps, args.burn_in, args.samples)
        print(f"| {chains} | {pooled:.3f} | {per_sweep:.3f} |")


if __name__ == "__main__":
    main()
