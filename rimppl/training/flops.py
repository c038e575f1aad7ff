"""Matmul FLOPs of one training step, counted from the config (the speed of light's numerator).

A training step is one supervision step of the whole batch: ``cycles`` recursions of
``steps`` latent updates and one solution update, each a network call (plus its Reweighter),
then the LM and halting heads; the calls in the gradient region (TRM, RIMA, RIMformer: the
last recursion; HRM: the last f_L and f_H calls) also run backward, which costs twice their
forward (the input and the weight gradients). HRM's Q-learning adds one more forward step
without gradient. Only matmuls count (linear layers and attention products, 2 m k n each);
norms, activations, the loss and the optimizer are memory-bound and left out, as
``torch.utils.flop_counter`` does. tests/test_flops.py checks the count against it.

>>> from rimppl.training.presets import PRESETS
>>> cfg = PRESETS.build("sudoku4-cpu")
>>> round(step_flops(cfg, cfg.build_task().meta) / 1e9, 3)                 # GFLOP per step
5.136
"""

from __future__ import annotations

from rimppl.models.layers import swiglu_width
from rimppl.programs import PROGRAMS
from rimppl.tasks import TaskMeta


def _swiglu(rows: int, dim: int, expansion: float) -> int:
    w = swiglu_width(dim, expansion)
    return 2 * rows * dim * 2 * w + 2 * rows * w * dim


def net_flops(net, batch: int) -> int:
    """Forward matmul FLOPs of one call of the network f (``net``: a TRMConfig)."""
    B, L, D = batch, net.total_len, net.dim
    if net.mixer == "mlp_t":
        mixer = _swiglu(B * D, L, net.expansion)  # across positions, per channel
    else:
        mixer = 2 * B * L * D * 3 * D + 2 * (2 * B * L * L * D) + 2 * B * L * D * D
    return net.layers * (mixer + _swiglu(B * L, D, net.expansion))


def reweight_flops(name: str, net, batch: int, window: int) -> int:
    """Forward matmul FLOPs of one reweight call; ``window``: values it weighs (lookback)."""
    N, D = batch * net.total_len, net.dim
    if name.startswith("gated"):
        return 2 * N * D * D
    if name == "lookback":
        t = 1 + window  # the candidate and the window's values
        attend = 2 * N * D * D + 2 * N * t * D * 2 * D + 2 * (2 * N * t * D) + 2 * N * D * D
        return attend + _swiglu(N, D, 4.0)
    return 0  # identity, ema, learnable: elementwise only


def step_flops(config, meta: TaskMeta, batch: int | None = None) -> int:
    """Matmul FLOPs (forward + backward) of one training step of ``config`` on ``meta``."""
    spec = PROGRAMS.build(config.program)
    net = config.net(meta)
    B = config.batch_size if batch is None else batch
    rw = config.reweighter or spec.reweighter
    sites = {"gated_z": "z", "gated_y": "y"}.get(rw, "zy")
    f = net_flops(net, B)
    calls = []  # (forward FLOPs, in the gradient region) of every call, in program order
    count = {"z": 0, "y": 0}
    one_step = spec.generator == "separate"  # HRM: the 1-step gradient
    for cycle in range(config.cycles):
        last = cycle == config.cycles - 1
        for s in range(config.latent_steps):
            count["z"] += 1
            r = reweight_flops(rw, net, B, min(count["z"], config.k)) if "z" in sites else 0
            calls.append((f + r, last and (not one_step or s == config.latent_steps - 1)))
        count["y"] += 1
        r = reweight_flops(rw, net, B, min(count["y"], config.k)) if "y" in sites else 0
        calls.append((f + r, last))
    heads = 2 * B * meta.seq_len * net.dim * net.vocab_size + 2 * B * net.dim * 2
    forward = sum(c for c, _ in calls) + heads
    backward = 2 * (sum(c for c, g in calls if g) + heads)
    extra = forward if config.q_learning else 0  # the Q target's no-grad step
    return forward + backward + extra


__all__ = ["net_flops", "reweight_flops", "step_flops"]
