"""A small prior-fitted network (PFN): an in-context transformer for tables (nanoTabPFN-like).

Every cell of a table is a token: its value, standardised with the *training* rows' mean and
std, goes through a linear embedding, plus a learned vector when the value is missing (NaN).
The target is one more column: an embedding of the class for training rows and a learned
"unknown" vector for test rows. Layers alternate attention over the columns of a row and
attention over the rows of a column; in the latter, every row attends to the training rows
only, so test rows never influence training rows (or one another), and the training rows'
states can be cached once per context (:meth:`PFN.fit`) and queried many times
(:meth:`PFN.predict`). Attention over rows and over features is permutation-equivariant, so
neither row order nor feature order matters. The head gives logits over ``max_classes``
classes, masked to each table's number of classes.

>>> import torch
>>> model = PFN(PFNConfig(d_model=16, n_heads=2, n_layers=1, d_ff=32))
>>> x = torch.randn(3, 20, 4)                    # (B, R, F): 3 tables, 20 rows, 4 features
>>> y = torch.randint(0, 2, (3, 15))             # labels of the first 15 (training) rows
>>> model(x, y, n_classes=2).shape               # logits of the 5 test rows
torch.Size([3, 5, 10])
>>> ctx = model.fit(x[:, :15], y, n_classes=2)   # cache the training rows once
>>> probs = model.predict(ctx, x[:, 15:])
>>> probs.shape, bool(torch.allclose(probs.sum(-1), torch.ones(3, 5)))
(torch.Size([3, 5, 2]), True)
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from rimppl.checkpoint import load_checkpoint, save_checkpoint
from rimppl.errors import RimError

CLIP = 8.0  # standardised values beyond this many stds are clipped: outliers would dominate


@dataclass(frozen=True)
class PFNConfig:
    """Sizes of a :class:`PFN`. max_classes bounds the number of target classes."""

    d_model: int = 96
    n_heads: int = 4
    n_layers: int = 3
    d_ff: int = 192
    max_classes: int = 10


@dataclass
class Context:
    """Cached training rows: normalisation stats and each layer's input states.

    mean, std: (B, 1, F). states: per layer, the training rows' keys (B, N_train, F + 1, D).
    n_classes: (B,).
    """

    mean: Tensor
    std: Tensor
    states: list[Tensor]
    n_classes: Tensor


class PFNLayer(nn.Module):
    """Pre-norm block: attention over features, attention over (training) rows, MLP."""

    def __init__(self, cfg: PFNConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.norm_f, self.norm_r, self.norm_m = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.attn_f = nn.MultiheadAttention(d, cfg.n_heads, batch_first=True)
        self.attn_r = nn.MultiheadAttention(d, cfg.n_heads, batch_first=True)
        self.mlp = nn.Sequential(nn.Linear(d, cfg.d_ff), nn.GELU(), nn.Linear(cfg.d_ff, d))

    def forward(
        self, h: Tensor, n_train: int | None = None, ctx: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Update rows h (B, R, F, D); returns (new h, the training rows' keys (B, N, F, D)).

        Either the first ``n_train`` rows of h are the training rows, or ``ctx`` holds the
        training rows' keys returned by an earlier call (the cache of :meth:`PFN.fit`).
        """
        b, r, f, d = h.shape
        # Features of one row attend to one another.
        z = self.norm_f(h).reshape(b * r, f, d)  # (B*R, F, D)
        h = h + self.attn_f(z, z, z, need_weights=False)[0].reshape(b, r, f, d)
        if ctx is None:
            ctx = h[:, :n_train]
        n = ctx.shape[1]
        # Rows of one column attend to the training rows of that column only.
        q = self.norm_r(h).transpose(1, 2).reshape(b * f, r, d)  # (B*F, R, D)
        kv = self.norm_r(ctx).transpose(1, 2).reshape(b * f, n, d)  # (B*F, N, D)
        att = self.attn_r(q, kv, kv, need_weights=False)[0]
        h = h + att.reshape(b, f, r, d).transpose(1, 2)
        return h + self.mlp(self.norm_m(h)), ctx


