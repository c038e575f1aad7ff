"""An unknown flag of ``rimppl train`` names the ``--set`` key it probably meant.

Most settings are config keys (``--set lr=1e-3``), not flags, so ``--lr 1e-3`` is a common
slip; the closest config key (difflib) or task option (``task.<key>``) is suggested with the
value the user typed. A name that means two settings (``--steps``: the optimizer's steps or
the latent updates n) names both.

>>> unknown_flags_message(["--lr", "1e-3"])
'unknown flag --lr: did you mean --set lr=1e-3?'
>>> unknown_flags_message(["--train-step=50", "--grid", "4x4"])
'unknown flags --train-step, --grid: did you mean --set train_steps=50 task.grid=4x4?'
>>> unknown_flags_message(["--compile"])
'unknown flag --compile: did you mean --set compile=on?'
>>> unknown_flags_message(["--tensorboard"])
'unknown flag --tensorboard: did you mean --set tensorboard=true?'
>>> unknown_flags_message(["--steps", "9"])
'--steps is not a train flag: --set train_steps=9 (optimizer steps) or --set latent_steps=9 (n)'
>>> unknown_flags_message(["--zzz"])
'unrecognized arguments: --zzz (rimppl train --help lists the flags and the --set keys)'
"""

from __future__ import annotations

import dataclasses
import difflib

from rimppl.settings import specs
from rimppl.tasks import TASKS
from rimppl.training.config import TrainConfig

# flag names that could mean either of several config keys: {name: ((key, what it is), ...)}
AMBIGUOUS = {
    "steps": (
        ("train_steps", "optimizer steps"),
        ("latent_steps", "n"),
    ),
}


def _keys() -> dict[str, str]:
    """{name: the --set key} for every config key and every task's options (config keys
    win where both have a name)."""
    keys: dict[str, str] = {}
    for name in TASKS.names():
        try:
            options = TASKS.get(name).Options
        except ImportError:  # an optional task that cannot load suggests nothing
            continue
        keys.update({f.name: f"task.{f.name}" for f in dataclasses.fields(options)})
    keys.update(
        {f.name: f.name for f in dataclasses.fields(TrainConfig) if f.name != "task_options"}
    )
    return keys


def _bare_value(key: str) -> str:
    """What a flag given without a value most likely asks of ``key``: ``true`` for a switch,
    ``on`` (or the choices) for a choice, else a placeholder."""
    field = {f.name: f for f in dataclasses.fields(TrainConfig)}.get(key)
    if field is None:
        return "VALUE"
    if isinstance(field.default, bool):
        return "true"
    spec = specs(TrainConfig).get(key, (None,))[0]
    choices = spec.options() if spec is not None else None
    if choices:
        return "on" if "on" in choices else "|".join(map(str, choices))
    return "VALUE"


def unknown_flags_message(extra: list[str]) -> str:
    """The one-line error for the arguments argparse did not recognise (``extra``)."""
    ambiguous = _ambiguous(extra)
    if ambiguous is not None:
        return ambiguous
    keys = _keys()
    flags, sets = [], []
    i = 0
    while i < len(extra):
        token = extra[i]
        i += 1
        if not token.startswith("--"):
            sets = None  # a stray value: no flag to map it to
            break
        name, eq, value = token[2:].partition("=")
        if not eq and i < len(extra) and not extra[i].startswith("--"):
            value = extra[i]
            i += 1
        flags.append(f"--{name}")
        normal = name.replace("-", "_")
        match = difflib.get_close_matches(normal, list(keys), n=1, cutoff=0.75)
        if not match:
            sets = None
            break
        key = keys[match[0]]
        if not (eq or value):
            value = _bare_value(key)
        sets.append(f"{key}={value}")
    if not sets:
        return (
            f"unrecognized arguments: {' '.join(extra)} (rimppl train --help lists the flags "
            "and the --set keys)"
        )
    noun = "flag" if len(flags) == 1 else "flags"
    return f"unknown {noun} {', '.join(flags)}: did you mean --set {' '.join(sets)}?"


def _ambiguous(extra: list[str]) -> str | None:
    """The line for the first flag of ``extra`` that names several keys (None: none does)."""
    for i, token in enumerate(extra):
        name, eq, value = token.removeprefix("--").partition("=")
        if token.startswith("--") and name.replace("-", "_") in AMBIGUOUS:
            if not eq:
                nxt = extra[i + 1] if i + 1 < len(extra) else "--"
                value = "N" if nxt.startswith("--") else nxt
            options = " or ".join(
                f"--set {key}={value} ({what})" for key, what in AMBIGUOUS[name.replace("-", "_")]
            )
            return f"--{name} is not a train flag: {options}"
    return None
