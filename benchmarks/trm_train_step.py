"""One TRM training step (forward + backward + optimizer), rimppl vs plain PyTorch, side by side.

rimppl: the Reasoner (TRM program under Unroll, handlers bound by a Machine), the stablemax
deep-supervision loss, AdamATan2 for the network and SignSGD for the puzzle embedding. Plain:
the same step written as a PyTorch loop over the same modules (a copy with identical weights
and its own optimizers). The contenders alternate, ``--repeats`` times each after one warm-up
round, and the medians and their ratio are printed.

Defaults are the paper's Sudoku MLP-T (D=512, T=3, n=6, 21 net calls) at batch 64: on a 2-core
CPU about a minute per step, so the whole run is several minutes: run it once. ``--quick``
(T=1, n=1) measures the same overhead at a tenth of the cost.

    python benchmarks/trm_train_step.py --quick
    python benchmarks/trm_train_step.py                 # full size, minutes
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from _timing import median_times, parse_with_threads  # noqa: E402
from trm_equivalence import plain_trm_step  # noqa: E402

from rimppl.models.trm import SUDOKU_MLP_T  # noqa: E402
from rimppl.training.loss import deep_supervision_loss  # noqa: E402
from rimppl.training.reasoner import Reasoner  # noqa: E402
from rimppl.training.schedule import make_optimizers  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--cycles", type=int, default=3, help="T")
    parser.add_argument("--steps", type=int, default=6, help="n")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="T=1, n=1")
    args = parse_with_threads(parser)
    if args.quick:
        args.cycles, args.steps = 1, 1
    torch.manual_seed(0)
    ours = Reasoner("trm", SUDOKU_MLP_T, cycles=args.cycles, steps=args.steps)
    plain = copy.deepcopy(ours)  # same weights; its own optimizer state
    B, cfg = args.batch, SUDOKU_MLP_T
    tokens = torch.randint(1, cfg.vocab_size, (B, cfg.seq_len))
    labels = torch.randint(2, cfg.vocab_size, (B, cfg.seq_len))
    ids = torch.zeros(B, dtype=torch.long)

    def optimizers(model):
        opts = make_optimizers(model.network_parameters(), model.puzzle_embedding_parameters())
        for opt in opts:
            for group in opt.param_groups:
                group["lr"] = 1e-4
        return opts

    opts_ours, opts_plain = optimizers(ours), optimizers(plain)
    carry = {"ours": ours.initial_carry(B), "plain": plain.initial_carry(B)}

    def step(model, opts, forward, key):
        out = forward(*carry[key])
        loss = deep_supervision_loss(out[0], labels, out[1], B).loss
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        loss.backward()
        for opt in opts:
            opt.step()
        carry[key] = (out[2], out[3])

    def rimppl_step():
        step(ours, opts_ours, lambda y, z: ours(tokens, ids, y, z), "ours")

    def plain_step():
        fwd = lambda y, z: plain_trm_step(plain.trm, tokens, ids, y, z, args.cycles, args.steps)  # noqa: E731
        step(plain, opts_plain, fwd, "plain")

    times = median_times({"rimppl": rimppl_step, "plain": plain_step}, args.repeats, warmup=1)
    calls = args.cycles * (args.steps + 1)
    print(f"Sudoku MLP-T ({ours.trm.num_parameters():,} params), batch {B}, T={args.cycles}, "
          f"n={args.steps} ({calls} net calls), fp32, {torch.get_num_threads()} thread(s), "
          f"{args.repeats} interleaved repeats")  # fmt: skip
    for name, t in times.items():
        print(f"{name:>7}: {t:8.2f} s/step (median)")
    print(f"  ratio rimppl / plain = {times['rimppl'] / times['plain']:.3f}")


if __name__ == "__main__":
    main()
