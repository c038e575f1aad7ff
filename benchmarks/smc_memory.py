"""Memory over long SMC runs: resident memory after 100, 1,000 and 10,000 steps stays flat.

The interpreter keeps no trace and no particle history; what grows is the result's (S, B) ESS
and resampling record (two (B,) tensors a step), shown as "tensors alive" with the result.

    python benchmarks/smc_memory.py
"""

from __future__ import annotations

import argparse
import gc
import resource

import torch
from torch.distributions import Normal

import rimppl as rim


@rim.program
def walk(x, obs, *, steps):
    for _ in range(steps):
        x = rim.reweight("x", rim.solve("x", x), x, obs)
    return x


MACHINE = rim.Machine(
    walk,
    solve=lambda x: Normal(0.9 * x, 1.0, validate_args=False),
    reweight=lambda c, p, o: rim.Weighted(c, -0.5 * (c - o) ** 2),
)


def rss_mb() -> float:
    """Current resident set size in MB (Linux /proc), falling back to the peak."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize() / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=10000)
    ap.add_argument("--steps", type=int, nargs="+", default=[100, 1000, 10000])
    args = ap.parse_args()
    torch.set_num_threads(1)
    x, obs = torch.zeros(4), torch.zeros(4)
    per_step = 4 * args.particles * 4 / 2**20  # one float32 particle tensor, MB
    print(f"4 problems x {args.particles} particles; one particle tensor = {per_step:.2f} MB")
    print(
        f"{'steps':>7} {'RSS MB':>8} {'if one tensor a step were kept MB':>34} "
        f"{'tensors alive':>14}"
    )
    # Warm the allocator with the longest run first, so that what follows measures what the
    # interpreter keeps, not the allocator's first growth.
    MACHINE.run(rim.SMC(particles=args.particles), x, obs, steps=max(args.steps))
    for steps in args.steps:
        gc.collect()
        res = MACHINE.run(rim.SMC(particles=args.particles), x, obs, steps=steps)
        alive = sum(issubclass(type(o), torch.Tensor) for o in gc.get_objects())
        print(f"{steps:>7} {rss_mb():>8.1f} {steps * per_step:>34.1f} {alive:>14}")
        del res


if __name__ == "__main__":
    main()
