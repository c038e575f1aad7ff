"""One TRM Sudoku training step, rimppl vs the reference TinyRecursiveModels code, one process.

The reference (github.com/SamsungSAILMontreal/TinyRecursiveModels, studied at commit e7b6871)
is not part of this repository and nothing of it is copied here: export it to a folder outside
the project and pass that folder as ``--reference``; this script puts the folder on
``sys.path`` and imports its ``TinyRecursiveReasoningModel_ACTV1`` (the ACT wrapper around
the TRM network) and its ``ACTLossHead`` (stablemax loss + halting BCE + metrics).

Imports: the two reference modules need only torch, pydantic and einops (its flash-attention
import is commented out upstream, and the CUDA-only ``adam_atan2`` is imported by its
``pretrain.py`` alone, which is not imported), so nothing is stubbed. Both sides use
``torch.optim.AdamW`` (same lr, betas, weight decay) for the network, so the optimizer is not
what differs; the puzzle embedding gets each side's own SignSGD (the reference's sparse one,
ours dense), as each side trains it.

Contenders, on the SAME batch (one fixed batch refills every halted row on both sides):

- ours: ``rimppl.training.trainer.Trainer.train_step`` with the preset's config, AdamW, no
  EMA (the reference's EMA lives outside its step), fp32, warmup 0; compiled: ``compile=on``.
- reference: ``ACTLossHead(TinyRecursiveReasoningModel_ACTV1)`` called as its
  ``pretrain.train_batch`` does (forward with the ACT carry, ``(loss / B).backward()``,
  optimizer steps, ``zero_grad``), with ``forward_dtype=float32``; compiled: ``torch.compile``
  of the whole loss head, as its ``pretrain.py`` does.

Before timing, the reference networks are given our initial weights (a name-by-name map whose
shapes must agree) and one step of each is compared: the loss, every gradient and every
updated weight. Then the four contenders alternate (``_timing.median_wall_and_cpu``) and the
medians and ratios (reference / ours: above 1 means ours is faster) are printed, in wall-clock
and in CPU time (which leaves out what other processes on a shared machine took), and the
line the issue's target reads: ours as the preset runs it (its ``compile=auto`` decided on its
``train_steps``: compiled for sudoku6-cpu and sudoku-paper) against each reference step.

    python benchmarks/trm_vs_reference.py --reference /path/to/TinyRecursiveModels
    python benchmarks/trm_vs_reference.py --reference DIR --preset sudoku-paper --batch 8

Default: the ``sudoku6-cpu`` preset (6x6 Sudoku, MLP-T D=96, 2 layers, T=2, n=3, N_sup=6,
batch 64): seconds per step, a few minutes in all with compiling.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from _timing import median_wall_and_cpu, parse_with_threads  # noqa: E402

from rimppl.tasks.base import Batch  # noqa: E402
from rimppl.training.compiling import decide_compile  # noqa: E402
from rimppl.training.presets import PRESETS  # noqa: E402
from rimppl.training.trainer import Trainer  # noqa: E402

HOW_TO_GET = (
    "trm_vs_reference.py: error: no TinyRecursiveModels folder at --reference {dir!r}: "
    "clone it outside the project (git clone "
    "https://github.com/SamsungSAILMontreal/TinyRecursiveModels /tmp/ref-trm) "
    "and pass --reference /tmp/ref-trm"
)


def import_reference(folder: Path):
    """(model class, loss head class) from the reference folder, imported from that folder."""
    sys.path.insert(0, str(folder))
    models = importlib.import_module("models")
    if not str(Path(models.__path__[0]).resolve()).startswith(str(folder.resolve())):
        raise SystemExit(f"'models' resolved to {models.__path__[0]}, not the reference's")
    trm = importlib.import_module("models.recursive_reasoning.trm")
    losses = importlib.import_module("models.losses")
    return trm.TinyRecursiveReasoningModel_ACTV1, losses.ACTLossHead


class FixedStream:
    """A data stream that always draws the first n rows of one batch."""

    def __init__(self, batch: Batch):
        self.batch = batch

    def draw(self, n: int, step: int, rank: int = 0) -> Batch:
        return Batch(*(t[:n] for t in self.batch))


def our_trainer(cfg, compile_: str, batch: Batch) -> Trainer:
    trainer = Trainer(replace(cfg, compile=compile_), None)
    trainer.stream = FixedStream(batch)
    return trainer


def reference_config(cfg, meta) -> dict:
    """The reference's model config for our TrainConfig (MLP-T, no position encoding)."""
    if cfg.mixer != "mlp_t" or cfg.pos_encoding != "none":
        raise SystemExit(f"this benchmark compares the Sudoku MLP-T net, not {cfg.mixer}")
    return dict(
        batch_size=cfg.batch_size, seq_len=meta.seq_len, vocab_size=meta.vocab_size,
        num_puzzle_identifiers=meta.num_puzzle_identifiers, puzzle_emb_ndim=cfg.dim,
        puzzle_emb_len=cfg.puzzle_emb_len, H_cycles=cfg.cycles, L_cycles=cfg.latent_steps,
        H_layers=0, L_layers=cfg.layers, hidden_size=cfg.dim, expansion=cfg.expansion,
        num_heads=cfg.heads, pos_encodings="none", halt_max_steps=cfg.max_sup_steps,
        halt_exploration_prob=cfg.exploration_prob, forward_dtype="float32", mlp_t=True,
        no_ACT_continue=True,
    )  # fmt: skip


