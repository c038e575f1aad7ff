"""Scoring particle runs, and SMC against its baselines at equal network calls.

>>> import torch
>>> from rimppl.tasks import TASKS
>>> from rimppl.models.trm import TRMConfig
>>> from rimppl.training.reasoner import Reasoner
>>> task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=4)
>>> meta = task.meta
>>> r = Reasoner("trm", TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16,
...                               layers=1, puzzle_emb_len=1), cycles=1, steps=1)
>>> rows = compare(r, task, task.test_split(), ParticleConfig(particles=4), sup_steps=2)
>>> sorted({(row["method"], row["calls"]) for row in rows})
[('independent', 16), ('smc', 16), ('unroll', 4), ('unroll', 16)]
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from rimppl.evaluation.particles import (
    ParticleConfig,
    ParticleResult,
    network_calls,
    run_particles,
)
from rimppl.evaluation.unroll import predict


def score_particles(task, split, result: ParticleResult) -> dict[str, dict[str, float]]:
    """{decoder: task metrics} of a particle run's answers."""
    return {d: task.score(split, a, result.q_halt[d]) for d, a in result.answers.items()}


# The fields of a result row that say what ran; the rest of a row is the task's metrics.
ROW_FIELDS = ("method", "decoder", "particles", "weight", "calls")
# What a particle row adds after the task's metrics: some_particle_verified (with a verifier:
# the share of problems where some particle's answer verifies), distinct_answers (mean
# distinct final answers among the K), mean_ess and resampled_steps (with weights).
DIAGNOSTIC_FIELDS = ("some_particle_verified", "distinct_answers", "mean_ess", "resampled_steps")


# The particle settings a row records (results.json), beside the weight and K.
SETTING_FIELDS = (
    "noise",
    "noise_decay",
    "init_noise",
    "noise_on",
    "init_on",
    "form",
    "lam",
    "temper",
    "temper_start",
    "move_steps",
    "soft",
    "resample",
    "ess_threshold",
    "every",
    "seed",
)


def row_settings(cfg: ParticleConfig) -> dict[str, Any]:
    """The settings of ``cfg`` a result row carries (``SETTING_FIELDS``)."""
    return {f: getattr(cfg, f) for f in SETTING_FIELDS}


def compare(
    reasoner,
    task,
    split,
    cfg: ParticleConfig,
    *,
    sup_steps: int,
    cycles: int | None = None,
    steps: int | None = None,
    batch_size: int = 16,
    eval_batch_size: int = 256,
    progress: bool = False,
    baselines: bool = True,
    results: dict[str, ParticleResult] | None = None,
) -> list[dict[str, Any]]:
    """SMC against its baselines at equal network calls, on one split (``baselines=False``:
    the SMC rows only).

    Rows: the deterministic unroll (``sup_steps``, and K x ``sup_steps`` supervision steps:
    the same calls as K particles), K independent noisy runs with every selection rule, and
    SMC with ``cfg``'s weight and every SMC decoder. Each row: method, decoder, particles,
    weight, network calls per problem, the task's metrics (and, with a verifier, the share of
    problems where some particle's answer verifies). ``results``, when given, receives
    each particle run's :class:`ParticleResult` by method ("independent", "smc").
    """
    cfg.validate(task)  # once: the runs below take it as checked
    cycles, steps = reasoner.compute(cycles, steps)
    K = cfg.particles
    rows: list[dict[str, Any]] = []
    for mult in sorted({1, K}) if baselines else ():
        preds, q = predict(
            reasoner,
            split,
            sup_steps=mult * sup_steps,
            batch_size=eval_batch_size,
            cycles=cycles,
            steps=steps,
        )
        rows.append(
            dict(
                method="unroll",
                decoder=f"{mult * sup_steps} steps",
                particles=1,
                weight="-",
                calls=network_calls(mult * sup_steps, cycles, steps, 1),
                **task.score(split, preds[-1], q[-1]),
            )
        )
    plain = dict(temper="none", temper_start=0.0, move_steps=0, soft=0.0)  # nothing to steer
    runs = [("independent", replace(cfg, weight="none", resample="never", **plain))]
    runs = (runs if baselines else []) + [("smc", cfg)]
    for method, c in runs:
        res = run_particles(
            reasoner,
            task,
            split,
            c,
            sup_steps=sup_steps,
            cycles=cycles,
            steps=steps,
            batch_size=batch_size,
            progress=progress,
            checked=True,
            rank_by=cfg.rank_weight(task),  # both runs rank answers across steps alike
        )
        if results is not None:
            results[method] = res
        for decoder, metrics in score_particles(task, split, res).items():
            row = dict(
                method=method,
                decoder=decoder,
                particles=K,
                weight=c.weight,
                calls=res.calls_per_problem,
                **metrics,
            )
            row["settings"] = row_settings(c)
            if res.any_verified is not None:
                row["some_particle_verified"] = res.any_verified.double().mean().item()
            row["distinct_answers"] = res.distinct.double().mean().item()
            if res.ess.numel():
                row["mean_ess"] = res.ess.mean().item()
                row["resampled_steps"] = res.resampled.double().sum(0).mean().item()
            rows.append(row)
    return rows


__all__ = [
    "DIAGNOSTIC_FIELDS",
    "ROW_FIELDS",
    "SETTING_FIELDS",
    "compare",
    "row_settings",
    "score_particles",
]
