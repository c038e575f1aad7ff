"""SMC on a linear-Gaussian state-space model: rimppl vs pyro.infer.SMCFilter vs a minimal
hand-written vectorised bootstrap filter, side by side in one run.

x_0 ~ N(0, 1), x_t = 0.9 x_{t-1} + N(0, 0.5), y_t = x_t + N(0, 1), 100 steps. All three use
the transition as proposal, resample when ESS < K/2; rimppl and the hand-written filter use
systematic resampling (SMCFilter has its own). rimppl and the hand-written filter also report
log Z, printed beside the Kalman filter's exact value; SMCFilter exposes no log-evidence.
rimppl runs three times: with handlers returning torch.distributions Normal proposals (the
natural style), with handlers returning ``rim.Gaussian(loc, scale)`` (the lean proposal: no
Distribution object, one fused draw), and with handlers that sample their proposals themselves
(the interpreter's own cost).

    python benchmarks/smc_ssm.py            # prints median seconds per run and ratios
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import pyro
import pyro.distributions as pdist
import torch
from torch.distributions import Normal

sys.path.insert(0, str(Path(__file__).parent))
from _timing import median_times, parse_with_threads  # noqa: E402

import rimppl as rim  # noqa: E402
from rimppl.evaluation.lgssm import A, Q, R, kalman, lgssm  # noqa: E402  (model, exact filter)
from rimppl.interpreters.resampling import systematic  # noqa: E402

SQ, SR = math.sqrt(Q), math.sqrt(R)


# -- rimppl: the demo's program, with handlers written for speed ---------------------------------


def observe(c, p, o):
    return rim.Weighted(c, -0.5 * (o - c) ** 2 / R - 0.5 * math.log(2 * math.pi * R))


MACHINE = rim.Machine(
    lgssm,
    solve={
        "init": lambda x0: Normal(x0, 1.0, validate_args=False),
        "x": lambda x: Normal(A * x, SQ, validate_args=False),
    },
    reweight=observe,
)


# The same program with rim.Gaussian proposals: two numbers, no Distribution machinery.
GAUSSIAN = rim.Machine(
    lgssm,
    solve={"init": lambda x0: rim.Gaussian(x0, 1.0), "x": lambda x: rim.Gaussian(A * x, SQ)},
    reweight=observe,
)


# The same program with handlers that sample their own proposals (returning tensors): this
# isolates the interpreter's cost from torch.distributions' object construction.
SAMPLING = rim.Machine(
    lgssm,
    solve={
        "init": lambda x0: x0 + torch.randn_like(x0),
        "x": lambda x: A * x + SQ * torch.randn_like(x),
    },
    reweight=observe,
)


def run_rimppl(ys: torch.Tensor, k: int, machine: rim.Machine = MACHINE) -> torch.Tensor:
    return machine.run(rim.SMC(particles=k), torch.zeros(1), ys[None]).log_evidence[0]


# -- the hand-written bootstrap filter ----------------------------------------------------------
def run_hand(ys: torch.Tensor, k: int) -> torch.Tensor:
    x = torch.randn(k)
    log_w = torch.full((k,), -math.log(k))
    log_z = torch.zeros(())
    for t in range(ys.shape[0]):
        x = A * x + SQ * torch.randn(k)
        w = log_w - 0.5 * (ys[t] - x) ** 2 / R - 0.5 * math.log(2 * math.pi * R)
        lse = torch.logsumexp(w, 0)
        log_z = log_z + lse
        log_w = w - lse
        if torch.exp(-torch.logsumexp(2 * log_w, 0)) < 0.5 * k:
            x = x[systematic(log_w.exp()[None])[0]]
            log_w = torch.full((k,), -math.log(k))
    return log_z


# -- pyro.infer.SMCFilter -----------------------------------------------------------------------
class Model:
    def init(self, state, initial):
        state["x"] = pyro.sample("x_init", pdist.Normal(initial, 1.0))

    def step(self, state, y):
        state["x"] = pyro.sample("x", pdist.Normal(A * state["x"], SQ))
        pyro.sample("obs", pdist.Normal(state["x"], SR), obs=y)


class Guide:
    def init(self, state, initial):
        pyro.sample("x_init", pdist.Normal(initial, 1.0))

    def step(self, state, y):
        pyro.sample("x", pdist.Normal(A * state["x"], SQ))


def run_pyro(ys: torch.Tensor, k: int) -> None:
    smc = pyro.infer.SMCFilter(Model(), Guide(), num_particles=k, max_plate_nesting=0)
    smc.init(initial=torch.tensor(0.0))
    for y in ys:
        smc.step(y)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--particles", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-pyro", action="store_true", help="leave SMCFilter out (it is slow)")
    args = parse_with_threads(ap)
    torch.manual_seed(0)
    xs = [torch.randn(())]
    for _ in range(args.steps):
        xs.append(A * xs[-1] + SQ * torch.randn(()))
    ys = torch.stack(xs[1:]) + SR * torch.randn(args.steps)
    exact, _ = kalman(ys)
    print(f"LGSSM, {args.steps} steps; exact log Z (Kalman) = {exact:.3f}")
    print("median seconds per run; ratios against the hand-written filter")
    print(
        f"{'particles':>9} {'hand':>8} {'rim(Normal)':>11} {'rim(Gauss)':>10} "
        f"{'rim(tensor)':>11} {'SMCFilter':>9} | {'Normal/hand':>11} {'Gauss/hand':>10} "
        f"{'tensor/hand':>11} {'SMCF/Normal':>11} | {'logZ rim':>8} {'logZ Gauss':>10} "
        f"{'logZ hand':>9}"
    )
    for k in args.particles:
        contenders = {
            "hand": lambda k=k: run_hand(ys, k),
            "rim": lambda k=k: run_rimppl(ys, k),
            "rim_gauss": lambda k=k: run_rimppl(ys, k, GAUSSIAN),
            "rim_tensor": lambda k=k: run_rimppl(ys, k, SAMPLING),
        }
        if not args.no_pyro:
            contenders["pyro"] = lambda k=k: run_pyro(ys, k)
        try:
            t = median_times(contenders, repeats=args.repeats)
        except IndexError as err:  # SMCFilter's own resampler can index past K (float32 cdf)
            print(f"{k:>9} SMCFilter failed ({err}); timing without it")
            contenders.pop("pyro", None)
            t = median_times(contenders, repeats=args.repeats)
        t.setdefault("pyro", math.nan)
        lz_rim, lz_hand = run_rimppl(ys, k).item(), run_hand(ys, k).item()
        lz_gauss = run_rimppl(ys, k, GAUSSIAN).item()
        print(
            f"{k:>9} {t['hand']:>8.4f} {t['rim']:>11.4f} {t['rim_gauss']:>10.4f} "
            f"{t['rim_tensor']:>11.4f} {t['pyro']:>9.4f} | {t['rim'] / t['hand']:>11.2f} "
            f"{t['rim_gauss'] / t['hand']:>10.2f} {t['rim_tensor'] / t['hand']:>11.2f} "
            f"{t['pyro'] / t['rim']:>11.2f} | {lz_rim:>8.2f} {lz_gauss:>10.2f} {lz_hand:>9.2f}"
        )


if __name__ == "__main__":
    main()