def weight_pairs(trm, ref_inner) -> list[tuple[str, torch.Tensor, torch.Tensor]]:
    """(name, ours, reference) for every weight and fixed state; shapes must agree."""
    pairs = [
        ("token_emb", trm.token_emb.weight, ref_inner.embed_tokens.embedding_weight),
        ("puzzle_emb", trm.puzzle_emb.weight, ref_inner.puzzle_emb.weights),
        ("lm_head", trm.lm_head.weight, ref_inner.lm_head.weight),
        ("q_head.w", trm.q_head.weight, ref_inner.q_head.weight),
        ("q_head.b", trm.q_head.bias, ref_inner.q_head.bias),
        ("y_init", trm.y_init, ref_inner.H_init),
        ("z_init", trm.z_init, ref_inner.L_init),
    ]
    ours_blocks, ref_blocks = trm.net.blocks, ref_inner.L_level.layers
    if len(ours_blocks) != len(ref_blocks):
        raise SystemExit(f"layers differ: {len(ours_blocks)} vs {len(ref_blocks)}")
    for i, (a, b) in enumerate(zip(ours_blocks, ref_blocks, strict=True)):
        for part, ma, mb in (("mixer", a.mixer.swiglu, b.mlp_t), ("mlp", a.mlp, b.mlp)):
            for proj in ("gate_up_proj", "down_proj"):
                wa, wb = getattr(ma, proj).weight, getattr(mb, proj).weight
                pairs.append((f"block{i}.{part}.{proj}", wa, wb))
    for name, a, b in pairs:
        if a.shape != b.shape:
            raise SystemExit(f"{name}: ours {tuple(a.shape)} vs reference {tuple(b.shape)}")
    return pairs


class ReferenceStep:
    """The reference's training step (its pretrain.train_batch, on CPU, AdamW)."""

    def __init__(self, model_cls, head_cls, ref_cfg, cfg, batch: dict, compiled: bool):
        self.model = model_cls(ref_cfg)
        self.head = head_cls(self.model, loss_type="stablemax_cross_entropy")
        self.head.train()
        self.batch, self.B = batch, cfg.batch_size
        emb_opt = importlib.import_module("models.sparse_embedding")
        self.optimizers = [
            emb_opt.CastedSparseEmbeddingSignSGD_Distributed(
                self.model.puzzle_emb.buffers(), lr=cfg.emb_lr,
                weight_decay=cfg.emb_weight_decay, world_size=1,
            ),
            torch.optim.AdamW(self.head.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay,
                              betas=(cfg.beta1, cfg.beta2)),
        ]  # fmt: skip
        self.carry = self.head.initial_carry(batch)
        self.call = torch.compile(self.head) if compiled else self.head
        self.last_loss, self.keep_grads, self.grads = None, False, {}

    def __call__(self) -> None:
        self.carry, loss, _metrics, _, _ = self.call(
            carry=self.carry, batch=self.batch, return_keys=[]
        )
        ((1 / self.B) * loss).backward()
        self.last_loss = loss.detach() / self.B
        if self.keep_grads:  # for the check only: the grads zero_grad is about to drop
            self.grads = {id(p): p.grad.clone() for p in self.head.parameters()}
        for opt in self.optimizers:
            opt.step()
            opt.zero_grad()


