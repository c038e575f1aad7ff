"""The memory a batch of particles needs, and how many problems fit at once.

A particle is one row of the reasoner's state, y and z, each (P + L) x D values; running a
supervision step makes many such tensors per row (the network's activations, the noise, the
weights, SMC's resampled copies). benchmarks/particle_memory.py measures the peak resident
memory of ``run_particles`` on CPU per particle: 70 to 85 times one state for TRM and HRM
(``tiny``: expansion 2, D = 16..128), 105 for a RIMformer with k = 4. The factor below covers
those with a margin and grows with the MLP expansion and the lookback window.

>>> from rimppl.models.trm import TRMConfig
>>> from rimppl.training.reasoner import Reasoner
>>> r = Reasoner("trm", TRMConfig(vocab_size=6, seq_len=16, dim=16, layers=1, puzzle_emb_len=1,
...                               expansion=2.0))
>>> particle_bytes(r)                       # 96 x (1 + 16) x 16 x 4 bytes
104448
>>> problems_that_fit(particle_bytes(r) * 100, wanted=16, available=20 * 2**20)
1
"""

from __future__ import annotations

import torch

# Safety share of the free memory a batch may take (the rest: the process, the allocator).
BUDGET = 0.8


def particle_bytes(reasoner) -> int:
    """Estimated peak bytes per particle while ``run_particles`` runs ``reasoner``."""
    net = reasoner.config
    itemsize = next(reasoner.parameters()).element_size()
    factor = 64 + 16 * net.expansion + (8 * reasoner.k if reasoner.history else 0)
    return int(factor * (net.puzzle_emb_len + net.seq_len) * net.dim * itemsize)


def available_bytes(device: torch.device) -> int | None:
    """Free memory on ``device``: CUDA's free bytes, Linux's MemAvailable for the CPU, or
    None where it cannot be known (then nothing is checked)."""
    if device.type == "cuda":
        try:
            return int(torch.cuda.mem_get_info(device)[0])
        except (RuntimeError, AssertionError):
            return None
    if device.type == "cpu":
        try:
            with open("/proc/meminfo") as f:
                for line in f:
                    if line.startswith("MemAvailable:"):
                        return int(line.split()[1]) * 1024  # reported in kB
        except (OSError, ValueError, IndexError):
            return None
    return None


def problems_that_fit(per_problem: int, *, wanted: int, available: int | None) -> int:
    """How many of ``wanted`` problems (``per_problem`` bytes each) fit in the budget of
    ``available`` bytes: ``wanted`` when unknown, 0 when not even one does."""
    if available is None:
        return wanted
    return max(0, min(wanted, int(available * BUDGET) // max(per_problem, 1)))


def gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB"


__all__ = ["BUDGET", "available_bytes", "gib", "particle_bytes", "problems_that_fit"]
