"""``rimppl eval``'s flags that only one interpreter reads: given to the other, they are
refused in one line (naming them and the fix), never ignored without a word.

A flag counts as given when its parsed value differs from the parser's default (argparse
keeps no record of which flags were typed, so a flag given at its default value reads as
not given: it changes nothing either way).

>>> import argparse
>>> from rimppl.cli.eval import add_parser
>>> parser = add_parser(argparse.ArgumentParser().add_subparsers())
>>> args = parser.parse_args(["--checkpoint", "c", "--particles", "8", "--noise", "0.5"])
>>> refuse_ignored_flags(args, parser)
Traceback (most recent call last):
...
rimppl.cli.app.UsageError: --particles, --noise are particle options that the unroll ignores: \
add --interpreter smc (or drop them)
"""

from __future__ import annotations

import argparse
from dataclasses import fields

from rimppl.cli.app import UsageError
from rimppl.evaluation.particles import ParticleConfig

# What only --interpreter smc reads: the ParticleConfig's fields, and two run options.
SMC_ONLY_EXTRA = ("baselines", "problems_per_batch")


def smc_only_dests() -> tuple[str, ...]:
    return tuple(f.name for f in fields(ParticleConfig)) + SMC_ONLY_EXTRA


def given(args, parser, dests) -> list[str]:
    """The flags (as typed: --noise-decay) among ``dests`` whose value is not the default."""
    flags = {a.dest: a.option_strings[0] for a in parser._actions if a.option_strings}
    return [
        flags.get(d, "--" + d.replace("_", "-"))
        for d in dests
        if hasattr(args, d) and getattr(args, d) != parser.get_default(d)
    ]


def refuse_ignored_flags(args, parser) -> None:
    """One line naming the flags this interpreter would ignore, and the fix."""
    if args.interpreter != "smc":
        stray = given(args, parser, smc_only_dests())
        if stray:
            what, it = (
                ("is a particle option", "it")
                if len(stray) == 1
                else ("are particle options", "them")
            )
            raise UsageError(
                f"{', '.join(stray)} {what} that the unroll ignores: add --interpreter smc "
                f"(or drop {it})"
            )
    elif not args.baselines and given(args, parser, ("batch_size",)):
        raise UsageError(
            "--batch-size sizes the unroll's forward passes, and --interpreter smc runs none "
            "without --baselines: use --problems-per-batch (or add --baselines)"
        )


def eval_parser():
    """A fresh ``rimppl eval`` parser (its defaults are what "not given" means)."""
    from rimppl.cli.eval import add_parser

    return add_parser(argparse.ArgumentParser().add_subparsers())
