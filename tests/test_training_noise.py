"""Training as a stochastic program: noise is an interpreter choice (Unroll(draw=True)) on the
same trainer, scale 0 is today's computation bit for bit, and the value head trains apart."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

import rimppl as rim
from rimppl.checkpoint import load_checkpoint, save_checkpoint
from rimppl.training.config import ConfigError, TrainConfig, apply_overrides
from rimppl.training.presets import PRESETS
from rimppl.training.trained import FORMAT, load_trained
from rimppl.training.trainer import Trainer

RECORDED = Path(__file__).parent / "recorded" / "tiny_unchanged.json"
# the config keys rimppl-train-4 added (a rimppl-train-3 checkpoint has none of them)
_NEW_KEYS = ("noise", "noise_on", "init_noise", "init_on", "noise_schedule", "noise_end", "value")


def _tiny(**changes) -> TrainConfig:
    base = replace(PRESETS.build("tiny"), compile="off", bf16="off", device="cpu")
    return replace(base, **changes)


def _digest(state: dict, skip: tuple[str, ...] = ()) -> str:
    h = hashlib.sha256()
    for k, v in sorted(state.items()):
        if any(s in k for s in skip):
            continue
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _steps(trainer: Trainer, n: int) -> list[dict]:
    return [trainer.train_step() for _ in range(n)]


def test_noise_zero_computes_exactly_the_recorded_run_of_the_code_before_noise():
    """The oracle is a run recorded on the unchanged code (same torch, same CPU kind): the same
    losses and the same weights, bit for bit, with every new field at its default."""
    rec = json.loads(RECORDED.read_text())
    if rec["torch"] != torch.__version__:
        pytest.skip(f"recorded with torch {rec['torch']}, this is {torch.__version__}")
    config = TrainConfig.from_dict(rec["config"])
    assert config.noise == 0 and not config.value and config.noise_schedule == "fixed"
    trainer = Trainer(config)
    assert trainer.draw is None  # no interpreter: the plain deterministic call
    losses = [r["loss"] for r in _steps(trainer, rec["steps"])]
    # another CPU of the same kind may pick other float kernels (the CI machine is not this
    # one): the losses must agree closely everywhere, and the weights bit for bit where the
    # losses did (the same kernels)
    assert losses == pytest.approx(rec["losses"], rel=1e-5, abs=1e-7)
    if losses == rec["losses"]:
        assert _digest(trainer.model.state_dict()) == rec["weights_sha256"]


def test_a_value_head_leaves_the_reasoners_own_training_bit_identical():
    plain, valued = Trainer(_tiny()), Trainer(_tiny(value=True))
    a, b = _steps(plain, 7), _steps(valued, 7)
    assert [r["loss"] for r in a] == [r["loss"] for r in b]
    assert _digest(plain.model.state_dict()) == _digest(
        valued.model.state_dict(), skip=("value_head",)
    )
    # the head itself learned: rows halted at step 3 (N_sup), trained at step 4 and 7
    assert b[3]["value_loss"] > 0 and b[6]["value_loss"] > 0
    assert valued.model.trm.value_head.weight.abs().sum() > 0


def test_the_value_target_is_the_final_correctness_of_each_rows_trajectory():
    """Independent oracle: BCE of the head's logits on the kept steps against the correctness
    computed from the last step's logits, recomputed here by hand."""
    trainer = Trainer(_tiny(value=True))
    _steps(trainer, 3)  # every row ran N_sup = 3 steps and halted
    carry = trainer.carry
    assert carry.halted.all() and (carry.steps == 3).all()
    memory = trainer.value_memory  # (B, S, D): y[:, 0] of each of the 3 steps
    logits = memory @ trainer.model.trm.value_head.weight + trainer.model.trm.value_head.bias
    target = trainer.value_correct.float()[:, None].expand_as(logits)
    want = torch.nn.functional.binary_cross_entropy(torch.sigmoid(logits), target)
    got = trainer._value_loss()  # mean over the 3 steps, summed over rows / batch
    assert torch.allclose(got, want, atol=1e-6)


def test_noise_is_drawn_reparameterised_and_reproducibly():
    plain = [r["loss"] for r in _steps(Trainer(_tiny()), 3)]
    noisy = Trainer(_tiny(noise=0.5))
    assert isinstance(noisy.draw, rim.Unroll) and noisy.draw.draw
    first = [r["loss"] for r in _steps(noisy, 3)]
    again = [r["loss"] for r in _steps(Trainer(_tiny(noise=0.5)), 3)]
    assert first == again  # seeded: the same draws
    assert first[1:] != plain[1:]  # the noise acts (step 1's rows start from y0, z0 alike)


