"""bf16 end to end: what autocast may round (the networks) and what it must not (the heads'
logits, the log-weights and log-evidence, the losses, the checkpoint's master weights).

Every test forces bf16 (``bf16=on`` or an explicit autocast): a CPU without bf16 units
emulates it, slower but the same numbers, so these run on any machine.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F

from rimppl.models.proposals import LearnedScale
from rimppl.models.trm import TRM, TRMConfig

BF16 = dict(device_type="cpu", dtype=torch.bfloat16)
NET = TRMConfig(vocab_size=5, seq_len=16, dim=32, layers=1, heads=2, puzzle_emb_len=2,
                value_head=True)  # fmt: skip


def _loud_heads(trm: TRM, scale: float = 3.0, bias: float = -300.0) -> TRM:
    """Halting and value heads whose logits lie near -300: bf16 (8 bits of mantissa) rounds
    such a number by up to 1, fp32 by 2e-5."""
    with torch.no_grad():
        trm.q_head.weight.normal_(0, scale)
        trm.q_head.bias.fill_(bias)
        trm.value_head.weight.normal_(0, scale)
        trm.value_head.bias.fill_(bias)
    return trm


def test_halting_value_and_noise_scale_heads_compute_in_fp32_under_bf16_autocast():
    # Oracle: the heads' affine maps in float64 on the same (fp32) state.
    trm = _loud_heads(TRM(NET))
    y = torch.randn(6, NET.total_len, NET.dim)
    h = y[:, 0].double()
    q_ref = h @ trm.q_head.weight.double().T + trm.q_head.bias.double()
    v_ref = h @ trm.value_head.weight.double() + trm.value_head.bias.double()
    scale = LearnedScale(NET.dim)
    with torch.no_grad():
        scale.weight.normal_(0, 0.3)
        scale.bias.fill_(0.7)
    raw = h @ scale.weight.double() + scale.bias.double()
    s_ref = torch.exp(3.0 * torch.tanh(raw / 3.0))
    for grad in (False, True):  # the trainer's forward keeps the graph, evaluation does not
        with torch.set_grad_enabled(grad), torch.autocast(**BF16):
            q, v, s = trm.q_logits(y), trm.value_logits(y), scale(y)
        assert q.dtype == v.dtype == s.dtype == torch.float32
        torch.testing.assert_close(q.double(), q_ref, rtol=1e-6, atol=1e-4)
        torch.testing.assert_close(v.double(), v_ref, rtol=1e-6, atol=1e-4)
        torch.testing.assert_close(s.flatten().double(), s_ref, rtol=1e-5, atol=1e-6)


def _episode(weight: str, sup_steps: int = 4, particles: int = 8):
    """SMC over a small reasoner with loud heads under bf16 autocast, and every state its
    weighing head saw (a forward hook on the head: the oracle's input)."""
    from rimppl.evaluation.particles import ParticleConfig, episode_machine
    from rimppl.programs import PROGRAMS
    from rimppl.seeding import seeded
    from rimppl.tasks import TASKS
    from rimppl.training.reasoner import Reasoner

    task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=3)
    net = replace(NET, vocab_size=task.meta.vocab_size, seq_len=task.meta.seq_len)
    r = Reasoner("trm", net, cycles=1, steps=1).eval()
    _loud_heads(r.trm, scale=0.5, bias=-40.0)  # logits about -40 +- 10 each step
    head = r.trm.q_head if weight == "qhalt" else r.trm.value_head
    seen = []
    hook = head.register_forward_hook(lambda m, args, out: seen.append(args[0].detach()))
    cfg = ParticleConfig(particles=particles, weight=weight, form="potential", noise=0.3,
                         resample="never")  # fmt: skip
    split = task.test_split()
    with torch.no_grad(), seeded(0), torch.autocast(**BF16):
        x = r.trm.embed(split.inputs, split.puzzle_ids)
        y0, z0 = r.initial_carry(len(split))
        res = episode_machine(r, task, cfg, weighted_steps=sup_steps).run(
            cfg.interpreter(), x, y0, z0, split.inputs, inner=PROGRAMS.build("trm").program,
            sup_steps=sup_steps, cycles=1, steps=1,
        )  # fmt: skip
    hook.remove()
    h = torch.stack(seen).double()  # (S, b*K, D): the fp32 states, one call per step
    w, b = head.weight.double(), head.bias.double()
    logits = h @ w.T + b if weight == "qhalt" else h @ w + b
    logits = logits[..., 0] if weight == "qhalt" else logits
    total = F.logsigmoid(logits).sum(0).view(len(split), particles)  # sum over steps
    return res, total


def test_smc_log_weights_and_evidence_under_bf16_autocast_are_fp32_on_the_path_taken():
    # Oracle: the potentials of the states this run visited, in float64, summed over steps.
    # The networks ran in bf16 (so the path is bf16's), the weighing must not round: bf16
    # logits near -40 round by up to 0.125 a step, and that adds up over the steps.
    import math

    for weight in ("qhalt", "value"):
        res, total = _episode(weight)
        assert res.log_weights.dtype == res.log_evidence.dtype == torch.float32
        log_z = torch.logsumexp(total, -1) - math.log(total.shape[-1])
        torch.testing.assert_close(res.log_evidence.double(), log_z, rtol=0, atol=2e-4)
        norm = total - torch.logsumexp(total, -1, keepdim=True)
        torch.testing.assert_close(res.log_weights.double(), norm, rtol=0, atol=2e-4)


