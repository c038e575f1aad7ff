"""Checkpoints as one safetensors file: no pickle, atomic on disk.

A training state is a nested dict (module and optimizer state dicts, counters, RNG states). It
is split in two: every tensor goes into the safetensors body under a readable path key
(``model/0.weight``, ``optim/state/0/exp_avg``), and the rest of the tree (its structure,
python scalars and the references to the tensors) goes as JSON into the safetensors metadata
header under ``rimppl.state``; ``meta`` (anything JSON-able) goes under ``rimppl.meta``.

Loading reads safetensors and JSON only, so a checkpoint from a stranger cannot execute code
(``torch.load`` unpickles). The tree comes back with its exact types: tuples stay tuples, the
int keys of optimizer state dicts stay ints, OrderedDicts keep their ``_metadata``. Tensors
keep their dtype and shape; one tensor object saved twice comes back as one object (tied
weights stay tied); other tensors sharing memory are saved as separate copies.

A SHA-256 of the whole file's content is recorded in the header (``rimppl.sha256/2``) and
checked on load: safetensors itself has no checksum, so a flipped byte would otherwise load as
a silently different model, step, RNG state or config. It covers the header (the tensor index:
names, dtypes, shapes, offsets; and every metadata string: format, state, meta) in a canonical
JSON encoding (sorted keys, no spaces, the digest's own entry left out), so re-serialising the
same header, as padding or key order may change, keeps it valid; then the tensor payload.
Offsets are relative to the payload's start, so they do not move when the header grows.
Files with the earlier payload-only digest (``rimppl.sha256``) are checked by that; files
written before any checksum load as before. In a rimppl checkpoint, a metadata entry this
rimppl does not know (``rimppl.sha256/3``, or a key name with a flipped byte) is refused, so a
damaged digest key cannot switch the check off.

Writing is atomic: a temporary file in the same directory is written, flushed and fsynced,
then ``os.replace``-d onto ``path`` and the directory is fsynced. A crash at any point leaves
either the old or the new checkpoint at ``path``, never a torn one (a killed writer may leave
its ``.<name>.*.tmp`` file behind; it is never read).

>>> import os, tempfile, torch
>>> path = os.path.join(tempfile.mkdtemp(), "ckpt.safetensors")
>>> net = torch.nn.Linear(2, 1)
>>> save_checkpoint(path, {"model": net.state_dict(), "step": 7}, meta={"task": "toy"})
>>> state, meta = load_checkpoint(path)
>>> state["step"], meta, torch.equal(state["model"]["weight"], net.weight)
(7, {'task': 'toy'}, True)
"""

from __future__ import annotations

import hashlib
import json
import os
import random
from collections import OrderedDict
from typing import Any

import numpy as np
import safetensors
import safetensors.torch
import torch

from rimppl.errors import RimError
from rimppl.files import atomic_write

__all__ = [
    "CheckpointError",
    "CorruptCheckpointError",
    "atomic_write",
    "save_checkpoint",
    "load_checkpoint",
    "read_meta",
    "rng_state",
    "set_rng_state",
]

FORMAT = "rimppl.checkpoint/1"
_STATE_KEY, _META_KEY, _FORMAT_KEY = "rimppl.state", "rimppl.meta", "rimppl.format"
_SHA1_KEY = "rimppl.sha256"  # of the tensor payload only (files written before _SHA_KEY)
_SHA_KEY = "rimppl.sha256/2"  # of the canonical header (without this entry), then the payload
_KNOWN_KEYS = {_STATE_KEY, _META_KEY, _FORMAT_KEY, _SHA1_KEY, _SHA_KEY}


class CheckpointError(RimError, ValueError):
    """A file that is not a readable rimppl checkpoint (the message names the file)."""


class CorruptCheckpointError(CheckpointError):
    """A checkpoint whose content does not match its recorded SHA-256."""


# --- the tree <-> (JSON skeleton, flat tensors) ---------------------------------------------
# A node of the skeleton is a JSON scalar (str, int, float, bool, null), a JSON list (a python
# list) or a one-key object tagging everything else: {"dict": [[key, value], ...]} (pairs, so
# keys keep their type), {"odict": ..., "metadata": ...}, {"tuple": [...]}, {"size": [...]},
# {"tensor": name}. Plain dicts are always tagged, so a JSON object is never ambiguous.


