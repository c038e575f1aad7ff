"""Learning rates: linear warmup, then constant; and the two optimizers of a Reasoner.

TRM trains the network with AdamATan2 (betas 0.9, 0.95, decoupled weight decay) and the puzzle
embedding with SignSGD (decoupled decay), both warmed up linearly over ``warmup`` steps from
lr/warmup at step 1 to lr at step ``warmup``, then held constant (the reference's cosine
schedule with min ratio 1). AdamW is offered as an alternative for the network.

>>> [round(warmup_lr(1e-3, step, warmup=4), 6) for step in (1, 2, 4, 9)]
[0.00025, 0.0005, 0.001, 0.001]
"""

from __future__ import annotations

import torch

from rimppl.training.optim import AdamATan2, SignSGD

OPTIMIZERS = ("adam_atan2", "adamw")


def warmup_lr(base_lr: float, step: int, warmup: int) -> float:
    """The lr of optimizer step ``step`` (1-based): base * min(1, step / warmup)."""
    if warmup <= 0:
        return base_lr
    return base_lr * min(1.0, step / warmup)


class WarmupConstant:
    """Sets each optimizer's lr for the coming step; ``base_lrs`` one per optimizer.

    >>> p = torch.nn.Parameter(torch.zeros(1))
    >>> opt = torch.optim.SGD([p], lr=0.0)
    >>> sched = WarmupConstant([opt], [0.1], warmup=2)
    >>> sched.step(); opt.param_groups[0]["lr"]
    0.05
    """

    def __init__(self, optimizers, base_lrs, warmup: int):
        if len(optimizers) != len(base_lrs):
            raise ValueError("give one base lr per optimizer")
        self.optimizers, self.base_lrs, self.warmup = list(optimizers), list(base_lrs), warmup
        self.last_step = 0  # optimizer steps taken so far

    def step(self) -> None:
        """Call before each optimizer step."""
        self.last_step += 1
        for opt, base in zip(self.optimizers, self.base_lrs, strict=True):
            for group in opt.param_groups:
                group["lr"] = warmup_lr(base, self.last_step, self.warmup)

    def state_dict(self) -> dict[str, int]:
        return {"last_step": self.last_step}

    def load_state_dict(self, state: dict) -> None:
        self.last_step = int(state["last_step"])


def make_optimizers(
    network_params,
    embedding_params,
    *,
    optimizer: str = "adam_atan2",
    lr: float = 1e-4,
    weight_decay: float = 1.0,
    betas: tuple[float, float] = (0.9, 0.95),
    emb_lr: float = 1e-4,
    emb_weight_decay: float = 1.0,
) -> list[torch.optim.Optimizer]:
    """[network optimizer, puzzle-embedding SignSGD], both starting at lr 0 (warmup sets it).

    >>> net, emb = torch.nn.Linear(2, 2), torch.nn.Parameter(torch.zeros(1, 2))
    >>> [type(o).__name__ for o in make_optimizers(net.parameters(), [emb])]
    ['AdamATan2', 'SignSGD']
    """
    if optimizer == "adam_atan2":
        net_opt = AdamATan2(network_params, lr=0.0, betas=betas, weight_decay=weight_decay)
    elif optimizer == "adamw":
        net_opt = torch.optim.AdamW(network_params, lr=0.0, betas=betas, weight_decay=weight_decay)
    else:
        raise ValueError(f"unknown optimizer {optimizer!r}; choose one of {OPTIMIZERS}")
    return [net_opt, SignSGD(embedding_params, lr=0.0, weight_decay=emb_weight_decay)]
