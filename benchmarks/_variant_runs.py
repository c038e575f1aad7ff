"""The variants of the reweighting benchmark and one stored JSON record per finished run.

A run is keyed by (preset, variant, seed, steps, set): ``record_path`` names its file, so a
stopped benchmark finds the runs that finished (and skips them) and records made at different
times or on different machines sit side by side and merge into one table.

>>> cfg = resolve("rimformer-kall", base_config("sudoku6-cpu", 450, []), seed=1)
>>> cfg.program, cfg.reweighter, cfg.k, cfg.seed, cfg.train_steps   # k = T * n = 2 * 3
('rimformer', 'lookback', 6, 1, 450)
>>> record_path(Path("r"), "sudoku6-cpu", 450, [], "trm", 0).as_posix()
'r/sudoku6-cpu-450steps/trm-s0.json'
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from rimppl.files import atomic_write
from rimppl.training.config import apply_overrides
from rimppl.training.metrics import read_records
from rimppl.training.presets import PRESETS
from rimppl.training.trainer import train

CURVE_POINTS = 6  # held-out evaluations per run (the learning curve; the last is the result)
ALL = "all"  # the lookback that holds the whole history of a supervision step (k = T * n)

# name -> the config fields that make the variant (everything else is the preset's).
VARIANTS: dict[str, dict] = {
    "trm": dict(program="trm", reweighter="identity"),
    "rima": dict(program="rima", reweighter="gated"),
    "rimformer-k1": dict(program="rimformer", reweighter="lookback", k=1),
    "rimformer-k4": dict(program="rimformer", reweighter="lookback", k=4),
    "rimformer-kall": dict(program="rimformer", reweighter="lookback", k=ALL),
    "hrm": dict(program="hrm", reweighter="identity"),
    **{f"ema-{a}": dict(program="rima", reweighter="ema", alpha=a) for a in (0.2, 0.4, 0.6, 0.8)},
    "learnable": dict(program="rima", reweighter="learnable"),
    "rima-z-only": dict(program="rima", reweighter="gated_z"),
    "rima-y-only": dict(program="rima", reweighter="gated_y"),
}

# The paper's questions: Q1 (a non-trivial Reweighter beats TRM) and Q3 (the lookback length)
# share one set of runs; Q2 is its appendix ablation (static vs dynamic, z_L / z_H only).
# TRM comes first in each: a partial seed still has its baseline.
GROUPS: dict[str, list[str]] = {
    "q13": ["trm", "rima", "rimformer-k1", "rimformer-k4", "rimformer-kall", "hrm"],
    "q2": [
        "trm",
        "rima",
        "ema-0.2",
        "ema-0.4",
        "ema-0.6",
        "ema-0.8",
        "learnable",
        "rima-z-only",
        "rima-y-only",
    ],  # fmt: skip
}
BASELINE = "trm"


def base_config(preset: str, steps: int, overrides: list[str]):
    """The preset with ``--set`` overrides and ``steps`` optimizer steps (0: the preset's),
    evaluated CURVE_POINTS times (the learning curve) unless ``eval_every`` is set, one
    thread, no checkpoints, fp32 unless ``bf16`` is set: ``bf16=auto`` picks bf16 on a CPU with
    bf16 units and fp32 elsewhere, so slices of one table run on two machines would mix
    precisions (and the time ratios with them)."""
    cfg = apply_overrides(PRESETS.build(preset), overrides)
    steps = steps or cfg.train_steps
    given = {o.split("=", 1)[0].strip() for o in overrides}
    if "eval_every" not in given:
        cfg = replace(cfg, eval_every=max(steps // CURVE_POINTS, 1))
    if "bf16" not in given:
        cfg = replace(cfg, bf16="off")
    return replace(cfg, train_steps=steps, progress=False, threads=1, checkpoint_every=0)


def resolve(variant: str, base, seed: int):
    """The config of one run: ``base`` with the variant's fields and the seed."""
    fields = dict(VARIANTS[variant])
    if fields.get("k") == ALL:
        fields["k"] = base.cycles * base.latent_steps
    return replace(base, seed=seed, **fields).validate()


def table_dir(root: Path, preset: str, steps: int, overrides: list[str]) -> Path:
    """The folder of one table's records; overrides add a short hash of their sorted text."""
    name = f"{preset}-{steps}steps"
    if overrides:
        name += "-set" + hashlib.sha1("\n".join(sorted(overrides)).encode()).hexdigest()[:8]
    return root / name


def record_path(root: Path, preset, steps, overrides, variant: str, seed: int) -> Path:
    return table_dir(root, preset, steps, overrides) / f"{variant}-s{seed}.json"


def curve(records: list[dict]) -> list[dict]:
    """Held-out metrics (after N_sup supervision steps) at every evaluation of a run."""
    rows = []
    for r in records:
        if r.get("kind") == "eval":
            row = {"step": r["step"], "eval_s": r["eval_s"], "weights": r["weights"]}
            rows.append(row | {m: r[m][-1] for m in r["metrics"]})
    return rows


def step_seconds(records: list[dict]) -> float:
    """The seconds spent in optimizer steps alone (no data set-up, no evaluation): the
    trainer logs samples / samples_per_s, cumulative over the run, at its last step."""
    last = [r for r in records if r.get("kind") == "train"][-1]
    return last["samples"] / last["samples_per_s"]


def run_one(key: dict, runs_root: str | None, keep: Path | None = None) -> dict:
    """Train one (variant, seed) of ``key`` and return its record (not yet stored).

    ``keep``: move the run folder (checkpoint, metrics, eval.csv) to ``keep/<variant>-s<seed>``
    afterwards, e.g. to evaluate the trained reasoners under SMC later; a folder already there
    is refused before training (never overwritten or mixed).
    """
    import torch

    kept = None if keep is None else Path(keep) / f"{key['variant']}-s{key['seed']}"
    if kept is not None and kept.exists():
        raise FileExistsError(f"{kept} exists: keep runs in a new --keep folder")

    torch.set_num_threads(1)
    base = base_config(key["preset"], key["steps"], key["set"])
    cfg = resolve(key["variant"], base, key["seed"])
    with tempfile.TemporaryDirectory(dir=runs_root) as tmp:
        run_dir = Path(tmp) / "run"
        load = os.getloadavg()
        t = time.perf_counter()
        summary = train(cfg, run_dir)
        wall = time.perf_counter() - t
        logged = read_records(run_dir / "metrics.jsonl")
        if kept is not None:
            kept.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(str(run_dir), str(kept))
    ev, points = summary["eval"], curve(logged)
    return {
        "key": key,
        "config": cfg.to_dict(),
        "metrics": ev["metrics"],
        "final": {m: ev[m][-1] for m in ev["metrics"]},
        "weights": summary["weights"],
        "bf16": summary["bf16"],  # the precision the run used, e.g. "off (off: fp32)"
        "curve": points,
        "wall_s": wall,  # the whole run: data, set-up, training, evaluations
        "eval_s": sum(p["eval_s"] for p in points),
        "train_s": step_seconds(logged),  # optimizer steps only: what a Reweighter costs
        "machine": {
            "host": platform.node(),
            "cpus": os.cpu_count(),
            "threads": 1,
            "load_before": load,
            "load_after": os.getloadavg(),
        },  # fmt: skip
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def store(path: Path, record: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, (json.dumps(record, indent=1) + "\n").encode())


def load_records(paths: list[Path]) -> list[dict]:
    """Every record under ``paths`` (files, or folders searched recursively)."""
    files = []
    for p in paths:
        p = Path(p)
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such record file or folder")
        files += sorted(p.rglob("*.json")) if p.is_dir() else [p]
    return [json.loads(f.read_text()) | {"_file": str(f)} for f in files]
