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
import types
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
    """Where ``obj`` holds (rows, ...) tensors that :func:`tensors` cannot reach: inside
    objects that are neither tensors, pytree containers nor dataclasses. That is the
    attributes (``__dict__`` and ``__slots__``) of a plain class, the items of a subclass of
    list, tuple or dict (torch's pytrees take those for leaves) and of a set, at any depth:
    containers and plain objects inside them are searched too, each object once (reference
    cycles end). Each place is named by its path, ``"Type.attribute"``, ``"Type[index]"``.
    Modules are left out (their tensors are weights, not state), and so are classes,
    functions and Python modules.

    >>> class Box:
    ...     def __init__(self, z):
    ...         self.z = z
    >>> hidden_rows((Box(torch.zeros(3, 2)), torch.zeros(3)), 3), hidden_rows(Box(1.0), 3)
    (['Box.z'], [])
    >>> hidden_rows(Box([torch.zeros(1), Box({"h": torch.zeros(3)})]), 3)
    ['Box.z.z']
    """
    found: list[str] = []
    seen: set[int] = set()
    for leaf in leaves(obj):
        _search(leaf, rows, type(leaf).__name__, found, seen)
    return found


# Objects whose attributes are no state of a run (and may be huge: a Python module's).
_NOT_STATE = (torch.nn.Module, type, types.ModuleType, types.FunctionType, types.MethodType)
_NO_CHILDREN = (str, bytes, bytearray, int, float, complex, bool, type(None))


def _search(leaf: Any, rows: int, path: str, found: list[str], seen: set[int]) -> None:
    """Report the (rows, ...) tensors inside an opaque ``leaf`` (named ``path``) in ``found``."""
    if isinstance(leaf, (torch.Tensor, *_NO_CHILDREN, *_NOT_STATE)) or id(leaf) in seen:
        return
    seen.add(id(leaf))
    for label, value in _children(leaf):
        where = path + label
        hidden = False
        for inner in leaves(value):
            if isinstance(inner, torch.Tensor):
                hidden = hidden or bool(inner.dim() and inner.shape[0] == rows)
            else:
                _search(inner, rows, where, found, seen)
        if hidden and where not in found:
            found.append(where)


def _children(obj: Any) -> list[tuple[str, Any]]:
    """(label, value) of what an opaque object holds: its items and attributes."""
    out: list[tuple[str, Any]] = []
    if isinstance(obj, dict):
        out += [(f"[{key!r}]", value) for key, value in list(obj.items())]
    elif isinstance(obj, (list, tuple)):
        out += [(f"[{i}]", value) for i, value in enumerate(obj)]
    elif isinstance(obj, (set, frozenset)):
        out += [(" item", value) for value in list(obj)]
    attrs = getattr(obj, "__dict__", None)
    if isinstance(attrs, dict):
        out += [(f".{name}", value) for name, value in list(attrs.items())]
    for cls in type(obj).__mro__:
        slots = cls.__dict__.get("__slots__", ())
        for name in (slots,) if isinstance(slots, str) else slots:
            if name in ("__dict__", "__weakref__"):
                continue
            value = getattr(obj, name, _MISSING)
            if value is not _MISSING:
                out.append((f".{name}", value))
    return out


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
