"""TRM layers and network against direct formulas and the reference's published numbers."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F

from rimppl.models.layers import (
    Attention,
    CastedLinear,
    RotaryEmbedding,
    SwiGLU,
    lecun_normal_,
    rms_norm,
    swiglu_width,
    trunc_normal_,
)
from rimppl.models.trm import (
    MAZE_ATTENTION,
    MLPT,
    SUDOKU_ATTENTION,
    SUDOKU_MLP_T,
    TRM,
    PuzzleEmbedding,
    ReasoningNet,
    TRMBlock,
    TRMConfig,
)

SMALL = TRMConfig(vocab_size=11, seq_len=6, dim=32, heads=4, puzzle_emb_len=2)
SMALL_ATT = replace(SMALL, mixer="attention", pos_encoding="rope")


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


# -- init and linear ---------------------------------------------------------------------------


def test_trunc_normal_has_the_requested_std_and_bound():
    torch.manual_seed(0)
    w = trunc_normal_(torch.empty(200_000), std=0.3)
    assert abs(w.std().item() - 0.3) < 3e-3
    assert w.abs().max().item() <= 2 * 0.3 / 0.8796256610342398 + 1e-6  # 2 sigma of the base


def test_lecun_normal_uses_fan_in():
    torch.manual_seed(0)
    w = lecun_normal_(torch.empty(64, 400))
    assert abs(w.std().item() - 400**-0.5) < 0.03 * 400**-0.5


def test_casted_linear_keeps_fp32_weights_and_casts_at_use():
    lin = CastedLinear(8, 3, bias=True)
    x = torch.randn(2, 8).bfloat16()
    out = lin(x)
    assert lin.weight.dtype == torch.float32 and out.dtype == torch.bfloat16
    assert torch.equal(out, F.linear(x, lin.weight.bfloat16(), lin.bias.bfloat16()))
    assert CastedLinear(8, 3).bias is None
    assert torch.equal(lin.bias, torch.zeros(3))


# -- RMSNorm, SwiGLU ---------------------------------------------------------------------------


def test_rms_norm_matches_the_formula():
    x = torch.randn(3, 5, 16)
    expected = x / torch.sqrt((x**2).mean(-1, keepdim=True) + 1e-5)
    torch.testing.assert_close(rms_norm(x), expected, rtol=1e-6, atol=1e-6)
    expected_seq = x / torch.sqrt((x**2).mean(-2, keepdim=True) + 1e-5)
    torch.testing.assert_close(rms_norm(x, dim=-2), expected_seq, rtol=1e-6, atol=1e-6)


def test_rms_norm_computes_in_fp32_and_casts_back():
    x = (torch.randn(4, 16) * 100).bfloat16()
    x32 = x.float()
    expected = (x32 / torch.sqrt((x32**2).mean(-1, keepdim=True) + 1e-5)).bfloat16()
    out = rms_norm(x)
    assert out.dtype == torch.bfloat16 and torch.equal(out, expected)


def test_swiglu_width_and_formula():
    assert swiglu_width(512, 4) == 1536  # round(1365.3) = 1365 -> 1536
    assert swiglu_width(97, 4) == 512  # MLP-T over 81 + 16 positions: 259 -> 512
    assert swiglu_width(916, 4) == 2560  # Maze MLP-T: 2443 -> 2560
    mlp = SwiGLU(512, expansion=4)
    assert mlp.gate_up_proj.weight.shape == (2 * 1536, 512)
    assert mlp.down_proj.weight.shape == (512, 1536)
    small = SwiGLU(16, expansion=4)
    x = torch.randn(2, 3, 16)
    gate_up = x @ small.gate_up_proj.weight.T
    gate, up = gate_up[..., : small.inner], gate_up[..., small.inner :]
    expected = (gate * torch.sigmoid(gate) * up) @ small.down_proj.weight.T
    torch.testing.assert_close(small(x), expected, rtol=1e-5, atol=1e-5)


# -- RoPE and attention ------------------------------------------------------------------------


def rope_complex(x: torch.Tensor, theta: float = 1e4) -> torch.Tensor:
    """Independent RoPE: pair channel i with i + hd/2 as one complex number, multiply by
    exp(i * t * theta^(-2i/hd))."""
    B, L, H, hd = x.shape
    x64 = x.double()
    z = torch.complex(x64[..., : hd // 2], x64[..., hd // 2 :])  # (B, L, H, hd/2)
    freq = theta ** (-torch.arange(0, hd, 2, dtype=torch.float64) / hd)
    angle = torch.arange(L, dtype=torch.float64)[:, None] * freq  # (L, hd/2)
    z = z * torch.polar(torch.ones_like(angle), angle)[:, None]
    return torch.cat((z.real, z.imag), dim=-1).float()


def test_rope_matches_a_complex_number_implementation():
    x = torch.randn(2, 12, 3, 8)
    rope = RotaryEmbedding(head_dim=8, max_len=20)
    torch.testing.assert_close(rope(x), rope_complex(x), rtol=1e-5, atol=1e-5)


def test_rope_scores_depend_only_on_relative_position():
    rope = RotaryEmbedding(head_dim=8, max_len=10)
    q, k = torch.randn(1, 1, 1, 8), torch.randn(1, 1, 1, 8)
    qs, ks = rope(q.expand(1, 10, 1, 8)), rope(k.expand(1, 10, 1, 8))
    score = lambda m, n: (qs[0, m, 0] * ks[0, n, 0]).sum()  # noqa: E731
    torch.testing.assert_close(score(5, 2), score(7, 4), rtol=1e-5, atol=1e-5)
    assert not torch.allclose(score(5, 2), score(5, 4))


def test_rope_refuses_too_long_sequences():
    with pytest.raises(ValueError, match="positions"):
        RotaryEmbedding(8, max_len=4)(torch.randn(1, 5, 1, 8))


@pytest.mark.parametrize("use_rope", [False, True])
def test_attention_equals_manual_softmax(use_rope):
    torch.manual_seed(0)
    B, L, D, H = 2, 7, 32, 4
    hd = D // H
    rope = RotaryEmbedding(hd, L) if use_rope else None
    attn = Attention(D, H, rope)
    x = torch.randn(B, L, D)
    qkv = x @ attn.qkv_proj.weight.T  # (B, L, 3D): q, k, v blocks of H heads each
    q, k, v = (t.reshape(B, L, H, hd) for t in qkv.split(D, dim=-1))
    if use_rope:
        q, k = rope_complex(q), rope_complex(k)
    scores = torch.einsum("bqhd,bkhd->bhqk", q, k) / math.sqrt(hd)
    out = torch.einsum("bhqk,bkhd->bqhd", scores.softmax(-1), v).reshape(B, L, D)
    expected = out @ attn.o_proj.weight.T
    torch.testing.assert_close(attn(x), expected, rtol=1e-5, atol=1e-5)


# -- blocks ------------------------------------------------------------------------------------


def test_mlp_t_block_matches_the_transposed_reference_formula():
    torch.manual_seed(0)
    block = TRMBlock(SMALL)
    h = torch.randn(2, SMALL.total_len, SMALL.dim)
    t = h.transpose(1, 2)  # (B, D, L): the sequence is the feature axis
    t = t + block.mixer.swiglu(t)
    t = t / torch.sqrt((t**2).mean(-1, keepdim=True) + 1e-5)  # normalised over L
    h1 = t.transpose(1, 2)
    h1 = h1 + block.mlp(h1)
    expected = h1 / torch.sqrt((h1**2).mean(-1, keepdim=True) + 1e-5)
    torch.testing.assert_close(block(h), expected, rtol=1e-5, atol=1e-5)


def test_mlp_t_mixes_along_the_sequence_axis():
    torch.manual_seed(0)
    mixer, per_position = MLPT(seq_len=8, expansion=4), SwiGLU(16, expansion=4)
    h = torch.randn(1, 8, 16)
    h2 = h.clone()
    h2[:, 3] += 1.0
    mixed = (mixer(h2) - mixer(h)).abs().amax(-1)[0]  # (L,)
    local = (per_position(h2) - per_position(h)).abs().amax(-1)[0]
    assert (mixed > 1e-6).all()  # every position sees the change
    assert local[3] > 1e-6 and (local[torch.arange(8) != 3] == 0).all()


def test_mlp_t_refuses_a_wrong_length():
    with pytest.raises(ValueError, match="positions"):
        MLPT(seq_len=8, expansion=4)(torch.randn(1, 9, 16))


def test_attention_block_output_is_normalised_per_position():
    torch.manual_seed(0)
    out = TRMBlock(SMALL_ATT)(torch.randn(2, SMALL_ATT.total_len, SMALL_ATT.dim))
    torch.testing.assert_close(
        out.square().mean(-1), torch.ones(2, SMALL_ATT.total_len), atol=1e-4, rtol=0
    )


def test_reasoning_net_adds_the_injection_then_runs_the_blocks():
    torch.manual_seed(0)
    f = ReasoningNet(replace(SMALL, layers=2))
    z, y, x = torch.randn(3, 2, SMALL.total_len, SMALL.dim).unbind(0)
    expected = f.blocks[1](f.blocks[0](z + (y + x)))
    assert torch.equal(f(z, y + x), expected)


def test_batch_rows_are_independent():
    torch.manual_seed(0)
    for cfg in (SMALL, SMALL_ATT):
        f = ReasoningNet(cfg)
        h, inj = torch.randn(2, 5, cfg.total_len, cfg.dim).unbind(0)
        torch.testing.assert_close(f(h, inj)[2:3], f(h[2:3], inj[2:3]), rtol=1e-5, atol=1e-5)


# -- embeddings, heads, initial state ----------------------------------------------------------


def test_embed_scales_tokens_and_puzzle_positions_by_sqrt_d():
    torch.manual_seed(0)
    trm = TRM(replace(SMALL, num_puzzle_identifiers=3))
    with torch.no_grad():
        trm.puzzle_emb.weight.normal_()
    tokens, ids = torch.randint(0, 11, (4, SMALL.seq_len)), torch.tensor([0, 2, 1, 2])
    x = trm.embed(tokens, ids)
    P, scale = SMALL.puzzle_emb_len, math.sqrt(SMALL.dim)
    assert x.shape == (4, SMALL.total_len, SMALL.dim)
    torch.testing.assert_close(x[:, P:], scale * trm.token_emb.weight[tokens])
    torch.testing.assert_close(x[:, 0], scale * trm.puzzle_emb.weight[ids])
    assert torch.equal(x[:, 1:P], torch.zeros(4, P - 1, SMALL.dim))


def test_embedding_inits():
    torch.manual_seed(0)
    trm = TRM(replace(SMALL, dim=512))
    assert torch.equal(trm.puzzle_emb.weight, torch.zeros(1, 512))
    std = trm.token_emb.weight.std().item()
    assert abs(std - 512**-0.5) < 0.1 * 512**-0.5
    emb = PuzzleEmbedding(2, 8, length=16)(torch.tensor([0, 1]))
    assert emb.shape == (2, 16, 8) and not emb.any()


def test_heads_init_and_shapes():
    torch.manual_seed(0)
    trm = TRM(SMALL)
    y = torch.randn(3, SMALL.total_len, SMALL.dim)
    assert trm.lm_head.bias is None and trm.q_head.bias is not None
    assert torch.equal(trm.q_head.weight, torch.zeros(2, SMALL.dim))
    q = trm.q_logits(y)
    assert q.dtype == torch.float32 and torch.equal(q, torch.full((3, 2), -5.0))
    logits = trm.logits(y)
    assert logits.shape == (3, SMALL.seq_len, SMALL.vocab_size)
    torch.testing.assert_close(logits, y[:, SMALL.puzzle_emb_len :] @ trm.lm_head.weight.T)


def test_initial_state_is_a_fixed_untrained_buffer():
    torch.manual_seed(0)
    trm = TRM(SMALL)
    names = {n for n, _ in trm.named_parameters()}
    assert "y_init" not in names and "z_init" not in names
    assert {"y_init", "z_init"} <= set(trm.state_dict())  # saved with the model
    y, z = trm.initial_state(batch_size=3)
    assert y.shape == z.shape == (3, SMALL.total_len, SMALL.dim)
    assert torch.equal(y, trm.y_init.expand_as(y)) and torch.equal(z, trm.z_init.expand_as(z))
    assert not torch.equal(trm.y_init, trm.z_init)
    y[0] = 0  # a materialised tensor: writing one row leaves the others and the buffer alone
    assert torch.equal(y[1, 0], trm.y_init)


def test_bf16_activations_with_fp32_weights():
    torch.manual_seed(0)
    trm = TRM(replace(SMALL_ATT, forward_dtype=torch.bfloat16))
    x = trm.embed(torch.randint(0, 11, (2, SMALL.seq_len)), torch.zeros(2, dtype=torch.long))
    y, z = trm.initial_state(2)
    z = trm.net(z, y + x)
    y = trm.net(y, z)
    assert x.dtype == y.dtype == torch.bfloat16
    assert trm.logits(y).dtype == torch.bfloat16 and trm.q_logits(y).dtype == torch.float32
    assert all(p.dtype == torch.float32 for p in trm.parameters())


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="mixer"):
        TRMConfig(mixer="conv")
    with pytest.raises(ValueError, match="attention"):
        TRMConfig(pos_encoding="rope")  # MLP-T has no queries to rotate
    with pytest.raises(ValueError, match="divisible"):
        TRMConfig(mixer="attention", dim=30, heads=8)


# -- parameter counts (construct the full networks, never run them) ----------------------------


def test_sudoku_mlp_t_matches_the_reference_count():
    cfg = SUDOKU_MLP_T
    assert (cfg.vocab_size, cfg.seq_len, cfg.dim, cfg.layers, cfg.expansion) == (11, 81, 512, 2, 4)
    assert (cfg.mixer, cfg.pos_encoding, cfg.puzzle_emb_len) == ("mlp_t", "none", 16)
    trm = TRM(cfg)
    block = 97 * 1024 + 512 * 97 + 512 * 3072 + 1536 * 512  # MLP-T over 97 positions + SwiGLU
    assert n_params(trm.net.blocks[0]) == block == 2_508_288
    assert n_params(trm.token_emb) == n_params(trm.lm_head) == 11 * 512
    assert n_params(trm.q_head) == 512 * 2 + 2
    assert trm.num_parameters() == 2 * block + 2 * 5632 + 1026 == 5_028_866
    assert trm.num_parameters(puzzle_emb=True) == 5_028_866 + 512


def test_attention_rope_count():
    trm = TRM(SUDOKU_ATTENTION)
    assert n_params(trm.net.blocks[0].mixer) == 4 * 512 * 512
    assert trm.num_parameters() == 6_828_034  # the reference's 6.83M
    assert round(TRM(MAZE_ATTENTION).num_parameters() / 1e6, 1) == 6.8


def test_maze_mlp_t_count():
    cfg = replace(MAZE_ATTENTION, mixer="mlp_t", pos_encoding="none")
    assert round(TRM(cfg).num_parameters() / 1e6, 1) == 18.8  # 18,795,522
