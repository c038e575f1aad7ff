"""``bf16 = auto | on | off``: autocast to bf16 only where the hardware computes it fast.

The right choice depends on the processor: a CPU with bf16 matrix units (AVX512-BF16 or AMX)
can run a step several times faster in bf16, one without them emulates bf16 and runs 4-10x
slower (measured on this project's CPU machines; see benchmarks/preset_throughput.py). So
``auto`` decides by measurement:

- CUDA: bf16 where the device supports it (``torch.cuda.is_bf16_supported``), as the
  reference TRM does;
- CPU without AVX512-BF16 or AMX: fp32, without timing anything (no bf16 units to find);
- CPU with them: time a short matmul of the run's shape (rows x dim x SwiGLU width) in both
  precisions (once per shape per process: :func:`matmul_seconds`) and pick bf16 only if it is
  at least ``MIN_SPEEDUP`` faster.

The decision and its reason go into the run's header.

>>> import torch
>>> d = decide_bf16("auto", torch.device("cpu"), features={})
>>> d.enabled, d.reason
(False, 'auto: this CPU has no bf16 matrix units (AVX512-BF16, AMX): fp32')
>>> decide_bf16("on", torch.device("cpu")).enabled
True
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import torch

from rimppl.training.compiling import Decision, parse_choice

MIN_SPEEDUP = 1.2  # bf16 must beat fp32 by this much: below it, fp32's accuracy is free
_MAX_ROWS = 4096  # the timed matmul's rows: enough to reach the units' rate, a few ms
_SAMPLE_S = 0.002  # a timed sample lasts at least this long (small shapes: a loop of calls)
_MAX_CALLS = 2000


def cpu_bf16_features() -> dict[str, bool]:
    """Which bf16 matrix units torch sees on this CPU."""
    cpu = torch.cpu
    probe = {"avx512_bf16": "_is_avx512_bf16_supported", "amx": "_is_amx_tile_supported"}
    return {k: bool(getattr(cpu, fn, lambda: False)()) for k, fn in probe.items()}


def matmul_seconds(shape: tuple[int, int, int], dtype: torch.dtype, repeats: int = 3) -> float:
    """Seconds per (m, k) @ (k, n) matmul in ``dtype`` on the CPU: the fastest of ``repeats``
    samples, each a loop of calls lasting at least ``_SAMPLE_S`` (after a warm-up).

    A single call of a small run's shape takes microseconds, so one call per sample measured
    the clock and the scheduler: at 128 x 16 x 256 the bf16/fp32 ratio ranged 0.45-1.01x
    between calls, and a run's bf16=auto could flip with it. The minimum over samples is the
    estimate least moved by other work on the machine.
    """
    m, k, n = shape
    a, b = torch.randn(min(m, _MAX_ROWS), k, dtype=dtype), torch.randn(k, n, dtype=dtype)
    t0 = time.perf_counter()
    a @ b
    once = time.perf_counter() - t0
    calls = max(1, min(_MAX_CALLS, math.ceil(_SAMPLE_S / max(once, 1e-9))))
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            a @ b
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def decide_bf16(
    choice: Any,
    device: torch.device,
    *,
    shape: tuple[int, int, int] = (4096, 512, 1536),
    features: dict[str, bool] | None = None,
    timer: Callable[[tuple[int, int, int], torch.dtype], float] = matmul_seconds,
) -> Decision:
    """The bf16 policy; ``shape`` (rows, dim, width) is the run's typical matmul.

    ``features`` and ``timer`` replace the CPU probe and the matmul clock (tests).

    >>> clock = lambda shape, dtype: 1.0 if dtype == torch.float32 else 0.25
    >>> decide_bf16("auto", torch.device("cpu"), features={"amx": True}, timer=clock).reason
    'auto: bf16 matmul 4.00x faster than fp32 at 4096x512x1536 (amx)'
    """
    choice = parse_choice(choice, "bf16")
    if choice != "auto":
        return Decision(choice == "on", f"bf16={choice}")
    if device.type == "cuda":
        ok = torch.cuda.is_bf16_supported()
        return Decision(ok, "auto: CUDA " + ("supports bf16" if ok else "without bf16: fp32"))
    if device.type != "cpu":
        return Decision(False, f"auto: fp32 on {device.type}")
    features = cpu_bf16_features() if features is None else features
    units = [k for k, v in features.items() if v]
    if not units:
        return Decision(False, "auto: this CPU has no bf16 matrix units (AVX512-BF16, AMX): fp32")
    speedup = _speedup(shape, timer)
    where = "x".join(map(str, shape))
    if speedup >= MIN_SPEEDUP:
        reason = f"auto: bf16 matmul {speedup:.2f}x faster than fp32 at {where}"
        return Decision(True, f"{reason} ({', '.join(units)})")
    return Decision(False, f"auto: bf16 matmul only {speedup:.2f}x fp32's speed at {where} "
                           f"(< {MIN_SPEEDUP}): fp32")  # fmt: skip


# The speedup measured per shape in this process: two runs of one shape in one process (a
# resumed and an uninterrupted run, compiled and eager) get one decision, not two timings'
# noise; a test's own timer is never cached.
_MEASURED: dict[tuple[int, int, int], float] = {}


def _speedup(shape: tuple[int, int, int], timer: Callable) -> float:
    cached = timer is matmul_seconds
    if cached and shape in _MEASURED:
        return _MEASURED[shape]
    speedup = timer(shape, torch.float32) / max(timer(shape, torch.bfloat16), 1e-12)
    if cached:
        _MEASURED[shape] = speedup
    return speedup


__all__ = ["MIN_SPEEDUP", "cpu_bf16_features", "decide_bf16", "matmul_seconds"]