def test_gradients_flow_through_the_draw_into_a_learned_scale():
    trainer = Trainer(_tiny(noise=0.5, noise_schedule="learned"))
    head = trainer.model.noise_head
    assert head is not None and head.weight.abs().sum() == 0
    record = _steps(trainer, 2)[-1]
    assert head.weight.abs().sum() > 0  # moved by the loss through loc + sigma * eps
    assert 0 < record["noise_scale"] < 20


def test_init_noise_alone_draws_and_the_eval_stays_deterministic():
    trainer = Trainer(_tiny(init_noise=0.5))
    assert trainer.draw is not None
    losses = [r["loss"] for r in _steps(trainer, 2)]
    assert losses[0] != _steps(Trainer(_tiny()), 1)[0]["loss"]  # new rows start noisy
    assert trainer.evaluate() == trainer.evaluate()  # no interpreter at evaluation: the mean


def test_annealed_noise_goes_linearly_from_noise_to_noise_end():
    config = _tiny(noise=0.4, noise_schedule="anneal", noise_end=0.1, train_steps=4)
    assert [round(config.noise * config.noise_factor(s), 6) for s in (1, 2, 3, 4)] == [
        0.4,
        0.3,
        0.2,
        0.1,
    ]
    records = _steps(Trainer(config), 4)
    assert [round(r["noise"], 6) for r in records] == [0.4, 0.3, 0.2, 0.1]


@pytest.mark.parametrize(
    "sets, word",
    [
        (["noise_schedule=anneal"], "noise_schedule"),
        (["noise=0.4", "noise_schedule=anneal", "train_steps=1"], "train_steps=1 is one step"),
        (["noise_schedule=learned"], "noise_schedule"),
        (["noise=0.3", "noise_end=0.1"], "noise_end"),
        (["noise=-1"], "noise"),
        (["noise_on=everywhere"], "noise_on"),
        (["noise_on=latent"], "noise_on"),  # no noise to place
        (["init_on=solution"], "init_on"),  # no init_noise to place
        (["noise=0.3", "init_on=both"], "init_on"),
    ],
)
def test_noise_settings_that_cannot_act_are_refused_by_name(sets, word):
    with pytest.raises(ConfigError, match=word):
        apply_overrides(_tiny(), sets).validate()


def test_old_checkpoints_load_as_trained_without_noise_or_value(tmp_path):
    config = _tiny(train_steps=1, eval_every=0, checkpoint_every=0)
    Trainer(config, tmp_path).fit()
    path = tmp_path / "checkpoint.safetensors"
    state, meta = load_checkpoint(path)
    assert state["format"] == FORMAT == "rimppl-train-4"
    old = json.loads(state["config"])
    for key in _NEW_KEYS:
        del old[key]
    state = {**state, "format": "rimppl-train-3", "config": json.dumps(old)}
    save_checkpoint(str(path), state, {**meta, "format": "rimppl-train-3"})
    trained = load_trained(path)
    assert trained.config.noise == 0 and not trained.config.value
    model = trained.reasoner("ema")
    assert model.trm.value_head is None and model.noise_head is None


def test_a_migrated_checkpoint_predicts_what_it_did_and_loading_unpickles_nothing(
    tmp_path, monkeypatch
):
    """The rimppl-train-3 copy of a run predicts the same tokens and q_halt bit for bit, and
    no load (old or new format) reaches pickle or torch.load: they raise here."""
    import pickle

    from rimppl.evaluation.unroll import predict

    config = _tiny(train_steps=2, eval_every=0, checkpoint_every=0)
    Trainer(config, tmp_path).fit()
    path = tmp_path / "checkpoint.safetensors"
    trained = load_trained(path)
    split = trained.task.test_split()
    want = {k: predict(trained.reasoner(k), split, sup_steps=3) for k in ("ema", "raw")}
    state, meta = load_checkpoint(path)
    old = {k: v for k, v in json.loads(state["config"]).items() if k not in _NEW_KEYS}
    state = {**state, "format": "rimppl-train-3", "config": json.dumps(old)}
    save_checkpoint(str(path), state, {**meta, "format": "rimppl-train-3"})

    def refuse(*args, **kwargs):
        raise AssertionError("a checkpoint load reached pickle")

    for module, name in ((pickle, "loads"), (pickle, "load"), (pickle, "Unpickler"),
                         (torch, "load")):  # fmt: skip
        monkeypatch.setattr(module, name, refuse)
    migrated = load_trained(path)
    for kind, (preds, q) in want.items():
        got_preds, got_q = predict(migrated.reasoner(kind), split, sup_steps=3)
        assert torch.equal(got_preds, preds) and torch.equal(got_q, q), kind


