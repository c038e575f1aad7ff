"""One description per setting: a config dataclass's fields carry their bounds, choices and
help, and both the library's check and the command line's flags are built from them.

``setting(default, help=..., low=..., high=..., choices=...)`` is a ``dataclasses.field``
whose metadata describes the value; :func:`validate` checks every described field of a config
(one error naming the *field*, the library's wording), and :func:`add_arguments` adds one
argparse flag per field whose type refuses the same values (naming the *flag*).

>>> import argparse
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Toy:
...     particles: int = setting(16, help="K per problem", low=1)
...     noise: float = setting(0.3, help="sigma", low=0.0)
...     every: str = setting("step", help="when", choices=("step", "recursion"))
>>> validate(Toy(particles=0))
Traceback (most recent call last):
...
rimppl.settings.SettingError: particles: must be an integer >= 1, got 0
>>> p = argparse.ArgumentParser(exit_on_error=False)
>>> add_arguments(p, Toy)
>>> p.parse_args(["--noise", "0.5"])
Namespace(particles=16, noise=0.5, every='step')
>>> p.parse_args(["--noise", "-1"])
Traceback (most recent call last):
...
argparse.ArgumentError: argument --noise: must be a finite number >= 0, got -1.0
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import numbers
import types
import typing
from collections.abc import Callable, Sequence
from typing import Any

from rimppl.errors import RimError

KEY = "rimppl.setting"


class SettingError(RimError, ValueError):
    """A config field with a value it cannot take: ``field`` names it, ``problem`` says why."""

    def __init__(self, field: str, problem: str):
        super().__init__(f"{field}: {problem}")
        self.field, self.problem = field, problem


@dataclasses.dataclass(frozen=True)
class Spec:
    """What a field may hold. ``choices`` may be a zero-argument callable (a registry's names,
    looked up when checked). ``flag``: the command-line flag (default ``--field-name``)."""

    help: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: Sequence[str] | Callable[[], Sequence[str]] | None = None
    finite: bool = True
    flag: str | None = None

    def options(self) -> tuple[str, ...] | None:
        if self.choices is None:
            return None
        return tuple(self.choices() if callable(self.choices) else self.choices)

    def bounds(self) -> str:
        """``>= 1``, ``in (0, 1]``, ... ('' without bounds)."""
        lo, hi = self.low, self.high
        if lo is not None and hi is not None:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            return f"in {left}{_g(lo)}, {_g(hi)}{right}"
        if lo is not None:
            return f"{'>' if self.low_open else '>='} {_g(lo)}"
        if hi is not None:
            return f"{'<' if self.high_open else '<='} {_g(hi)}"
        return ""

    def within(self, value: float) -> bool:
        lo, hi = self.low, self.high
        if lo is not None and not (value > lo if self.low_open else value >= lo):
            return False
        return hi is None or (value < hi if self.high_open else value <= hi)


def setting(
    default: Any = dataclasses.MISSING, *, help: str, default_factory: Any = None, **spec: Any
) -> Any:
    """A dataclass field described by :class:`Spec` (``help``, ``low``, ``high``, ...)."""
    meta = {KEY: Spec(help=help, **spec)}
    if default_factory is not None:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def specs(cls) -> dict[str, tuple[Spec, Any]]:
    """{field name: (its Spec, its type)} of the described fields of a config class."""
    hints = typing.get_type_hints(cls)
    return {
        f.name: (f.metadata[KEY], hints[f.name])
        for f in dataclasses.fields(cls)
        if KEY in f.metadata
    }


def problem(value: Any, spec: Spec, kind: Any) -> str | None:
    """Why ``value`` cannot be a field of this spec and type (None: it can)."""
    base, optional = _unwrap(kind)
    if value is None:
        return None if optional else f"must be given (not None){_none_hint(spec)}"
    choices = spec.options()
    if choices is not None:
        if value not in choices:
            return f"{value!r} is not one of {', '.join(map(str, choices))}"
        return None
    if base is bool:
        return None if isinstance(value, bool) else f"must be True or False, got {value!r}"
    if base is int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            return f"must be an integer{_space(spec.bounds())}, got {value!r}"
        what = "an integer"
    elif base is float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return f"must be a number{_space(spec.bounds())}, got {value!r}"
        if spec.finite and not math.isfinite(value):
            return f"must be a finite number{_space(spec.bounds())}, got {value!r}"
        what = "a finite number" if spec.finite else "a number"
    else:
        return None if isinstance(value, base) else f"must be a {base.__name__}, got {value!r}"
    if not spec.within(value):
        return f"must be {what} {spec.bounds()}, got {value!r}"
    return None


def validate(config: Any, error: Callable[[str, str], Exception] = SettingError) -> Any:
    """Check every described field of ``config``; the first bad one raises
    ``error(field, problem)``. Returns ``config``."""
    for name, (spec, kind) in specs(type(config)).items():
        why = problem(getattr(config, name), spec, kind)
        if why is not None:
            raise error(name, why)
    return config


def flag_of(name: str, spec: Spec, flags: dict[str, str] | None = None) -> str:
    """The flag of a field: ``flags[name]``, the spec's own, or ``--field-name``."""
    return (flags or {}).get(name) or spec.flag or "--" + name.replace("_", "-")


