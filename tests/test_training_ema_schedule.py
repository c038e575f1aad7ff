"""EMA of the weights (not the puzzle embedding) and the warmup schedule."""

import torch

from rimppl.models.trm import TRMConfig
from rimppl.training.ema import EMA
from rimppl.training.reasoner import Reasoner
from rimppl.training.schedule import WarmupConstant, make_optimizers, warmup_lr


def test_ema_averages_network_and_copies_puzzle_embedding():
    r = Reasoner("trm", TRMConfig(vocab_size=6, seq_len=4, dim=8, layers=1, puzzle_emb_len=1))
    emb = r.puzzle_embedding_parameters()
    ema = EMA(r, rate=0.9, skip=emb)
    before = {n: p.detach().clone() for n, p in r.named_parameters()}
    with torch.no_grad():
        for p in r.parameters():
            p.add_(1.0)
    ema.update(r)
    for name, p in ema.module.named_parameters():
        if name == "trm.puzzle_emb.weight":
            assert torch.equal(p, before[name] + 1.0)
        else:
            assert torch.allclose(p, before[name] + 0.1, atol=1e-6), name
    assert not any(p.requires_grad for p in ema.module.parameters())


def test_warmup_then_constant_for_both_optimizers():
    assert warmup_lr(1e-4, 1, 2000) == 1e-4 / 2000
    assert warmup_lr(1e-4, 2000, 2000) == 1e-4 == warmup_lr(1e-4, 10**6, 2000)
    net, emb = torch.nn.Linear(2, 2), torch.nn.Parameter(torch.zeros(1, 2))
    opts = make_optimizers(net.parameters(), [emb])
    sched = WarmupConstant(opts, [1e-3, 1e-2], warmup=4)
    seen = []
    for _ in range(6):
        sched.step()
        seen.append((opts[0].param_groups[0]["lr"], opts[1].param_groups[0]["lr"]))
    assert [round(a, 8) for a, _ in seen] == [2.5e-4, 5e-4, 7.5e-4, 1e-3, 1e-3, 1e-3]
    assert [round(b, 8) for _, b in seen] == [2.5e-3, 5e-3, 7.5e-3, 1e-2, 1e-2, 1e-2]
    again = WarmupConstant(opts, [1e-3, 1e-2], warmup=4)
    again.load_state_dict(sched.state_dict())
    assert again.last_step == 6


def test_adamw_option():
    net, emb = torch.nn.Linear(2, 2), torch.nn.Parameter(torch.zeros(1, 2))
    assert type(make_optimizers(net.parameters(), [emb], optimizer="adamw")[0]).__name__ == "AdamW"
