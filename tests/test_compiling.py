"""Compiled programs: no graph breaks, the same numbers as eager, no recompiles after warm-up;
the compile = auto | on | off policy and old configs' booleans."""

from __future__ import annotations

import functools
import json
from dataclasses import replace

import pytest
import torch

from rimppl.models.reweighters import REWEIGHTERS
from rimppl.models.trm import TRMConfig
from rimppl.training import trainer as trainer_module
from rimppl.training.compiling import (
    AUTO_MIN_STEPS,
    compile_reasoner,
    compile_targets,
    decide_compile,
    parse_choice,
)
from rimppl.training.config import ConfigError, TrainConfig, apply_overrides
from rimppl.training.presets import PRESETS
from rimppl.training.reasoner import Reasoner

NET = TRMConfig(vocab_size=5, seq_len=4, dim=8, heads=2, layers=1, puzzle_emb_len=1)
PROGRAMS = [("trm", None), ("hrm", None), ("rimformer", None)] + [
    ("rima", name) for name in REWEIGHTERS.names() if name != "lookback"
]


def _step(model, tokens, ids, y, z, reset):
    """One supervision step's outputs and the gradients of a loss on them."""
    model.zero_grad(set_to_none=True)
    out = model(tokens, ids, y, z, reset)
    (out.logits.square().mean() + out.q_halt.sum()).backward()
    grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
    return out, grads


def replace_steps(model, cycles=1, steps=1):
    model.cycles, model.steps = cycles, steps  # one grad-mode call of each target
    return model


def _pair(program, reweighter, net=NET):
    models = []
    for _ in range(2):
        torch.manual_seed(0)
        models.append(Reasoner(program, net, cycles=2, steps=2, reweighter=reweighter))
    return models


@pytest.mark.parametrize("program,reweighter", PROGRAMS)
def test_every_program_compiles_without_graph_breaks_and_agrees_with_eager(program, reweighter):
    # fullgraph=True turns any graph break in a compiled module into an error; aot_eager
    # traces forward and backward exactly as inductor's front end does, without code generation
    eager, compiled = _pair(program, reweighter)
    count = compile_reasoner(compiled, backend="aot_eager", fullgraph=True)
    assert "trm.net" in count.modules and "trm.q_head" in count.modules
    if program == "hrm":
        assert "net_h" in count.modules
    if reweighter not in (None, "identity") or program == "rimformer":
        assert any(m.startswith("machine.reweight_handlers") for m in count.modules)
    gen = torch.Generator().manual_seed(1)
    tokens = torch.randint(1, 5, (3, 4), generator=gen)
    ids = torch.zeros(3, dtype=torch.long)
    y, z = eager.initial_carry(3)
    y, z = y + torch.randn(y.shape, generator=gen), z + torch.randn(z.shape, generator=gen)
    reset = torch.tensor([True, False, True])
    for _ in range(2):  # the second step reuses the graphs of the first
        a, ga = _step(eager, tokens, ids, y, z, reset)
        b, gb = _step(compiled, tokens, ids, y, z, reset)
        for u, v in zip(a, b, strict=True):
            torch.testing.assert_close(u, v)
        assert ga.keys() == gb.keys() and ga
        for name in ga:
            torch.testing.assert_close(ga[name], gb[name], msg=name)
        graphs = count.graphs
        y, z = a.y, a.z
    assert graphs == count.graphs > 0  # nothing recompiled on the second step


def test_inductor_step_agrees_with_eager_to_float_tolerance():
    # the smallest program that reaches every kind of target (f, a Reweighter, both heads)
    eager, compiled = [replace_steps(m) for m in _pair("rima", "gated_z")]
    count = compile_reasoner(compiled)  # inductor: generated C++ kernels
    # on a CPU the wrapper around them is C++ too (the numbers below are checked under it)
    assert count.options == {"cpp_wrapper": True}
    assert compile_reasoner(_pair("trm", None)[0], backend="aot_eager").options == {}
    tokens = torch.randint(1, 5, (2, 4), generator=torch.Generator().manual_seed(2))
    ids = torch.zeros(2, dtype=torch.long)
    y, z = eager.initial_carry(2)
    reset = torch.ones(2, dtype=torch.bool)
    a, ga = _step(eager, tokens, ids, y, z, reset)
    b, gb = _step(compiled, tokens, ids, y, z, reset)
    assert count.graphs > 0
    for u, v in zip(a, b, strict=True):
        torch.testing.assert_close(u, v, rtol=1e-4, atol=1e-5)
    for name in ga:
        torch.testing.assert_close(ga[name], gb[name], rtol=1e-4, atol=1e-5, msg=name)


def test_compile_targets_are_the_modules_a_program_calls():
    model = Reasoner("hrm", NET, cycles=1, steps=1)
    targets = compile_targets(model)
    assert set(targets) == {"trm.net", "net_h", "trm.lm_head", "trm.q_head"}
    assert targets["net_h"] is model.net_h


