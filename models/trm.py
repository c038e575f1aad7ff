"""The neural parts of a Tiny Recursive Model (TRM): one network f, embeddings, heads, y0, z0.

TRM is the RIM whose Solver and Generator are one network f and whose Reweighter is the
identity. f takes a state and the sum of its input injections, so both updates are calls of
the same module: the Solver ``z = f(z + y + x)`` is ``net(z, y + x)`` and the Generator
``y = f(y + z)`` is ``net(y, z)``; bind ``trm.net`` to both kinds of site.

The sequence f sees is ``puzzle_emb_len`` puzzle positions followed by the ``seq_len``
tokens. The LM head reads y at the token positions, the halting (Q) head y at position 0.

>>> import torch
>>> cfg = TRMConfig(vocab_size=11, seq_len=4, dim=32, heads=2, puzzle_emb_len=2)
>>> trm = TRM(cfg)
>>> tokens, puzzle_ids = torch.randint(0, 11, (3, 4)), torch.zeros(3, dtype=torch.long)
>>> x = trm.embed(tokens, puzzle_ids)                             # (B, P + L, D)
>>> y, z = trm.initial_state(batch_size=3)
>>> for _ in range(2):                                            # T = 2 recursions
...     for _ in range(3):                                        # n = 3 latent updates
...         z = trm.net(z, y + x)                                 # z = f(z + y + x)
...     y = trm.net(y, z)                                         # y = f(y + z)
>>> trm.logits(y).shape, trm.q_logits(y).shape
(torch.Size([3, 4, 11]), torch.Size([3, 2]))
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F
from torch import nn

from .layers import (
    Attention,
    CastedLinear,
    RotaryEmbedding,
    SwiGLU,
    fp32_block,
    rms_norm,
    swiglu_width,
    trunc_normal_,
)

MIXERS = ("mlp_t", "attention")
POS_ENCODINGS = ("none", "rope")


@dataclass(frozen=True)
class TRMConfig:
    """Shape of a TRM network. The defaults are the paper's Sudoku-Extreme MLP-T network.

    ``sparse_puzzle_emb``: give the puzzle embedding sparse gradients, so :class:`SignSGD`
    decays and moves only the rows a batch used, as the reference does; worth it with many
    identifiers (ARC); with Sudoku's single shared identifier both give the same update.

    >>> TRMConfig().total_len, SUDOKU_ATTENTION.mixer
    (97, 'attention')
    """

    vocab_size: int = 11
    seq_len: int = 81
    dim: int = 512
    layers: int = 2
    expansion: float = 4.0
    heads: int = 8
    mixer: str = "mlp_t"  # "mlp_t" or "attention"
    pos_encoding: str = "none"  # "none" or "rope" (rope needs the attention mixer)
    rope_theta: float = 1e4
    norm_eps: float = 1e-5
    puzzle_emb_len: int = 16
    num_puzzle_identifiers: int = 1
    sparse_puzzle_emb: bool = False
    forward_dtype: torch.dtype = torch.float32  # activations; weights always stay fp32
    value_head: bool = False  # a learned value of the trajectory (TRM.value_logits)

    def __post_init__(self):
        if self.mixer not in MIXERS:
            raise ValueError(f"TRMConfig.mixer must be one of {MIXERS}, got {self.mixer!r}")
        if self.pos_encoding not in POS_ENCODINGS:
            raise ValueError(
                f"TRMConfig.pos_encoding must be one of {POS_ENCODINGS}, got {self.pos_encoding!r}"
            )
        if self.pos_encoding == "rope" and self.mixer != "attention":
            raise ValueError("pos_encoding='rope' rotates attention queries: use mixer='attention'")
        if self.mixer == "attention" and self.dim % self.heads:
            raise ValueError(f"dim {self.dim} is not divisible by heads {self.heads}")
        if swiglu_width(self.dim, self.expansion) == 0:
            raise ValueError(
                f"expansion {self.expansion:g} x dim {self.dim} rounds the MLP's inner width to "
                "0: raise expansion"
            )
        if self.pos_encoding == "rope" and (self.dim // self.heads) % 2:  # as RotaryEmbedding
            raise ValueError(
                f"RoPE rotates channel pairs: head_dim must be even, got {self.dim // self.heads}"
            )
        if self.puzzle_emb_len < 1:
            raise ValueError("puzzle_emb_len must be >= 1: the halting head reads position 0")

    @property
    def total_len(self) -> int:
        """Positions f sees: puzzle positions, then tokens."""
        return self.puzzle_emb_len + self.seq_len


# The TRM paper's networks: Sudoku-Extreme MLP-T (5.03M), attention + RoPE (6.83M), Maze-Hard.
SUDOKU_MLP_T = TRMConfig()
SUDOKU_ATTENTION = replace(SUDOKU_MLP_T, mixer="attention", pos_encoding="rope")
MAZE_ATTENTION = replace(SUDOKU_ATTENTION, vocab_size=6, seq_len=900)


class MLPT(nn.Module):
    """TRM's MLP-T mixer: a SwiGLU across the sequence axis, shared by all channels.

    >>> MLPT(seq_len=6, expansion=4)(torch.randn(2, 6, 32)).shape     # (B, L, D)
    torch.Size([2, 6, 32])
    """

    def __init__(self, seq_len: int, expansion: float):
        super().__init__()
        self.seq_len = seq_len
        self.swiglu = SwiGLU(seq_len, expansion)

    def forward(self, h: torch.Tensor) -> torch.Tensor:  # (B, L, D)
        if h.shape[-2] != self.seq_len:
            raise ValueError(f"MLP-T was built for {self.seq_len} positions, got {h.shape[-2]}")
        return self.swiglu(h.mT).mT  # (B, D, L) inside: each channel mixes all positions


class TRMBlock(nn.Module):
    """Post-norm block: ``h = norm(h + mixer(h)); h = norm(h + swiglu(h))``.

    With MLP-T the first norm runs over the sequence axis, because the reference normalises
    the mixer's residual in the transposed (B, D, L) layout.

    >>> TRMBlock(TRMConfig(seq_len=4, dim=32, puzzle_emb_len=1))(torch.randn(2, 5, 32)).shape
    torch.Size([2, 5, 32])
    """

    def __init__(self, config: TRMConfig):
        super().__init__()
        self.eps = config.norm_eps
        if config.mixer == "mlp_t":
            self.mixer = MLPT(config.total_len, config.expansion)
            self.mixer_norm_dim = -2
        else:
            head_dim = config.dim // config.heads
            rope = None
            if config.pos_encoding == "rope":
                rope = RotaryEmbedding(head_dim, config.total_len, config.rope_theta)
            self.mixer = Attention(config.dim, config.heads, rope)
            self.mixer_norm_dim = -1
        self.mlp = SwiGLU(config.dim, config.expansion)

    def forward(self, h: torch.Tensor) -> torch.Tensor:  # (B, L, D)
        h = rms_norm(h + self.mixer(h), self.eps, dim=self.mixer_norm_dim)
        return rms_norm(h + self.mlp(h), self.eps)


# The most elements a no-grad call of f keeps in its widest intermediate (the gate/up
# projection's output): 2**22 fp32 values, 16 MiB. A larger batch (SMC's 16 problems x 16
# particles = 256 rows) runs in row chunks of that size, so each chunk's intermediates stay
# in the caches rather than stream through memory. Measured (one thread, CPU time per call
# of f at 256 rows, one process, alternating rounds, load ~6 on 2 cores): sudoku6-cpu eager
# 180.6 -> 141.4 ms in chunks of 32 rows, compiled 135.4 -> 97.6 ms in chunks of 64 (the
# rule allows 85 rows, so 256 runs as 4 x 64; 98.1 ms at 128, 104.2 ms at 16); sudoku4-cpu
# eager 93.8 -> 71.3 ms at 128, compiled 62.7 -> 49.4 ms at 128 (the rule: 2 x 128).
CHUNK_ELEMENTS = 2**22


def _widest_per_row(config: TRMConfig) -> int:
    """Elements per batch row of the widest intermediate of one block of f."""
    L, D = config.total_len, config.dim
    channel = L * 2 * swiglu_width(D, config.expansion)  # the channel SwiGLU's gate/up
    if config.mixer == "mlp_t":
        mixer = D * 2 * swiglu_width(L, config.expansion)  # MLP-T's gate/up, per channel
    else:
        mixer = max(L * 3 * D, config.heads * L * L)  # qkv, and the attention scores
    return max(channel, mixer)


class ReasoningNet(nn.Module):
    """The network f: add the input injection to the state, then run ``layers`` blocks.

    >>> f = ReasoningNet(TRMConfig(seq_len=4, dim=32, puzzle_emb_len=1))
    >>> z, y, x = torch.randn(3, 2, 5, 32).unbind(0)
    >>> f(z, y + x).shape                                             # z = f(z + y + x)
    torch.Size([2, 5, 32])
    """

    def __init__(self, config: TRMConfig):
        super().__init__()
        self.blocks = nn.ModuleList(TRMBlock(config) for _ in range(config.layers))
        self.chunk_rows = max(1, CHUNK_ELEMENTS // _widest_per_row(config))

    def __call__(self, h: torch.Tensor, injection: torch.Tensor) -> torch.Tensor:
        # Rows never interact, so a no-grad call (evaluation, SMC's K particles per problem)
        # may run its rows in chunks: see CHUNK_ELEMENTS. With gradients the backward pass
        # needs every chunk's activations anyway, so a training call runs whole. Only on the
        # CPU: the chunk size is a CPU cache's, and a GPU wants its rows in one launch.
        rows = h.shape[0]
        whole = torch.is_grad_enabled() or h.device.type != "cpu"
        if whole or rows <= self.chunk_rows or injection.shape[0] != rows:
            return super().__call__(h, injection)
        # equal chunks (sizes differ by at most one row): two shapes to compile at most
        n = -(-rows // self.chunk_rows)
        pieces = zip(h.tensor_split(n), injection.tensor_split(n), strict=True)
        return torch.cat([super(ReasoningNet, self).__call__(a, b) for a, b in pieces])

    def forward(self, h: torch.Tensor, injection: torch.Tensor) -> torch.Tensor:  # (B, L, D)
        h = h + injection
        for block in self.blocks:
            h = block(h)
        return h


class TokenEmbedding(nn.Module):
    """Token embedding table, truncated-normal init with std 1/sqrt(D).

    >>> TokenEmbedding(11, 32)(torch.tensor([[1, 2, 3]])).shape      # (B, L, D)
    torch.Size([1, 3, 32])
    """

    def __init__(self, vocab_size: int, dim: int):
        super().__init__()
        self.weight = nn.Parameter(trunc_normal_(torch.empty(vocab_size, dim), std=dim**-0.5))

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:  # (B, L) -> (B, L, D)
        return F.embedding(tokens, self.weight)


class PuzzleEmbedding(nn.Module):
    """One zero-initialised vector per puzzle identifier, laid out as ``length`` positions:
    the vector at position 0, zeros at 1..length-1.

    A module of its own so a trainer can give its parameter to SignSGD and the rest of the
    model to AdamATan2.

    >>> emb = PuzzleEmbedding(num_identifiers=1, dim=32, length=16)
    >>> emb(torch.zeros(4, dtype=torch.long)).shape                   # (B, length, D)
    torch.Size([4, 16, 32])
    """

    def __init__(self, num_identifiers: int, dim: int, length: int = 16, sparse: bool = False):
        super().__init__()
        self.length, self.sparse = length, sparse
        self.weight = nn.Parameter(torch.zeros(num_identifiers, dim))

    def forward(self, puzzle_ids: torch.Tensor) -> torch.Tensor:  # (B,) -> (B, length, D)
        e = F.embedding(puzzle_ids, self.weight, sparse=self.sparse)  # (B, D)
        return F.pad(e[:, None], (0, 0, 0, self.length - 1))


class ValueHead(nn.Module):
    """A logit from one position's state: ``w . h + b``, fp32, starting at w = 0, b = 0
    (probability 1/2 for every input; no random draw at construction).

    >>> ValueHead(4)(torch.randn(3, 4)).tolist()
    [0.0, 0.0, 0.0]
    """

    def __init__(self, dim: int):
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(dim))
        self.bias = nn.Parameter(torch.zeros(()))

    def forward(self, h: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B,)
        with fp32_block(h):  # under autocast too: the logit weighs SMC's particles
            return h.float() @ self.weight + self.bias


class TRM(nn.Module):
    """Everything a TRM learns or fixes: embeddings, f, the LM and halting heads, y0 and z0.

    - ``embed``: x = sqrt(D) * [puzzle positions; token embeddings]. The scale multiplies the
      puzzle positions too, as in the reference.
    - ``initial_state``: y0 and z0, one fixed trunc-normal (std 1) vector each, a buffer (saved,
      never trained), broadcast over positions.
    - ``logits``: LM head on y at the token positions; ``q_logits``: halting head on y at
      position 0, as (q_halt, q_continue), computed in fp32 also under autocast (the reference
      rounds it to bf16: a halting decision and SMC's log-weights read it). The halting head
      starts at weight 0 and bias -5, so q_halt = -5 (keep going) for every input until it
      learns otherwise.

    >>> trm = TRM(TRMConfig(seq_len=4, dim=32, puzzle_emb_len=2))
    >>> y, z = trm.initial_state(batch_size=2)
    >>> trm.q_logits(y).detach()
    tensor([[-5., -5.],
            [-5., -5.]])
    """

    def __init__(self, config: TRMConfig = SUDOKU_MLP_T):
        super().__init__()
        self.config = config
        D = config.dim
        self.puzzle_emb = PuzzleEmbedding(
            config.num_puzzle_identifiers, D, config.puzzle_emb_len, config.sparse_puzzle_emb
        )
        self.token_emb = TokenEmbedding(config.vocab_size, D)
        self.net = ReasoningNet(config)
        self.lm_head = CastedLinear(D, config.vocab_size)
        self.q_head = CastedLinear(D, 2, bias=True)
        with torch.no_grad():  # start by never halting, so early training sees full recursions
            self.q_head.weight.zero_()
            self.q_head.bias.fill_(-5.0)
        self.register_buffer("y_init", trunc_normal_(torch.empty(D), std=1.0))
        self.register_buffer("z_init", trunc_normal_(torch.empty(D), std=1.0))
        # Built last and without a random draw, so a TRM with a value head starts with the
        # same other weights as one without.
        self.value_head = ValueHead(D) if config.value_head else None

    def embed(self, tokens: torch.Tensor, puzzle_ids: torch.Tensor) -> torch.Tensor:
        """The problem description x, shape (B, P + L, D), in ``config.forward_dtype``."""
        x = torch.cat((self.puzzle_emb(puzzle_ids), self.token_emb(tokens)), dim=-2)
        return (math.sqrt(self.config.dim) * x).to(self.config.forward_dtype)

    def initial_state(self, batch_size: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(y0, z0), each (B, P + L, D) in ``config.forward_dtype``, the same for every row."""
        shape = (batch_size, self.config.total_len, self.config.dim)
        dtype = self.config.forward_dtype
        # clone: a materialised tensor, safe for interpreters that re-index state in place
        return tuple(v.to(dtype).expand(shape).clone() for v in (self.y_init, self.z_init))

    def logits(self, y: torch.Tensor) -> torch.Tensor:  # (B, P + L, D) -> (B, L, vocab)
        return self.lm_head(y[:, self.config.puzzle_emb_len :])

    def q_logits(self, y: torch.Tensor) -> torch.Tensor:  # (B, P + L, D) -> (B, 2)
        with fp32_block(y):  # under autocast too: it decides halting and weighs particles
            return self.q_head(y[:, 0].float())

    def value_logits(self, y: torch.Tensor) -> torch.Tensor:  # (B, P + L, D) -> (B,)
        """The value head's logit on y at position 0: its belief that this trajectory's final
        answer will be exactly right (trained by the trainer's ``value`` option)."""
        if self.value_head is None:
            raise ValueError("this TRM has no value head: train with --set value=true to learn one")
        return self.value_head(y[:, 0])

    def num_parameters(self, puzzle_emb: bool = False) -> int:
        """Trainable parameters; without the puzzle embedding by default, as the published
        counts are (the reference keeps that table in a buffer). Sudoku MLP-T: 5,028,866."""
        skip = set() if puzzle_emb else {id(self.puzzle_emb.weight)}
        return sum(p.numel() for p in self.parameters() if id(p) not in skip)