def test_a_noisy_valued_run_resumed_continues_exactly_as_the_uninterrupted_run(tmp_path):
    config = _tiny(noise=0.3, value=True, train_steps=6, eval_every=0, checkpoint_every=0)
    whole = Trainer(config)
    whole_records = _steps(whole, 6)
    Trainer(replace(config, train_steps=4), tmp_path).fit()
    resumed = Trainer(config, resume=tmp_path / "checkpoint.safetensors")
    records = _steps(resumed, 2)
    assert [r["loss"] for r in records] == [r["loss"] for r in whole_records[4:]]
    assert [r["value_loss"] for r in records] == [r["value_loss"] for r in whole_records[4:]]
    assert _digest(resumed.model.state_dict()) == _digest(whole.model.state_dict())


def _train_cli(out, *sets) -> str:
    from rimppl.cli import main

    base = {"train_steps": "1", "eval_every": "0", "threads": "1", "progress": "false"}
    base |= dict(s.split("=", 1) for s in sets)  # a key given once (--set refuses two values)
    assert main(["train", "--preset", "tiny", "--out", str(out), "--set",
                 *(f"{k}={v}" for k, v in base.items())]) == 0  # fmt: skip
    return str(out / "checkpoint.safetensors")


def _smc_cli(ckpt, out, *flags) -> dict:
    from rimppl.cli import main

    assert main(["eval", "--checkpoint", ckpt, "--no-progress", "--sup-steps", "1",
                 "--interpreter", "smc", "--particles", "2", "--problems-per-batch", "4",
                 "--out", str(out), *flags]) == 0  # fmt: skip
    return json.loads((out / "results.json").read_text())["particles"]


def test_eval_smc_runs_a_noise_trained_model_with_its_training_noise(tmp_path, capsys):
    ckpt = _train_cli(tmp_path / "run", "noise=0.7", "noise_on=solution")
    capsys.readouterr()
    cfg = _smc_cli(ckpt, tmp_path / "a")
    assert (cfg["noise"], cfg["noise_on"]) == (0.7, "solution")
    assert "noise: the run's own training noise (sigma 0.7 on solution" in capsys.readouterr().out
    cfg = _smc_cli(ckpt, tmp_path / "b", "--noise", "0.2")
    assert (cfg["noise"], cfg["noise_on"]) == (0.2, "solution")
    assert "noise: as given (the run trained with sigma 0.7" in capsys.readouterr().out
    plain = _train_cli(tmp_path / "plain")  # trained without noise: the fields' defaults
    cfg = _smc_cli(plain, tmp_path / "c")
    assert (cfg["noise"], cfg["noise_on"]) == (0.3, "both")


def test_eval_smc_header_says_where_the_noise_came_from_when_training_drew_no_update_noise(
    tmp_path, capsys
):
    """Trained with initial-state noise only, or with the update noise annealed to 0: the
    update noise is the field's default, and the header says so (it said 'as given' while
    nothing was given) and names what the run trained with; the initial-state noise follows
    the run's unless given (it once stayed at the default while the run drew another)."""
    ckpt = _train_cli(tmp_path / "init", "init_noise=0.5")
    capsys.readouterr()
    cfg = _smc_cli(ckpt, tmp_path / "a")
    assert (cfg["noise"], cfg["noise_on"]) == (0.3, "both")
    assert (cfg["init_noise"], cfg["init_on"]) == (0.5, "latent")
    out = capsys.readouterr().out
    assert "as given" not in out
    assert "noise: the default (sigma 0.3 on both; the run trained with no update noise" in out
    assert "initial states: the run's (sigma 0.5 on latent; --init-noise overrides)" in out
    annealed = _train_cli(
        tmp_path / "anneal", "noise=0.4", "noise_schedule=anneal", "train_steps=2"
    )
    capsys.readouterr()
    cfg = _smc_cli(annealed, tmp_path / "b")  # was: refused, '2 particles without noise'
    assert cfg["noise"] == 0.3 and cfg["init_noise"] is None  # no initial noise: z0 as noise
    out = capsys.readouterr().out
    want = "noise: the default (sigma 0.3 on both; the run trained with sigma 0.4 on both annealed"
    assert want + " to 0.0" in out
    both = _train_cli(tmp_path / "both", "noise=0.3", "init_noise=0.2", "init_on=both")
    capsys.readouterr()
    cfg = _smc_cli(both, tmp_path / "c")
    assert (cfg["noise"], cfg["init_noise"], cfg["init_on"]) == (0.3, 0.2, "both")
    out = capsys.readouterr().out
    assert "noise: the run's own training noise (sigma 0.3 on both; --noise overrides)" in out
    assert "initial states: the run's (sigma 0.2 on both; --init-noise overrides)" in out
    # given flags win, each on its own: --init-noise none (z0 at the update sigma) is a value
    cfg = _smc_cli(both, tmp_path / "d", "--init-noise", "none")
    assert (cfg["init_noise"], cfg["init_on"]) == (None, "both")
    out = capsys.readouterr().out
    assert "initial states at sigma 0.3 on both (the run drew sigma 0.2 on both)" in out
    cfg = _smc_cli(both, tmp_path / "e", "--init-on", "latent")
    assert (cfg["init_noise"], cfg["init_on"]) == (0.2, "latent")