@pytest.mark.parametrize("program", ["trm", "hrm"])
def test_a_compiled_training_run_matches_eager_and_recompiles_nothing_after_warm_up(
    program, monkeypatch
):
    # ACT refills halted rows (max_sup_steps=3) with torch.where, so shapes never change;
    # after the first steps and the first evaluation (the EMA copy), no graph is compiled
    fast = functools.partial(compile_reasoner, backend="aot_eager")
    monkeypatch.setattr(trainer_module, "compile_reasoner", fast)
    # bf16 pinned off: under auto each trainer times bf16 on its own, and one that picked it
    # differs from the other by ~2e-4 in the loss (CI failed so), which is not compiling's doing
    cfg = replace(PRESETS.build("tiny"), program=program, train_steps=6, eval_every=0,
                  checkpoint_every=0, bf16="off")  # fmt: skip
    runs = {c: trainer_module.Trainer(replace(cfg, compile=c), None) for c in ("off", "on")}
    assert runs["off"].compiled == [] and len(runs["on"].compiled) == 2  # model and EMA
    records = {c: [] for c in runs}
    for step in range(cfg.train_steps):
        for c, tr in runs.items():
            records[c].append(tr.train_step())
            if step in (1, 4):
                records[c].append(tr.evaluate())
        if step == 1:
            warm = runs["on"].compiled_graphs()
        if step >= 1:
            assert runs["on"].compiled_graphs() == warm, f"recompiled at step {step + 1}"
    assert sum(r["halted"] for r in records["on"] if "halted" in r) > 0  # rows did halt
    for a, b in zip(records["off"], records["on"], strict=True):
        assert a.keys() == b.keys()
        for k in a:
            if isinstance(a[k], float):
                assert a[k] == pytest.approx(b[k], rel=1e-4, abs=1e-6), k


def test_auto_compiles_long_runs_only_and_on_off_are_obeyed():
    cpu = torch.device("cpu")
    assert not decide_compile("auto", steps=AUTO_MIN_STEPS - 1, device=cpu).enabled
    assert decide_compile("auto", steps=AUTO_MIN_STEPS, device=cpu).enabled
    assert decide_compile("auto", steps=1, device=torch.device("cuda")).enabled
    assert decide_compile("on", steps=1, device=cpu).enabled
    assert not decide_compile("off", steps=10**9, device=cpu).enabled


def test_a_resumed_run_decides_on_the_steps_it_still_has_to_run(tmp_path):
    cfg = replace(PRESETS.build("tiny"), train_steps=2, eval_every=0, checkpoint_every=0)
    trainer_module.Trainer(cfg, tmp_path).fit()
    resumed = replace(cfg, train_steps=2 + AUTO_MIN_STEPS - 1)
    tr = trainer_module.Trainer(resumed, None, resume=tmp_path / trainer_module.CHECKPOINT_NAME)
    assert tr.step == 2 and not tr.compile.enabled
    assert f"{AUTO_MIN_STEPS - 1} steps < {AUTO_MIN_STEPS}" in tr.header()


def test_the_presets_use_auto_and_the_header_says_what_it_chose():
    for name in PRESETS.names():
        assert PRESETS.build(name).compile == "auto", name
    tr = trainer_module.Trainer(PRESETS.build("tiny"), None)
    assert "off (auto: 6 steps < " in tr.header()  # the compile row: the decision and why
    assert "bf16 " in tr.header()


def test_old_configs_with_a_boolean_compile_still_load():
    for old, new in ((False, "off"), (True, "on")):
        d = json.loads(TrainConfig().to_json())
        d["compile"] = old
        assert TrainConfig.from_dict(d).compile == new
    assert parse_choice("true") == "on" and parse_choice("OFF") == "off"


def test_an_unknown_compile_choice_fails_naming_the_key():
    cfg = apply_overrides(TrainConfig(), ["compile=sometimes"])
    with pytest.raises(ConfigError, match=r"compile: 'sometimes' is not one of auto, on, off"):
        cfg.validate()


def test_rimppl_eval_compiled_gives_the_eager_results_under_unroll_and_smc(
    tmp_path, monkeypatch, capsys
):
    from rimppl.cli import main
    from rimppl.training import compiling

    calls = []

    def fast(model, **kw):
        calls.append(compile_reasoner(model, backend="aot_eager"))
        return calls[-1]

    monkeypatch.setattr(compiling, "compile_reasoner", fast)
    run = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--out", str(run), "--set", "train_steps=2",
                 "eval_every=0", "checkpoint_every=0"]) == 0  # fmt: skip
    ckpt = str(run / "checkpoint.safetensors")
    results = {}
    for interp in ("unroll", "smc"):
        for choice in ("off", "on"):
            out = tmp_path / f"{interp}-{choice}"
            extra = ["--particles", "2", "--weight", "qhalt"] if interp == "smc" else []
            assert main(["eval", "--checkpoint", ckpt, "--compile", choice, "--out", str(out),
                         "--no-progress", "--interpreter", interp, *extra]) == 0  # fmt: skip
            assert f"compile {choice} (compile={choice})" in capsys.readouterr().out
            results[interp, choice] = json.loads((out / "results.json").read_text())["results"]
        assert results[interp, "off"] == results[interp, "on"]  # scores: counts of cells
    assert len(calls) == 2 and all(c.graphs > 0 for c in calls)  # compiled code ran