def _tiny(**kw):
    from rimppl.training.presets import PRESETS

    base = replace(PRESETS.build("tiny"), compile="off", device="cpu", eval_every=0,
                   checkpoint_every=0)  # fmt: skip
    return replace(base, **kw)


def _floats(tree, where=""):
    """(path, dtype) of every floating tensor in a nested state."""
    if isinstance(tree, torch.Tensor):
        return [(where, tree.dtype)] if tree.is_floating_point() else []
    if not isinstance(tree, (dict, list, tuple)):
        return []
    items = tree.items() if isinstance(tree, dict) else enumerate(tree)
    return [f for k, v in items for f in _floats(v, f"{where}.{k}")]


@pytest.mark.parametrize(
    "options",
    [dict(program="trm", value=True), dict(program="hrm", noise=0.3, noise_schedule="learned")],
    ids=["trm-value-ema", "hrm-learned-noise"],
)
def test_a_bf16_auto_run_resumes_in_bf16_exactly_wherever_it_resumes(tmp_path, monkeypatch,
                                                                       options):  # fmt: skip
    # Oracle: the same run without the interruption. The resumed session measures fp32
    # faster (another machine, or timing noise near the threshold): it must still continue
    # in the run's own precision, and its checkpoint holds fp32 master weights only.
    from rimppl.checkpoint import load_checkpoint
    from rimppl.training import trainer as trainer_module
    from rimppl.training.compiling import Decision

    measured = {"bf16": True}
    monkeypatch.setattr(trainer_module, "decide_bf16",
                        lambda *a, **k: Decision(measured["bf16"], "auto: measured"))  # fmt: skip
    cfg = _tiny(bf16="auto", **options)
    straight = trainer_module.Trainer(replace(cfg, train_steps=4), None)
    losses = [straight.train_step()["loss"] for _ in range(4)]
    first = trainer_module.Trainer(replace(cfg, train_steps=2), None)
    split = [first.train_step()["loss"] for _ in range(2)]
    path = first.save(tmp_path / "c.safetensors")
    state, _ = load_checkpoint(path)
    assert {d for _, d in _floats(state)} == {torch.float32} and state["bf16"] is True
    measured["bf16"] = False
    resumed = trainer_module.Trainer(replace(cfg, train_steps=4), None, resume=path)
    assert resumed.bf16.enabled and "kept from the checkpoint" in resumed.header()
    split += [resumed.train_step()["loss"] for _ in range(2)]
    assert split == losses
    for a, b in zip(straight.state_dict()["model"].values(), resumed.state_dict()["model"].values(),
                    strict=True):  # fmt: skip
        assert torch.equal(a, b)


def test_ranks_that_measure_bf16_differently_all_train_in_fp32(monkeypatch):
    from rimppl.training import trainer as trainer_module
    from rimppl.training.compiling import Decision

    monkeypatch.setattr(trainer_module, "decide_bf16", lambda *a, **k: Decision(True, "auto: x"))
    half = lambda t, ctx: torch.as_tensor(t, dtype=torch.float64) * 0 + 0.5  # noqa: E731
    monkeypatch.setattr(trainer_module.dist, "all_reduce_mean", half)
    tr = trainer_module.Trainer(_tiny(bf16="auto"), None)
    assert not tr.bf16.enabled and "50% of the ranks" in tr.bf16.reason
    on = trainer_module.Trainer(_tiny(bf16="on"), None)  # an explicit choice is obeyed
    assert on.bf16.enabled


def test_a_bf16_run_loads_and_evaluates_in_fp32_through_the_cli_and_load_trained(tmp_path):
    # Oracle: the plain fp32 unroll of the checkpoint's EMA weights; `rimppl eval` (which
    # never autocasts, on any machine) must report exactly it, and the weights are fp32.
    import json

    from rimppl.cli import main
    from rimppl.evaluation.unroll import evaluate
    from rimppl.training.trained import load_trained

    out = tmp_path / "run"
    sets = ["--set", "bf16=on", "compile=off", "train_steps=3", "eval_every=0"]
    assert main(["train", "--preset", "tiny", "--out", str(out), "--no-progress", *sets]) == 0
    assert main(["eval", "--checkpoint", str(out), "--no-progress", "--out",
                 str(tmp_path / "ev")]) == 0  # fmt: skip
    reported = json.loads((tmp_path / "ev" / "results.json").read_text())["results"]["ema"]
    trained = load_trained(out)
    model = trained.reasoner("ema")
    assert trained.checkpoint.state["bf16"] is True
    assert {p.dtype for p in model.state_dict().values() if p.is_floating_point()} == {
        torch.float32
    }
    sup = trained.config.test_time()[0]
    mine = evaluate(model, trained.task, trained.task.test_split(), sup_steps=sup)
    assert reported["exact"] == mine["exact"] and reported["cell"] == mine["cell"]