def check_same(trainer: Trainer, ref: ReferenceStep) -> float:
    """One step of each from the same weights: max |diff| of loss, grads, updated weights."""
    rec = trainer.train_step()
    ref.keep_grads = True
    ref()
    ref.keep_grads = False
    ref_loss = ref.last_loss.item()
    pairs = weight_pairs(trainer.model.trm, ref.model.inner)
    worst_g = max(
        (a.grad - ref.grads[id(b)]).abs().max().item()
        for _, a, b in pairs
        if isinstance(b, torch.nn.Parameter) and a.grad is not None
    )
    worst_w = max((a - b).abs().max().item() for _, a, b in pairs)
    dl = abs(rec["loss"] - ref_loss)
    print(f"check, one step from the same weights: loss ours {rec['loss']:.6f} reference "
          f"{ref_loss:.6f} (|diff| {dl:.2g}); max |diff| grads {worst_g:.2g}, "
          f"weights after the update {worst_w:.2g}")  # fmt: skip
    return max(dl, worst_g, worst_w)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", default="", help="the exported reference folder")
    parser.add_argument("--preset", default="sudoku6-cpu", help="our preset to mirror")
    parser.add_argument("--batch", type=int, default=None, help="batch size (preset's if unset)")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--warmup", type=int, default=3, help="untimed rounds (compiles first)")
    parser.add_argument("--no-compile", action="store_true", help="eager vs eager only")
    args = parse_with_threads(parser)
    folder = Path(args.reference)
    if not args.reference or not (folder / "models" / "recursive_reasoning" / "trm.py").is_file():
        print(HOW_TO_GET.format(dir=args.reference))
        sys.exit(2)
    model_cls, head_cls = import_reference(folder)
    cfg = PRESETS.build(args.preset)
    cfg = replace(cfg, optimizer="adamw", ema_rate=0.0, bf16="off", warmup=0, eval_every=0,
                  checkpoint_every=0, progress=False, threads=args.threads,
                  batch_size=args.batch or cfg.batch_size,
                  # the test split is never used here: a small one is built fast
                  task_options={**cfg.task_options, "test_size": 8})  # fmt: skip
    first = Trainer(replace(cfg, compile="off"), None)
    meta = first.meta
    batch = first.stream.draw(cfg.batch_size, 1, 0)
    ref_batch = {"inputs": batch.inputs, "labels": batch.labels,
                 "puzzle_identifiers": batch.puzzle_ids.to(torch.int32)}  # fmt: skip
    if meta.ignore_label is not None:
        ref_batch["labels"] = batch.labels.masked_fill(batch.labels == meta.ignore_label, -100)
    ref_cfg = reference_config(cfg, meta)
    ours = {"eager": first}
    ours["eager"].stream = FixedStream(batch)
    refs = {"eager": ReferenceStep(model_cls, head_cls, ref_cfg, cfg, ref_batch, False)}
    if not args.no_compile:
        ours["compiled"] = our_trainer(cfg, "on", batch)
        refs["compiled"] = ReferenceStep(model_cls, head_cls, ref_cfg, cfg, ref_batch, True)
    n_ours = first.model.trm.num_parameters()
    n_ref = sum(p.numel() for p in refs["eager"].head.parameters())
    for key, ref in refs.items():  # our initial weights into every reference copy
        with torch.no_grad():
            for _, a, b in weight_pairs(ours[key].model.trm, ref.model.inner):
                b.copy_(a)
    calls = cfg.cycles * (cfg.latent_steps + 1)
    print(f"preset {args.preset}: MLP-T D={cfg.dim}, {cfg.layers} layers, seq {meta.seq_len}"
          f"+{cfg.puzzle_emb_len}, vocab {meta.vocab_size}, T={cfg.cycles}, n={cfg.latent_steps}"
          f" ({calls} net calls), N_sup={cfg.max_sup_steps}, batch {cfg.batch_size}, fp32, "
          f"AdamW, {torch.get_num_threads()} thread(s), torch {torch.__version__}")  # fmt: skip
    print(f"parameters (without the puzzle embedding): ours {n_ours:,}, reference {n_ref:,}")
    if n_ours != n_ref:
        raise SystemExit("the two networks differ in size")
    diff = check_same(ours["eager"], refs["eager"])
    if diff > 1e-4:
        raise SystemExit(f"the two steps differ by {diff:.3g}: not the same computation")
    contenders = {}
    for key in ours:
        contenders[f"ours {key}"] = ours[key].train_step
        contenders[f"reference {key}"] = refs[key]
    t0 = time.perf_counter()
    for key in ours:  # compile (or warm) outside the timed rounds
        ours[key].train_step()
        refs[key]()
    print(f"first rounds (compiling): {time.perf_counter() - t0:.1f} s")
    wall, cpu = median_wall_and_cpu(contenders, args.repeats, warmup=args.warmup)
    print(
        f"medians over {args.repeats} alternating repeats, s/step wall-clock | CPU time "
        "(process_time: without the time other processes took); ratio = reference / ours"
    )
    print(f"{'':>9} {'ours':>9} {'reference':>10} {'ratio':>7} | {'ours':>7} {'reference':>9} "
          f"{'ratio':>6}")  # fmt: skip
    for key in ours:
        a, b = f"ours {key}", f"reference {key}"
        print(f"{key:>9} {wall[a]:9.4f} {wall[b]:10.4f} {wall[b] / wall[a]:6.2f}x | "
              f"{cpu[a]:7.4f} {cpu[b]:9.4f} {cpu[b] / cpu[a]:5.2f}x")  # fmt: skip
    # The target is our step as a user runs the preset: its own compile choice
    # (auto decides on the preset's train_steps), against each reference step.
    preset = PRESETS.build(args.preset)
    decision = decide_compile(preset.compile, steps=preset.train_steps, device=torch.device("cpu"))
    key = "compiled" if decision.enabled else "eager"
    if key in ours:
        for ref_key in refs:
            r = f"reference {ref_key}"
            print(f"ours as the preset runs it ({key}: compile={decision}) vs {r}: "
                  f"{wall[r] / wall[f'ours {key}']:.2f}x wall, "
                  f"{cpu[r] / cpu[f'ours {key}']:.2f}x CPU")  # fmt: skip
    if "compiled" in ours:
        print(f"graphs compiled by ours: {ours['compiled'].compiled_graphs()}")


if __name__ == "__main__":
    main()