def test_the_value_memory_holds_each_rows_own_trajectory_when_rows_halt_at_different_steps():
    """Oracle: the y[:, 0] of every supervision step, captured at the model's output and
    grouped per row by the resets the trainer passed; rows halt at 1, 2 or 3 steps here
    (the halting head starts eager, exploration holds some rows longer). The loss is then the
    per-row mean BCE over its own steps, written as a loop."""
    trainer = Trainer(_tiny(value=True, exploration_prob=0.5))
    with torch.no_grad():
        trainer.model.trm.q_head.bias[0] = 5.0  # q_halt > 0: halt as soon as allowed
    seen = []
    trainer.model.register_forward_hook(lambda m, args, out: seen.append((args[4], out.y[:, 0])))
    trajectory = [[] for _ in range(trainer.local_batch)]
    lengths = set()
    for _ in range(8):
        trainer.train_step()
        reset, y = seen[-1]
        for r in range(trainer.local_batch):
            trajectory[r] = ([] if reset[r] else trajectory[r]) + [y[r].float()]
        c = trainer.carry
        for r in torch.nonzero(c.halted).flatten().tolist():
            n = int(c.steps[r])
            lengths.add(n)
            assert n == len(trajectory[r])
            assert torch.equal(trainer.value_memory[r, :n], torch.stack(trajectory[r]))
        head = trainer.model.trm.value_head
        want = 0.0
        for r in torch.nonzero(c.halted).flatten().tolist():
            logits = torch.stack(trajectory[r]) @ head.weight + head.bias
            target = torch.full_like(logits, float(trainer.value_correct[r]))
            want += F.binary_cross_entropy_with_logits(logits, target).item()
        assert trainer._value_loss().item() == pytest.approx(want / trainer.local_batch, abs=1e-6)
    assert len(lengths) > 1  # rows did halt at different steps


def test_the_run_header_names_only_the_noise_the_run_draws():
    from rimppl.training.header import noise_text

    init_only = noise_text(_tiny(init_noise=0.5))
    assert "sigma 0.0" not in init_only and "fixed" not in init_only  # there is no update noise
    assert init_only.startswith("no update noise; initial states sigma 0.5 on latent")
    both = noise_text(_tiny(noise=0.3, noise_on="latent", init_noise=0.2, value=True))
    assert both.startswith("sigma 0.3 on latent, fixed; initial states sigma 0.2 on latent")
    assert both.endswith("; value head learned")
    assert noise_text(_tiny()) == "none (the deterministic reasoner)"


def test_a_value_head_leaves_a_noisy_runs_draws_and_training_bit_identical():
    # one trainer at a time: the draws come from torch's global generator, which a trainer
    # seeds when it is built
    plain = Trainer(_tiny(noise=0.3))
    a = _steps(plain, 5)
    valued = Trainer(_tiny(noise=0.3, value=True))
    b = _steps(valued, 5)
    assert [r["loss"] for r in a] == [r["loss"] for r in b]
    assert _digest(plain.model.state_dict()) == _digest(
        valued.model.state_dict(), skip=("value_head",)
    )


@pytest.mark.parametrize(
    "argv, said",
    [
        (["train", "--preset", "tiny", "--set", "noise=nan"], "noise: must be a finite number"),
        (["train", "--preset", "tiny", "--set", "noise=-0.1"], "noise: must be a finite number"),
        (["train", "--preset", "tiny", "--set", "noise_schedule=cosine"], "'cosine' is not one"),
        (["train", "--preset", "tiny", "--set", "init_on=both"], "init_on: both places"),
        (["eval", "--checkpoint", "x", "--interpreter", "smc", "--noise", "nan"], "--noise: must"),
        (["eval", "--checkpoint", "x", "--interpreter", "smc", "--noise-on", "z"], "'z' is not"),
    ],
)
def test_bad_noise_input_is_one_line_with_exit_status_2(tmp_path, capsys, argv, said):
    from rimppl.cli import main

    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"rimppl {argv[0]}: error: ") and said in err
