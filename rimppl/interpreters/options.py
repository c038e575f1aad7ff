"""Checks of an interpreter's options, at construction: a bad value fails there, with a message
naming the interpreter, the option, what it must be and what it got.

>>> int_option("SMC", "particles", 0, 1)
Traceback (most recent call last):
...
rimppl.errors.InterpreterOptionError: SMC(particles=...) must be an int >= 1, got 0 (int)
>>> choice_option("SMC", "resample", "sometimes", ("adaptive", "always", "never"))
Traceback (most recent call last):
...
rimppl.errors.InterpreterOptionError: SMC(resample='sometimes'): choose one of ('adaptive', 'always', 'never')
"""  # noqa: E501

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

from rimppl.errors import InterpreterOptionError, UnknownInterpreterError
from rimppl.registry import Registry, UnknownNameError


def int_option(who: str, key: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise InterpreterOptionError(
            f"{who}({key}=...) must be an int >= {low}, got {value!r} ({type(value).__name__})"
        )
    return int(value)


def float_option(who: str, key: str, value: Any, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not low <= value <= high:
        raise InterpreterOptionError(
            f"{who}({key}=...) must be a number in [{low}, {high}], got {value!r} "
            f"({type(value).__name__})"
        )
    return float(value)


def choice_option(who: str, key: str, value: Any, choices: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise InterpreterOptionError(f"{who}({key}={value!r}): choose one of {tuple(choices)}")
    return value


def bool_option(who: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise InterpreterOptionError(
            f"{who}({key}=...) must be True or False, got {value!r} ({type(value).__name__})"
        )
    return value


class UnknownInterpreterNameError(UnknownInterpreterError, UnknownNameError):
    """An unknown interpreter or scheme name: the registry's error and the interpreters' one."""


def registry_option(who: str, key: str, value: Any, registry: Registry) -> str:
    """A name from ``registry``; an unknown one raises the registry's message."""
    if not isinstance(value, str):
        raise InterpreterOptionError(
            f"{who}({key}=...) must be a name, one of {registry.names()}, got {value!r} "
            f"({type(value).__name__})"
        )
    try:
        registry.get(value)
    except UnknownNameError as err:
        raise UnknownInterpreterNameError(f"{who}({key}=...): {err}") from None
    return value
