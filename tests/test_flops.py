"""The FLOPs counted from a config equal torch.utils.flop_counter's count of a real step."""

from __future__ import annotations

from dataclasses import replace

import pytest
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.utils.flop_counter import FlopCounterMode

from rimppl.training.flops import step_flops
from rimppl.training.presets import PRESETS
from rimppl.training.trainer import Trainer


@pytest.mark.parametrize(
    "program,reweighter,mixer",
    [("trm", None, "mlp_t"), ("trm", None, "attention"), ("hrm", None, "mlp_t"),
     ("rima", "gated", "mlp_t"), ("rima", "gated_z", "attention"), ("rimformer", None, "mlp_t")],
)  # fmt: skip
def test_step_flops_equal_the_flop_counter_of_a_training_step(program, reweighter, mixer):
    cfg = replace(PRESETS.build("tiny"), program=program, reweighter=reweighter, mixer=mixer,
                  cycles=2, latent_steps=3, k=2, eval_every=0)  # fmt: skip
    tr = Trainer(cfg, None)
    tr.train_step()  # a second step: rows that did not halt keep their state
    # The math attention kernel: the counter does not see CPU flash attention's matmuls.
    with FlopCounterMode(display=False) as counter, sdpa_kernel(SDPBackend.MATH):
        tr.train_step()
    assert step_flops(tr.config, tr.meta) == counter.get_total_flops()