class PFN(nn.Module):
    """In-context classifier for tables of up to any number of rows and features.

    Call it with all rows (training rows first) for training, or use :meth:`fit` once and
    :meth:`predict` many times at inference. x: (B, R, F) float, NaN = missing; categorical
    features as codes. y: (B, N_train) long class indices.
    """

    def __init__(self, cfg: PFNConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or PFNConfig()
        d = cfg.d_model
        self.value = nn.Linear(1, d)
        self.missing = nn.Parameter(torch.randn(d) * 0.02)
        # Index max_classes is the "unknown target" of test rows.
        self.label = nn.Embedding(cfg.max_classes + 1, d)
        self.layers = nn.ModuleList(PFNLayer(cfg) for _ in range(cfg.n_layers))
        self.norm = nn.LayerNorm(d)
        self.head = nn.Sequential(
            nn.Linear(d, cfg.d_ff), nn.GELU(), nn.Linear(cfg.d_ff, cfg.max_classes)
        )

    def forward(self, x: Tensor, y: Tensor, n_classes: Tensor | int) -> Tensor:
        """Masked logits (B, R - N_train, max_classes) of the test rows x[:, N_train:]."""
        n_train = y.shape[1]
        mean, std = _stats(x[:, :n_train])
        h = self._embed(x, mean, std, y)  # (B, R, F + 1, D)
        for layer in self.layers:
            h, _ = layer(h, n_train)
        return self._logits(h[:, n_train:], _as_classes(n_classes, x))

    def fit(self, x: Tensor, y: Tensor, n_classes: Tensor | int) -> Context:
        """Encode the training rows x (B, N, F) with labels y (B, N) once, for :meth:`predict`."""
        mean, std = _stats(x)
        h = self._embed(x, mean, std, y)
        states = []
        for layer in self.layers:
            h, keys = layer(h, x.shape[1])
            states.append(keys)
        return Context(mean, std, states, _as_classes(n_classes, x))

    def predict(self, ctx: Context, x: Tensor) -> Tensor:
        """Class probabilities (B, M, n_classes.max()) of query rows x (B, M, F)."""
        h = self._embed(x, ctx.mean, ctx.std, None)
        for layer, keys in zip(self.layers, ctx.states, strict=True):
            h, _ = layer(h, ctx=keys)
        logits = self._logits(h, ctx.n_classes)
        return logits.softmax(-1)[..., : int(ctx.n_classes.max())]

    def _embed(self, x: Tensor, mean: Tensor, std: Tensor, y: Tensor | None) -> Tensor:
        b, r, _ = x.shape
        missing = torch.isnan(x)
        z = ((x - mean) / std).nan_to_num(0.0).clamp(-CLIP, CLIP)
        h = self.value(z.unsqueeze(-1)) + missing.unsqueeze(-1) * self.missing  # (B, R, F, D)
        labels = torch.full((b, r), self.cfg.max_classes, dtype=torch.long, device=x.device)
        if y is not None:
            labels[:, : y.shape[1]] = y
        return torch.cat([h, self.label(labels).unsqueeze(2)], dim=2)  # (B, R, F + 1, D)

    def _logits(self, h: Tensor, n_classes: Tensor) -> Tensor:
        logits = self.head(self.norm(h[:, :, -1]))  # (B, M, C): the target column's state
        classes = torch.arange(self.cfg.max_classes, device=h.device)
        invalid = classes >= n_classes.to(h.device)[:, None, None]  # (B, 1, C)
        return logits.masked_fill(invalid, float("-inf"))


def save_pfn(model: PFN, path: str | os.PathLike, **metadata: object) -> None:
    """Write ``model`` with :func:`rimppl.checkpoint.save_checkpoint` (atomic, fsynced).

    The config and any other JSON-able ``metadata`` go into the checkpoint's JSON meta, so
    :func:`load_pfn` needs no pickle.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"kind": "rimppl.pfn", "config": asdict(model.cfg), **metadata}
    save_checkpoint(path, {"model": model.state_dict()}, meta=meta)


def load_pfn(path: str | os.PathLike | None = None) -> tuple[PFN, dict]:
    """A :class:`PFN` and its metadata from a file of :func:`save_pfn` (default: the shipped one).

    One read of the file (:func:`rimppl.checkpoint.load_checkpoint`), so a concurrent replace
    can never pair one file's config with another's tensors.

    >>> model, meta = load_pfn()
    >>> meta["progress"]["tables_seen"] > 0
    True
    """
    path = Path(path) if path is not None else default_checkpoint()
    if not path.is_file():
        raise FileNotFoundError(f"PFN checkpoint {path} not found (train one: rimppl pretrain-pfn)")
    state, meta = load_checkpoint(path)
    if meta.get("kind") != "rimppl.pfn" or "model" not in state:
        raise CheckpointFormatError(
            f"{path} is not a PFN checkpoint of save_pfn (a training state? export one with "
            "rimppl pretrain-pfn, which writes pfn.safetensors beside its state)"
        )
    meta = dict(meta)
    model = PFN(PFNConfig(**meta.pop("config")))
    model.load_state_dict(state["model"])
    return model.eval(), meta


class CheckpointFormatError(RimError, ValueError):
    """A file that is not what the loader reads (names the file and what to pass instead)."""


def default_checkpoint() -> Path:
    """Where the shipped checkpoint lives: ``models/checkpoints/pfn.safetensors``."""
    return Path(__file__).resolve().parents[1] / "checkpoints" / "pfn.safetensors"


def _stats(x: Tensor) -> tuple[Tensor, Tensor]:
    """Per-table, per-feature mean and std (B, 1, F) of the observed training values."""
    observed = ~torch.isnan(x)
    count = observed.sum(1, keepdim=True).clamp(min=1)
    mean = x.nan_to_num(0.0).sum(1, keepdim=True) / count
    var = ((x - mean).nan_to_num(0.0) ** 2).sum(1, keepdim=True) / count
    return mean, var.sqrt().clamp(min=1e-6)  # constant columns embed as 0, not inf


def _as_classes(n_classes: Tensor | int, x: Tensor) -> Tensor:
    if isinstance(n_classes, int):
        return torch.full((x.shape[0],), n_classes, dtype=torch.long, device=x.device)
    return n_classes.to(device=x.device, dtype=torch.long)
