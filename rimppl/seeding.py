"""Seeded blocks of torch's global generator, and the seeds of training's random streams.

:func:`seeded` runs a block with the global generator (CPU, and the given CUDA device) seeded,
and restores the caller's state afterwards, so a run is reproducible without disturbing
anybody else's random numbers. :func:`stream_seed` names one stream of a run by integers
(seed, optimizer step, purpose, rank, ...): two different keys give independent streams.

>>> import torch
>>> with seeded(stream_seed(0, 1, 2, 0)):
...     a = torch.randn(2)
>>> with seeded(stream_seed(0, 1, 2, 0)):
...     b = torch.randn(2)
>>> with seeded(stream_seed(0, 1, 2, 1)):
...     c = torch.randn(2)
>>> torch.equal(a, b), torch.equal(a, c)
(True, False)
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch


def stream_seed(*key: int) -> int:
    """A 63-bit seed for the stream named by the non-negative integers ``key``."""
    state = np.random.SeedSequence([int(k) for k in key]).generate_state(1, dtype=np.uint64)[0]
    return int(state % (2**63 - 1))


@contextmanager
def seeded(seed: int | None, device: torch.device | str = "cpu") -> Iterator[None]:
    """The global generator seeded with ``seed`` inside the block and restored after it.

    ``seed`` None leaves the generator as it is (the block draws from the caller's stream).
    On a CUDA ``device`` that device's generator is forked and seeded too.
    """
    device = torch.device(device)
    with torch.random.fork_rng(
        devices=[device] if device.type == "cuda" else [], enabled=seed is not None
    ):
        if seed is not None:
            torch.manual_seed(seed)
        yield
