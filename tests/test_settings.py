"""One description per setting (rimppl.settings): the command line's flags are built from the
config fields, so a flag and its field take the same values; the old names of n and N_sup are
refused (command line) or migrated (config files, checkpoints)."""

from __future__ import annotations

import dataclasses
import json

import pytest

from rimppl import settings
from rimppl.checkpoint import load_checkpoint, save_checkpoint
from rimppl.cli import tabular
from rimppl.cli.app import build_parser, main
from rimppl.cli.eval import particle_config
from rimppl.errors import RimError
from rimppl.evaluation.particles import ParticleConfig, ParticleError
from rimppl.tabrim.pretrain import PretrainConfig
from rimppl.tabrim.protocol import Config as TabularConfig
from rimppl.tasks import TASKS
from rimppl.tasks.maze.config import MazeDataConfig
from rimppl.training.config import ConfigError, TrainConfig
from rimppl.training.trained import load_trained

TASK = TASKS.build("sudoku", grid="4x4", num_blanks=4, test_size=4)

# (subcommand, config class, validate(config), {field: flag}: the fields it has flags for)
PARSERS = [
    ("eval", ParticleConfig, lambda c: c.validate(TASK),
     {n: settings.flag_of(n, s) for n, (s, _) in settings.specs(ParticleConfig).items()}),
    ("eval", TrainConfig, TrainConfig.validate,
     {"max_sup_steps": "--sup-steps", "cycles": "--cycles", "latent_steps": "--latent-steps",
      "threads": "--threads"}),
    ("train", TrainConfig, TrainConfig.validate,
     {"seed": "--seed", "device": "--device", "threads": "--threads"}),
    ("tabular", TabularConfig, lambda c: c,  # its __post_init__ checks
     {n: settings.flag_of(n, settings.specs(TabularConfig)[n][0])
      for n in tabular.MODEL + tabular.PROTOCOL}),
    ("pretrain-pfn", PretrainConfig, lambda c: c,  # its __post_init__ checks
     {n: settings.flag_of(n, s) for n, (s, _) in settings.specs(PretrainConfig).items()}),
    ("data maze", MazeDataConfig, lambda c: c,  # its __post_init__ checks
     {n: settings.flag_of(n, s) for n, (s, _) in settings.specs(MazeDataConfig).items()}),
]  # fmt: skip


def _actions(command: str) -> dict[str, object]:
    """The flags of a subcommand ("eval", or nested: "data maze")."""
    sub = build_parser()
    for word in command.split():
        sub = next(a for a in sub._actions if a.choices and word in a.choices).choices[word]
    return {s: a for a in sub._actions for s in a.option_strings}


def _outside(spec: settings.Spec, kind) -> list:
    """Values just outside the spec's bounds (and one not among its choices)."""
    base, _ = settings._unwrap(kind)
    step = 1 if base is int else 1e-3
    bad = []
    if spec.low is not None:
        bad.append(spec.low if spec.low_open else spec.low - step)
    if spec.high is not None:
        bad.append(spec.high if spec.high_open else spec.high + step)
    if spec.choices is not None:
        bad.append("no-such-choice")
    return bad


@pytest.mark.parametrize("command, cls, check, flags", PARSERS)
def test_every_flag_of_a_config_field_takes_exactly_the_fields_values(command, cls, check, flags):
    actions = _actions(command)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for name, flag in flags.items():
        spec, kind = settings.specs(cls)[name]
        action = actions[flag]
        assert action.dest == settings.dest_of(flag)
        # flags defaulting to None or NOT_GIVEN mean "the config's (or the run's) own"
        if action.default is not None and action.default is not settings.NOT_GIVEN:
            assert action.default == fields[name].default, flag
        if spec.choices is not None:
            for choice in spec.options():  # every choice of the field parses
                assert action.type(choice) == choice
        for value in _outside(spec, kind):
            with pytest.raises(RimError, match=f"argument {flag}: "):
                build_parser().parse_args([*command.split(), *_required(command), flag, str(value)])
            with pytest.raises(RimError, match=f"^{name}: "):
                check(dataclasses.replace(cls(), **{name: value}))


