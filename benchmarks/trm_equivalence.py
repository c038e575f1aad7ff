"""The TRM program under Unroll computes exactly what a hand-written TRM loop computes.

Same weights, same batch, one deep-supervision step (T-1 recursions without gradient, the last
one with), loss = stablemax CE + 0.5 halting BCE; prints the max abs difference of the logits,
the halting logits, the carried (y, z) and every parameter gradient. All must be 0.

    python benchmarks/trm_equivalence.py              # the paper's Sudoku MLP-T (5.0M), batch 2
    python benchmarks/trm_equivalence.py --small      # a small net, a second
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from _timing import parse_with_threads  # noqa: E402

from rimppl.models.trm import SUDOKU_MLP_T, TRMConfig  # noqa: E402
from rimppl.training.loss import deep_supervision_loss  # noqa: E402
from rimppl.training.reasoner import Reasoner  # noqa: E402


def plain_trm_step(trm, tokens, puzzle_ids, y, z, T, n):
    """TRM's supervision step written out in plain PyTorch (the reference's loop)."""
    x = trm.embed(tokens, puzzle_ids)
    with torch.no_grad():
        for _ in range(T - 1):
            for _ in range(n):
                z = trm.net(z, y + x)  # z = f(z + y + x)
            y = trm.net(y, z)  # y = f(y + z)
    for _ in range(n):
        z = trm.net(z, y + x)
    y = trm.net(y, z)
    q = trm.q_logits(y)
    return trm.logits(y), q[:, 0], y.detach(), z.detach(), q[:, 1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="D=64, seq 16 instead of the paper")
    parser.add_argument("--batch", type=int, default=2)
    parser.add_argument("--cycles", type=int, default=3, help="T")
    parser.add_argument("--steps", type=int, default=6, help="n")
    args = parse_with_threads(parser)
    net = TRMConfig(vocab_size=6, seq_len=16, dim=64, heads=4, puzzle_emb_len=1) if args.small \
        else SUDOKU_MLP_T  # fmt: skip
    torch.manual_seed(0)
    r = Reasoner("trm", net, cycles=args.cycles, steps=args.steps)
    with torch.no_grad():  # a non-zero puzzle embedding, so its gradient path is exercised
        r.trm.puzzle_emb.weight.normal_()
    B = args.batch
    tokens = torch.randint(1, net.vocab_size, (B, net.seq_len))
    labels = torch.randint(2, net.vocab_size, (B, net.seq_len))
    ids = torch.zeros(B, dtype=torch.long)
    y, z = r.initial_carry(B)

    def grads():
        return {k: p.grad.clone() for k, p in r.named_parameters() if p.grad is not None}

    r.zero_grad()
    ours = r(tokens, ids, y, z)
    deep_supervision_loss(ours.logits, labels, ours.q_halt, B).loss.backward()
    g_ours = grads()
    r.zero_grad()
    ref = plain_trm_step(r.trm, tokens, ids, y, z, args.cycles, args.steps)
    deep_supervision_loss(ref[0], labels, ref[1], B).loss.backward()
    g_ref = grads()
    assert g_ours.keys() == g_ref.keys()
    print(
        f"network: {'small' if args.small else 'paper Sudoku MLP-T'} "
        f"({r.trm.num_parameters():,} params), batch {B}, T={args.cycles}, n={args.steps}"
    )
    worst = 0.0
    for name, a, b in zip(("logits", "q_halt", "y", "z", "q_continue"), ours, ref, strict=True):
        d = (a - b).abs().max().item()
        worst = max(worst, d)
        print(f"max |diff| {name:<10} {d:.3g}")
    d = max((g_ours[k] - g_ref[k]).abs().max().item() for k in g_ours)
    worst = max(worst, d)
    print(f"max |diff| grads      {d:.3g}  over {len(g_ours)} parameter tensors")
    print("EXACT" if worst == 0.0 else "MISMATCH")
    sys.exit(0 if worst == 0.0 else 1)


if __name__ == "__main__":
    main()