class _Flattener:
    """Walks a state tree once, collecting tensors under unique path names."""

    def __init__(self):
        self.tensors: dict[str, torch.Tensor] = {}
        self._names: dict[int, str] = {}  # id(tensor) -> name: one object, one entry
        self._keep: list[torch.Tensor] = []  # keeps ids valid while we walk
        self._storages: set[int] = set()

    def encode(self, x: Any, path: str) -> Any:
        if x is None or type(x) in (bool, int, float, str):
            return x
        if isinstance(x, torch.Tensor):
            return {"tensor": self._tensor(x, path)}
        if type(x) is list:
            return [self.encode(v, f"{path}/{i}") for i, v in enumerate(x)]
        if type(x) is tuple:
            return {"tuple": [self.encode(v, f"{path}/{i}") for i, v in enumerate(x)]}
        if type(x) is torch.Size:
            return {"size": list(x)}
        if type(x) in (dict, OrderedDict):
            return self._dict(x, path)
        raise TypeError(
            f"cannot checkpoint {type(x).__name__} at {path or '/'}: use tensors, dicts, lists, "
            "tuples, str, int, float, bool or None (convert numpy values with torch.as_tensor "
            "or float())"
        )

    def _dict(self, x: dict, path: str) -> dict:
        items = [[self._key(k, path), self.encode(v, _join(path, k))] for k, v in x.items()]
        if type(x) is dict:
            return {"dict": items}
        node = {"odict": items}
        if getattr(x, "_metadata", None) is not None:  # module versions for load_state_dict
            node["metadata"] = self.encode(x._metadata, f"{path}/_metadata")
        return node

    def _key(self, k: Any, path: str) -> Any:
        if isinstance(k, torch.Tensor):
            raise TypeError(f"cannot checkpoint a tensor used as a dict key at {path or '/'}")
        return self.encode(k, path)

    def _tensor(self, t: torch.Tensor, path: str) -> str:
        if id(t) in self._names:
            return self._names[id(t)]
        if t.layout != torch.strided:
            raise TypeError(f"cannot checkpoint a {t.layout} tensor at {path}: use .to_dense()")
        self._keep.append(t)
        flat = t.detach().cpu().contiguous()
        storage = flat.untyped_storage().data_ptr()
        if storage in self._storages:
            flat = flat.clone()  # safetensors refuses tensors that share memory
        self._storages.add(storage)
        name = _unique(path or "tensor", self.tensors)
        self.tensors[name] = flat
        self._names[id(t)] = name
        return name


def _join(path: str, key: Any) -> str:
    return f"{path}/{key}" if path else str(key)


def _unique(name: str, taken: dict) -> str:
    # Two different paths may print alike (key "a/b" vs keys "a" then "b"): suffix the later.
    candidate, n = name, 1
    while candidate in taken:
        candidate, n = f"{name}#{n}", n + 1
    return candidate


def _decode(node: Any, tensors: dict[str, torch.Tensor]) -> Any:
    if node is None or isinstance(node, (bool, int, float, str)):
        return node
    if isinstance(node, list):
        return [_decode(v, tensors) for v in node]
    (tag,) = node.keys() - {"metadata"}
    if tag == "tensor":
        return tensors[node["tensor"]]
    if tag == "tuple":
        return tuple(_decode(v, tensors) for v in node["tuple"])
    if tag == "size":
        return torch.Size(node["size"])
    out = dict() if tag == "dict" else OrderedDict()
    for k, v in node[tag]:
        out[_decode(k, tensors)] = _decode(v, tensors)
    if "metadata" in node:
        out._metadata = _decode(node["metadata"], tensors)
    return out


# --- public API ------------------------------------------------------------------------------


def save_checkpoint(path, state: dict, meta: dict | None = None) -> None:
    """Write ``state`` (a nested dict) and ``meta`` (JSON-able) atomically to ``path``.

    Raises ``TypeError`` (before touching the disk) for values that are not tensors, dicts,
    lists, tuples, str, int, float, bool or None, naming where they sit in the tree.

    >>> import os, tempfile, torch
    >>> path = os.path.join(tempfile.mkdtemp(), "ckpt.safetensors")
    >>> save_checkpoint(path, {"w": torch.ones(2, dtype=torch.bfloat16), "betas": (0.9, 0.95)})
    >>> sorted(safetensors.torch.load_file(path))     # a plain safetensors file
    ['w']
    """
    if not isinstance(state, dict):
        raise TypeError(f"state must be a dict, got {type(state).__name__}")
    flattener = _Flattener()
    skeleton = flattener.encode(state, "")
    try:
        meta_json = json.dumps({} if meta is None else meta)
    except (TypeError, ValueError) as e:
        raise TypeError(f"meta must be JSON-serialisable: {e}") from None
    header = {_FORMAT_KEY: FORMAT, _STATE_KEY: json.dumps(skeleton), _META_KEY: meta_json}
    data = safetensors.torch.save(flattener.tensors, metadata=header)
    atomic_write(os.fspath(path), _with_checksum(data))


