"""Interpreter overhead: Unroll of a small recursive program over a real nn.Module vs the
identical plain PyTorch loop, forward + backward, side by side in one run.

The program is TRM-shaped: `cycles` x (`steps` solve + reweight, then generate + reweight),
with a 2-layer post-norm MLP block as f and a gated-EMA Reweighter.

    python benchmarks/unroll_overhead.py      # prints median ms per iteration and the ratio
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).parent))
from _timing import median_times, parse_with_threads  # noqa: E402

import rimppl as rim  # noqa: E402


class Block(nn.Module):
    def __init__(self, d: int):
        super().__init__()
        self.up, self.down = nn.Linear(d, 4 * d), nn.Linear(4 * d, d)

    def forward(self, h):
        return nn.functional.rms_norm(h + self.down(nn.functional.silu(self.up(h))), h.shape[-1:])


class Net(nn.Module):
    def __init__(self, d: int, layers: int = 2):
        super().__init__()
        self.blocks = nn.ModuleList(Block(d) for _ in range(layers))

    def forward(self, h, injection):
        h = h + injection
        for block in self.blocks:
            h = block(h)
        return h


class GatedEMA(nn.Module):
    def __init__(self, d: int):
        super().__init__()
        self.gate = nn.Linear(d, d)

    def forward(self, candidate, previous):
        alpha = torch.sigmoid(self.gate(candidate))
        return alpha * candidate + (1 - alpha) * previous


@rim.program
def rim_loop(x, y, z, *, cycles, steps):
    for _ in range(cycles):
        for _ in range(steps):
            z = rim.reweight("z", rim.solve("z", z, x + y), z)
        y = rim.reweight("y", rim.generate("y", y, z), y)
    return y


def plain_loop(net, ema_z, ema_y, x, y, z, *, cycles, steps):
    for _ in range(cycles):
        for _ in range(steps):
            z = ema_z(net(z, x + y), z)
        y = ema_y(net(y, z), y)
    return y


def compare(d: int, batch: int, length: int, repeats: int) -> dict[str, float]:
    """Median seconds of one forward+backward, rimppl Machine vs the plain loop, same weights."""
    net, ema_z, ema_y = Net(d), GatedEMA(d), GatedEMA(d)
    machine = rim.Machine(rim_loop, solve=net, generate=net, reweight={"z": ema_z, "y": ema_y})
    x, y, z = (torch.randn(batch, length, d) for _ in range(3))

    def with_rim():
        machine(x, y, z, cycles=3, steps=6).square().mean().backward()

    def with_plain():
        plain_loop(net, ema_z, ema_y, x, y, z, cycles=3, steps=6).square().mean().backward()

    return median_times({"rim": with_rim, "plain": with_plain}, repeats=repeats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--length", type=int, default=81)
    ap.add_argument("--dims", type=int, nargs="+", default=[32, 128])
    ap.add_argument("--repeats", type=int, default=15)
    args = parse_with_threads(ap)
    torch.manual_seed(0)
    print(
        f"batch {args.batch}, length {args.length}, 3 cycles x 6 steps (21 net calls), "
        "forward + backward"
    )
    print(f"{'dim':>5} {'rimppl ms':>10} {'plain ms':>10} {'ratio':>7}")
    for d in args.dims:
        t = compare(d, args.batch, args.length, args.repeats)
        print(
            f"{d:>5} {1e3 * t['rim']:>10.2f} {1e3 * t['plain']:>10.2f} "
            f"{t['rim'] / t['plain']:>7.3f}"
        )


if __name__ == "__main__":
    main()