def dest_of(flag: str) -> str:
    """Where argparse keeps a flag's value: ``--sup-steps`` -> ``sup_steps``."""
    return flag.lstrip("-").replace("-", "_")


class _NotGiven:
    """The default of a flag built with ``defaults=False``: a value no flag parses to."""

    def __repr__(self) -> str:
        return "NOT_GIVEN"


NOT_GIVEN = _NotGiven()


def add_arguments(
    parser,
    cls,
    *,
    only: Sequence[str] | None = None,
    defaults: bool = True,
    flags: dict[str, str] | None = None,
    extra_help: dict[str, str] | None = None,
    not_given: Any = None,
) -> None:
    """One flag per described field of ``cls`` (``only``: these fields, in this order), typed to
    refuse what :func:`validate` refuses. ``defaults=False``: flags default to ``not_given``
    (None; :data:`NOT_GIVEN` where None is a value a flag can parse to), so the caller tells
    "not given" from a value. ``flags``: a field's flag when it is not ``--field-name``.
    ``extra_help``: text appended per field."""
    table = specs(cls)
    defaults_of = {f.name: f.default for f in dataclasses.fields(cls)}
    for name in only if only is not None else list(table):
        spec, kind = table[name]
        default = defaults_of[name] if defaults else not_given
        help_text = spec.help + (extra_help or {}).get(name, "")
        if defaults and default is not None and default is not dataclasses.MISSING:
            help_text += f" (default: {default})"
        base, _ = _unwrap(kind)
        flag = flag_of(name, spec, flags)
        kwargs: dict[str, Any] = dict(default=default, help=help_text, dest=dest_of(flag))
        if base is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kwargs["type"] = _parse(name, spec, kind)
            if spec.choices is not None:
                kwargs["metavar"] = "{" + ",".join(map(str, spec.options())) + "}"
        parser.add_argument(flag, **kwargs)


def from_args(
    cls,
    args,
    *,
    only: Sequence[str] | None = None,
    flags: dict[str, str] | None = None,
    **extra: Any,
) -> Any:
    """``cls`` of the values :func:`add_arguments` parsed into ``args`` (and ``extra``)."""
    table = specs(cls)
    names = only if only is not None else list(table)
    values = {n: getattr(args, dest_of(flag_of(n, table[n][0], flags))) for n in names}
    return cls(**values, **extra)


def _parse(name: str, spec: Spec, kind: Any) -> Callable[[str], Any]:
    base, optional = _unwrap(kind)

    def parse(text: str) -> Any:
        if optional and text.strip().lower() == "none":
            return None
        try:
            value = base(text) if base in (int, float) else text
        except ValueError:
            noun = "an integer" if base is int else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {noun}") from None
        why = problem(value, spec, kind)
        if why is not None:
            raise argparse.ArgumentTypeError(why)
        return value

    parse.__name__ = name
    return parse


def _unwrap(kind: Any) -> tuple[Any, bool]:
    """(the type, whether None is allowed) of ``int``, ``float | None``, ``Optional[str]``."""
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        args = [a for a in typing.get_args(kind) if a is not type(None)]
        optional = len(args) < len(typing.get_args(kind))
        return (args[0] if len(args) == 1 else object), optional
    return kind, False


def _none_hint(spec: Spec) -> str:
    return f" ({spec.bounds()})" if spec.bounds() else ""


def _space(text: str) -> str:
    return f" {text}" if text else ""


def _g(x: float) -> str:
    return f"{x:g}"


__all__ = [
    "SettingError",
    "Spec",
    "add_arguments",
    "dest_of",
    "flag_of",
    "from_args",
    "setting",
    "specs",
    "validate",
]