def _required(command: str) -> list[str]:
    return {"eval": ["--checkpoint", "c"], "data maze": ["--out", "o"]}.get(command, [])


def test_every_particle_setting_has_its_flag_and_the_flags_make_the_config():
    actions = _actions("eval")
    names = settings.specs(ParticleConfig)
    assert {f.name for f in dataclasses.fields(ParticleConfig)} == set(names)
    assert all(settings.flag_of(n, s) in actions for n, (s, _) in names.items())
    args = build_parser().parse_args(
        ["eval", "--checkpoint", "c", "--particles", "3", "--init-noise", "none", "--seed", "none"]
    )
    cfg = particle_config(args, TASK)
    assert cfg == ParticleConfig(particles=3, init_noise=None, seed=None)


def test_lam_has_one_bound_everywhere():
    from rimppl.models.answer_weights import AnswerWeight

    with pytest.raises(ParticleError, match="^lam: must be a finite number > 0"):
        ParticleConfig(lam=0.0).validate(TASK)
    with pytest.raises(ValueError, match="lambda must be > 0"):
        AnswerWeight(lambda y: y, lambda y: y, TASK, lam=0.0)
    with pytest.raises(RimError, match="argument --lam: must be a finite number > 0"):
        build_parser().parse_args(["eval", "--checkpoint", "c", "--lam", "0"])


def test_compare_validates_once_and_builds_no_throwaway_interpreter(monkeypatch):
    import torch

    from rimppl.evaluation import compare as C
    from rimppl.models.trm import TRMConfig
    from rimppl.training.reasoner import Reasoner

    meta = TASK.meta
    net = TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16, layers=1,
                    puzzle_emb_len=1)  # fmt: skip
    torch.manual_seed(0)
    r = Reasoner("trm", net, cycles=1, steps=1)
    calls = []
    real = ParticleConfig.validate
    monkeypatch.setattr(ParticleConfig, "validate", lambda s, t: calls.append(1) or real(s, t))
    C.compare(r, TASK, TASK.test_split(), ParticleConfig(particles=2), sup_steps=1)
    assert len(calls) == 1


def test_the_old_name_of_n_is_migrated_in_files_and_refused_on_the_command_line(tmp_path, capsys):
    assert TrainConfig.from_dict({"steps": 3}).latent_steps == 3
    with pytest.raises(ConfigError, match="latent_steps=3"):
        from rimppl.training.config import apply_overrides

        apply_overrides(TrainConfig(), ["steps=3"])
    out = tmp_path / "run"
    train = ["train", "--preset", "tiny", "--out", str(out), "--set", "train_steps=2"]
    assert main([*train, "eval_every=0", "checkpoint_every=2", "latent_steps=2"]) == 0
    ckpt = out / "checkpoint.safetensors"
    state, meta = load_checkpoint(ckpt)
    old = json.loads(state["config"])
    old["steps"] = old.pop("latent_steps")  # a checkpoint written before the rename
    save_checkpoint(ckpt, {**state, "config": json.dumps(old)}, meta)
    trained = load_trained(ckpt)
    assert trained.config.latent_steps == 2 and trained.reasoner("raw", "cpu").steps == 2
    capsys.readouterr()
    ev = ["eval", "--checkpoint", str(ckpt), "--no-progress", "--out", str(tmp_path / "ev")]
    assert main(ev) == 0
    assert json.loads((tmp_path / "ev" / "results.json").read_text())["latent_steps"] == 2


def test_every_described_tabular_setting_has_its_flag():
    actions = _actions("tabular")
    names = settings.specs(TabularConfig)
    assert set(names) == set(tabular.MODEL + tabular.PROTOCOL)
    assert all(settings.flag_of(n, s) in actions for n, (s, _) in names.items())


def test_every_pretraining_field_is_a_described_setting_with_its_flag():
    actions = _actions("pretrain-pfn")
    names = settings.specs(PretrainConfig)
    assert {f.name for f in dataclasses.fields(PretrainConfig)} == set(names)
    assert all(settings.flag_of(n, s) in actions for n, (s, _) in names.items())