def _with_checksum(data: bytes) -> bytes:
    """The safetensors file ``data`` with its digest (:func:`_digest`) added to the header.

    The payload's offsets are relative to its own start, so a longer header leaves it valid;
    the header is padded with spaces to a multiple of 8 bytes, as safetensors writes it."""
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + n])
    payload = memoryview(data)[8 + n :]
    header.setdefault("__metadata__", {})[_SHA_KEY] = _digest(header, payload)
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    return b"".join((len(text).to_bytes(8, "little"), text, payload))


def _digest(header: dict, payload) -> str:
    """SHA-256 of the safetensors ``header`` (its ``_SHA_KEY`` entry left out) and ``payload``.

    The header enters as canonical JSON (sorted keys, no spaces, ASCII), length-prefixed so no
    header/payload split of the same bytes can collide; what it says, not how it was spaced."""
    meta = {k: v for k, v in (header.get("__metadata__") or {}).items() if k != _SHA_KEY}
    rest = {k: v for k, v in header.items() if k != "__metadata__"}
    canonical = json.dumps(
        {**rest, "__metadata__": meta}, sort_keys=True, separators=(",", ":"), ensure_ascii=True
    ).encode()
    h = hashlib.sha256(len(canonical).to_bytes(8, "little"))
    h.update(canonical)
    h.update(payload)
    return h.hexdigest()


def load_checkpoint(path, map_location="cpu") -> tuple[dict, dict]:
    """Read ``(state, meta)`` written by :func:`save_checkpoint`, tensors on ``map_location``.

    Only safetensors and JSON are parsed: nothing is unpickled. A plain safetensors file
    (without rimppl's header) loads as its flat ``{name: tensor}`` dict with ``meta == {}``.

    >>> import os, tempfile, torch
    >>> path = os.path.join(tempfile.mkdtemp(), "ckpt.safetensors")
    >>> save_checkpoint(path, {"state": {0: {"step": torch.tensor(3.0)}}, "groups": [None]})
    >>> load_checkpoint(path)[0]
    {'state': {0: {'step': tensor(3.)}}, 'groups': [None]}
    """
    # One read through one file descriptor: ``safetensors.safe_open`` re-opens the file by name
    # for the tensor storage, so a writer's ``os.replace`` between the two opens would pair one
    # checkpoint's header with the next one's tensors.
    with open(os.fspath(path), "rb") as f:
        data = f.read()
    full = _safetensors_header(data, path)
    header = full.get("__metadata__") or {}
    _verify_checksum(data, full, path)
    try:
        tensors = {k: v.to(map_location) for k, v in safetensors.torch.load(data).items()}
    except Exception as err:  # safetensors raises its own error types for torn files
        raise CheckpointError(f"{path}: not a readable safetensors file ({err})") from None
    if _STATE_KEY not in header:
        return tensors, {}
    if header.get(_FORMAT_KEY) != FORMAT:
        raise CheckpointError(
            f"{path}: checkpoint format {header.get(_FORMAT_KEY)!r}, this rimppl reads {FORMAT!r}"
        )
    try:
        state = _decode(json.loads(header[_STATE_KEY]), tensors)
        meta = json.loads(header.get(_META_KEY, "{}"))
    except (KeyError, ValueError, TypeError, AttributeError):
        raise CheckpointError(f"{path}: the checkpoint's state is malformed") from None
    return state, meta


