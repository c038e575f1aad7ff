"""bf16 = auto | on | off: auto picks bf16 only where the hardware computes it fast."""

from __future__ import annotations

import pytest
import torch

from rimppl.training.config import ConfigError
from rimppl.training.precision import MIN_SPEEDUP, cpu_bf16_features, decide_bf16, matmul_seconds

CPU = torch.device("cpu")


def _clock(fp32: float, bf16: float):
    seen = []

    def timer(shape, dtype):
        seen.append((shape, dtype))
        return fp32 if dtype == torch.float32 else bf16

    return timer, seen


def test_a_cpu_without_bf16_units_runs_fp32_without_timing_anything():
    timer, seen = _clock(1.0, 0.1)
    d = decide_bf16("auto", CPU, features={"avx512_bf16": False, "amx": False}, timer=timer)
    assert not d.enabled and "no bf16 matrix units" in d.reason and seen == []


def test_with_bf16_units_the_timed_matmul_of_the_runs_shape_decides():
    shape = (1088, 64, 256)
    fast, seen = _clock(1.0, 1.0 / (MIN_SPEEDUP + 0.5))
    d = decide_bf16("auto", CPU, shape=shape, features={"amx": True}, timer=fast)
    assert d.enabled and {s for s, _ in seen} == {shape} and "amx" in d.reason
    slow, _ = _clock(1.0, 1.0 / (MIN_SPEEDUP - 0.1))
    d = decide_bf16("auto", CPU, shape=shape, features={"avx512_bf16": True}, timer=slow)
    assert not d.enabled and "fp32" in d.reason


def test_on_this_machine_auto_picks_fp32_unless_bf16_is_measured_faster():
    # The oracle: timing both precisions directly on a run-sized matmul.
    d = decide_bf16("auto", CPU, shape=(1024, 64, 256))
    if not any(cpu_bf16_features().values()):
        assert not d.enabled
    else:
        shape = (1024, 64, 256)
        fast = matmul_seconds(shape, torch.float32) > 2 * matmul_seconds(shape, torch.bfloat16)
        slow = matmul_seconds(shape, torch.bfloat16) > 2 * matmul_seconds(shape, torch.float32)
        assert not (fast and not d.enabled) and not (slow and d.enabled)


def test_a_shape_is_timed_once_per_process_so_two_runs_of_it_agree(monkeypatch):
    # Two trainers of one shape in one process (resumed vs uninterrupted, compiled vs eager)
    # timed separately could land on either side of MIN_SPEEDUP and differ in precision.
    import time as real_time

    from rimppl.training import precision

    reads = []

    class Clock:
        @staticmethod
        def perf_counter():
            reads.append(1)
            return real_time.perf_counter()

    monkeypatch.setattr(precision, "time", Clock)
    monkeypatch.setattr(precision, "_MEASURED", {})
    units = {"avx512_bf16": True}
    first = decide_bf16("auto", CPU, shape=(64, 8, 32), features=units)
    timed = len(reads)
    assert timed > 0
    assert decide_bf16("auto", CPU, shape=(64, 8, 32), features=units) == first
    assert len(reads) == timed  # not timed again
    decide_bf16("auto", CPU, shape=(64, 8, 48), features=units)
    assert len(reads) > timed  # another shape is


def test_a_small_matmul_is_timed_over_a_loop_not_one_call():
    # one call of a small shape lasts microseconds: a sample loops until _SAMPLE_S has passed
    from torch.overrides import TorchFunctionMode

    from rimppl.training import precision

    calls = []

    class Count(TorchFunctionMode):
        def __torch_function__(self, func, types, args=(), kwargs=None):
            if "matmul" in getattr(func, "__name__", ""):
                calls.append(1)
            return func(*args, **(kwargs or {}))

    with Count():
        per_call = matmul_seconds((16, 8, 8), torch.float32, repeats=2)
    assert len(calls) > 20 and 0 < per_call < precision._SAMPLE_S


def test_on_and_off_are_obeyed_and_an_unknown_choice_names_the_key():
    assert decide_bf16("on", CPU).enabled and not decide_bf16("off", CPU).enabled
    assert decide_bf16("true", CPU).enabled  # the older spellings stay valid
    with pytest.raises(ConfigError, match="bf16='half'"):
        decide_bf16("half", CPU)


def test_the_trainer_autocasts_by_the_decision_and_says_it_in_the_header():
    from rimppl.training import trainer as trainer_module
    from rimppl.training.presets import PRESETS

    tr = trainer_module.Trainer(PRESETS.build("tiny"), None)
    assert f"bf16 {tr.bf16}" in tr.header()
    with tr.autocast():
        assert torch.is_autocast_enabled("cpu") == tr.bf16.enabled
