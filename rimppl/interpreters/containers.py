"""The tensors inside a site's value or arguments, whatever holds them.

Torch's pytrees reach tensors inside tuples, named tuples, lists and dicts, but treat a
dataclass instance as one opaque leaf: an interpreter walking a value with them alone would
never see the tensors of a ``@dataclass`` state (SMC would not re-index them at resampling,
so they would silently stay on the old particles). Here a dataclass instance is a container
too, its fields its children, at any depth and mixed with the pytree containers.

>>> import torch
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class State:
...     z: torch.Tensor
...     step: int
>>> s = {"a": State(torch.zeros(2), 3), "b": [torch.ones(1)]}
>>> [t.tolist() for t in tensors(s)]
[[0.0, 0.0], [1.0]]
>>> doubled = map_tensors(lambda t: t + 1, s)
>>> doubled["a"], s["a"].z.tolist()          # a new container; the old one is unchanged
(State(z=tensor([1., 1.]), step=3), [0.0, 0.0])
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from typing import Any

import torch
from torch.utils._pytree import tree_flatten

_MISSING = object()


def _is_dataclass_instance(obj: Any) -> bool:
    # what dataclasses.is_dataclass checks, for instances only (a class's type is ``type``)
    return hasattr(type(obj), "__dataclass_fields__")


def tensors(obj: Any) -> list[torch.Tensor]:
    """Every tensor inside ``obj`` (``obj`` itself if it is one), in a fixed order."""
    return [leaf for leaf in leaves(obj) if isinstance(leaf, torch.Tensor)]


def leaves(obj: Any) -> list:
    """Every leaf inside ``obj``, tensors and other values, in a fixed order.

    >>> leaves((1, {"a": torch.zeros(1)}))
    [1, tensor([0.])]
    """
    if isinstance(obj, torch.Tensor):
        return [obj]
    if _is_dataclass_instance(obj):
        out: list = []
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name, _MISSING)
            if value is not _MISSING:
                out += leaves(value)
        return out
    flat = tree_flatten(obj)[0]
    if len(flat) == 1 and flat[0] is obj:  # a leaf that is no container
        return [obj]
    if not any(_is_dataclass_instance(leaf) for leaf in flat):
        return flat  # the common case: torch's pytree reached every leaf
    return [leaf for item in flat for leaf in leaves(item)]


def hidden_rows(obj: Any, rows: int) -> list[str]:
    """Where ``obj`` holds (rows, ...) tensors that :func:`tensors` cannot reach: attributes of
    objects that are neither tensors, pytree containers nor dataclasses (a plain class), as
    ``"Type.attribute"``. Modules are left out (their tensors are weights, not state).

    >>> class Box:
    ...     def __init__(self, z):
    ...         self.z = z
    >>> hidden_rows((Box(torch.zeros(3, 2)), torch.zeros(3)), 3), hidden_rows(Box(1.0), 3)
    (['Box.z'], [])
    """
    found = []
    for leaf in leaves(obj):
        if isinstance(leaf, (torch.Tensor, torch.nn.Module)):
            continue
        attrs = getattr(leaf, "__dict__", None)
        if not isinstance(attrs, dict):
            continue
        for name, value in attrs.items():
            if isinstance(value, torch.Tensor) and value.dim() and value.shape[0] == rows:
                found.append(f"{type(leaf).__name__}.{name}")
    return found


def map_tensors(fn: Callable[[torch.Tensor], torch.Tensor], obj: Any) -> Any:
    """``obj`` with every tensor inside it replaced by ``fn(tensor)``. A container none of
    whose tensors changed (``fn`` returned the same object) is returned as it is; a changed
    dataclass is a shallow copy with the changed fields set (frozen ones too, and without
    running ``__init__`` or ``__post_init__`` again)."""
    if isinstance(obj, torch.Tensor):
        return fn(obj)
    if _is_dataclass_instance(obj):
        changed = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name, _MISSING)
            if value is _MISSING:
                continue
            new = map_tensors(fn, value)
            if new is not value:
                changed[f.name] = new
        if not changed:
            return obj
        out = copy.copy(obj)
        for name, value in changed.items():
            object.__setattr__(out, name, value)
        return out
    leaves, spec = tree_flatten(obj)
    if len(leaves) == 1 and leaves[0] is obj:  # a leaf that is no container
        return obj
    new = [
        fn(leaf)
        if isinstance(leaf, torch.Tensor)
        else map_tensors(fn, leaf)
        if _is_dataclass_instance(leaf)
        else leaf
        for leaf in leaves
    ]
    if all(a is b for a, b in zip(new, leaves, strict=True)):
        return obj
    return spec.unflatten(new)


__all__ = ["hidden_rows", "leaves", "map_tensors", "tensors"]