def _verify_checksum(data: bytes, full: dict, path) -> None:
    """Raise :class:`CorruptCheckpointError` when the file's content is not what its recorded
    digest says: ``rimppl.sha256/2`` (header and payload) or else the earlier payload-only
    ``rimppl.sha256``; a file with neither, written before the checksum, passes. ``full`` is
    the parsed safetensors header."""
    meta = full.get("__metadata__") or {}
    if _FORMAT_KEY in meta or _STATE_KEY in meta:  # a rimppl checkpoint: no unknown entries
        unknown = sorted(set(meta) - _KNOWN_KEYS)
        if unknown:
            raise CorruptCheckpointError(
                f"{path}: unknown header entries {unknown}: the file is corrupt or from a newer "
                "rimppl; retrain or restore it, or upgrade rimppl"
            )
    payload = memoryview(data)[8 + int.from_bytes(data[:8], "little") :]
    if _SHA_KEY in meta:
        ok = _digest(full, payload) == meta[_SHA_KEY]
    elif _SHA1_KEY in meta:
        ok = hashlib.sha256(payload).hexdigest() == meta[_SHA1_KEY]
    else:
        return
    if not ok:
        raise CorruptCheckpointError(
            f"{path}: checksum mismatch: the file is corrupt; retrain or restore it"
        )


def read_meta(path) -> dict:
    """The ``meta`` of a checkpoint, from its header alone (the tensors are not read).

    Nothing is verified: the checksum covers the payload too, which is not read here, so a
    corrupt file's meta may come back as it stands; :func:`load_checkpoint` checks it.

    >>> import os, tempfile, torch
    >>> path = os.path.join(tempfile.mkdtemp(), "ckpt.safetensors")
    >>> save_checkpoint(path, {"w": torch.zeros(3)}, meta={"step": 4})
    >>> read_meta(path)
    {'step': 4}
    """
    with open(os.fspath(path), "rb") as f:
        head = f.read(8)
        n = int.from_bytes(head, "little") if len(head) == 8 else 0
        header = _safetensors_header(head + f.read(n), path).get("__metadata__") or {}
    try:
        return json.loads(header.get(_META_KEY, "{}"))
    except ValueError:
        raise CheckpointError(f"{path}: the checkpoint's meta is malformed") from None


def _safetensors_header(data: bytes, path) -> dict:
    # The format: an 8-byte little-endian header length, then the JSON header whose optional
    # "__metadata__" entry holds the str -> str metadata.
    if len(data) < 8:
        raise CheckpointError(f"{path}: not a safetensors file ({len(data)} bytes)")
    n = int.from_bytes(data[:8], "little")
    try:
        header = json.loads(data[8 : 8 + n])
    except (UnicodeDecodeError, ValueError):
        raise CheckpointError(f"{path}: not a safetensors file (unreadable header)") from None
    if not isinstance(header, dict):
        raise CheckpointError(f"{path}: not a safetensors file (header is not a JSON object)")
    return header


def rng_state() -> dict:
    """The global random states: torch CPU, every CUDA device, numpy, python ``random``.

    Tensors and JSON scalars only, so it fits in :func:`save_checkpoint`.

    >>> import random
    >>> s = rng_state()
    >>> a = (torch.rand(1).item(), np.random.rand(), random.random())
    >>> set_rng_state(s)
    >>> a == (torch.rand(1).item(), np.random.rand(), random.random())
    True
    """
    # The legacy global generator is the state to save: it is what np.random.* calls draw from.
    _, key, pos, has_gauss, gauss = np.random.get_state(legacy=True)  # noqa: NPY002
    version, internal, gauss_next = random.getstate()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {
            "key": torch.from_numpy(key.astype(np.int64)),  # uint32 words, stored widened
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        },
        "python": {
            "version": version,
            "state": torch.tensor(internal, dtype=torch.int64),
            "gauss_next": gauss_next,
        },
    }
    if torch.cuda.is_available():
        state["cuda"] = [s.cpu() for s in torch.cuda.get_rng_state_all()]
    return state


def set_rng_state(state: dict) -> None:
    """Restore the random states from :func:`rng_state` (see its example).

    CUDA states are restored for the devices both the state and this machine have, so a
    checkpoint from a GPU machine still restores its CPU, numpy and python streams elsewhere.
    """
    torch.set_rng_state(state["torch"].cpu())
    n = state["numpy"]
    key = n["key"].cpu().numpy().astype(np.uint32)
    np.random.set_state(("MT19937", key, n["pos"], n["has_gauss"], n["gauss"]))  # noqa: NPY002
    p = state["python"]
    random.setstate((p["version"], tuple(p["state"].tolist()), p["gauss_next"]))
    if "cuda" in state and torch.cuda.is_available():
        for device, s in zip(range(torch.cuda.device_count()), state["cuda"], strict=False):
            torch.cuda.set_rng_state(s.cpu(), device)
