"""``rimppl presets``: what each training preset is, and every value it sets.

rimppl presets                 # one line per preset: name, task, description
rimppl presets maze-cpu        # every config value and task option of maze-cpu;
                               # '*' marks the values that differ from the defaults

``rimppl train --help`` lists the base config's defaults; this shows a preset's.
"""

from __future__ import annotations

import dataclasses

from rimppl.tasks import TASKS
from rimppl.training.config import ConfigError, TrainConfig
from rimppl.training.presets import PRESETS, default_preset


def add_parser(sub):
    p = sub.add_parser(
        "presets",
        help="list the training presets, or show every value of one",
        description="Without NAME, one line per preset; with NAME, every config value and "
        "task option it trains with ('*': differs from the base config or the task's default).",
    )
    p.add_argument("name", nargs="?", default=None, help="a preset to show in full")
    return p


def preset_lines() -> list[str]:
    """One line per preset: name, task, description, and whether a task defaults to it."""
    rows = []
    for name in PRESETS.names():
        task = PRESETS.build(name).task
        try:
            default = default_preset(task) == name
        except ConfigError:  # a task with no default preset
            default = False
        note = f" (the default for --task {task})" if default else ""
        rows.append((name, task, PRESETS.help(name) + note))
    w = max(len(n) for n, _, _ in rows) + 2
    t = max(len(t) for _, t, _ in rows) + 2
    return [f"{'preset':<{w}}{'task':<{t}}description"] + [
        f"{n:<{w}}{task:<{t}}{h}" for n, task, h in rows
    ]


def preset_values(name: str) -> list[str]:
    """Every value of preset ``name``: config keys, then task options (``*``: not the base
    config's value / not the task's default)."""
    config, base = PRESETS.build(name), TrainConfig()
    lines = [f"{name}: {PRESETS.help(name)}", "config (--set key=value; '*': not the default):"]
    fields = [f.name for f in dataclasses.fields(TrainConfig) if f.name != "task_options"]
    w = max(map(len, fields)) + 2
    for key in fields:
        value, default = getattr(config, key), getattr(base, key)
        mark = "*" if value != default else " "
        tail = f"(default {default!r})" if value != default else ""
        lines.append(f"{mark} {key:<{w}}{value!r:<14}{tail}".rstrip())
    options = TASKS.get(config.task).Options
    lines.append(f"task options of {config.task} (--set task.key=value; '*': not the default):")
    opt_fields = dataclasses.fields(options)
    w = max(len(f.name) for f in opt_fields) + 2
    for f in opt_fields:
        value = config.task_options.get(f.name, f.default)
        mark = "*" if value != f.default else " "
        tail = f"(default {f.default!r})" if value != f.default else ""
        lines.append(f"{mark} {f.name:<{w}}{value!r:<14}{tail}".rstrip())
    unknown = sorted(set(config.task_options) - {f.name for f in opt_fields})
    if unknown:  # a preset naming an option its task lacks is a bug: show it, do not hide it
        lines.append(f"! options {unknown} are not options of task {config.task!r}")
    return lines


def run(args) -> None:
    if args.name is not None:
        PRESETS.get(args.name)  # an unknown name is one line listing the presets
    for line in preset_lines() if args.name is None else preset_values(args.name):
        print(line)
