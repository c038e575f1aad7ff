"""``rimppl tabular``: the paper's TabRIM protocol on Cleveland and Ljubljana.

Per seed: a stratified split (25% test), the backend fitted once on the training rows, then
for each noise level a fraction of all observed test feature values replaced by random values
from each feature's *training* domain (:func:`rimppl.tasks.tabular.corrupt`). Scored with
AUC-ROC and AUC-PR (scikit-learn): the backend straight on the noisy rows ("direct", the
paper's TabPFN row) and TabRIM over the same backend, plus the backend on clean rows for
reference. The emission's rate is the protocol's noise level (the paper's known eps) or, with
``rate="em"``, estimated from the unlabelled noisy test rows by EM. At noise 0 TabRIM runs
with a rate of 0.01 (a rate of exactly 0 would pin every chain to the evidence).

Writes ``<out>/<dataset>_<backend>.csv`` (one row per seed x level x method),
``<out>/<dataset>_<backend>.md`` (mean +- std at the main level, the paper's numbers beside)
and ``<out>/<dataset>_<backend>.png`` (AUC vs noise), if matplotlib is installed.
"""

from __future__ import annotations

import csv
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from sklearn.metrics import average_precision_score, roc_auc_score
from tqdm import tqdm

from rimppl.models.tabular.conditionals import get_backend
from rimppl.models.tabular.emission import Emission
from rimppl.tabrim.machine import direct_predict, estimate_rate, tabrim_predict
from rimppl.tasks.tabular.table import Table, corrupt, stratified_split
from rimppl.tasks.tabular.uci import load_breast_cancer, load_cleveland

DATASETS = {
    "cleveland": (load_cleveland, "uci-heart-disease"),
    "ljubljana": (load_breast_cancer, "uci-breast-cancer-ljubljana"),
}
# The paper's table (TabPFN backend, 25% noise): (AUC-ROC, AUC-PR)
PAPER = {
    "cleveland": {"direct": (0.85, 0.83), "tabrim": (0.87, 0.84)},
    "ljubljana": {"direct": (0.63, 0.42), "tabrim": (0.74, 0.54)},
}
DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@dataclass
class Config:
    dataset: str = "cleveland"
    backend: str = "sklearn"
    backend_options: dict = field(default_factory=dict)
    seeds: int = 10
    noise: float = 0.25
    levels: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
    form: str = "folded"
    variant: str = "replace"
    rate: str | float = "protocol"  # "protocol", "em" or a number
    chains: int = 1
    burn_in: int = 5
    samples: int = 10
    data: str | None = None
    out: str = "results/tabular"


def load(dataset: str, data: str | os.PathLike | None) -> Table:
    if dataset not in DATASETS:
        raise ValueError(f"unknown dataset {dataset!r}; choose one of {sorted(DATASETS)}")
    loader, folder = DATASETS[dataset]
    root = Path(data or os.environ.get("RIMPPL_DATA", DEFAULT_DATA))
    return loader(root / folder if (root / folder).is_dir() else root)


def scores(y: np.ndarray, p: torch.Tensor) -> tuple[float, float]:
    p1 = p[:, 1].double().numpy()
    return float(roc_auc_score(y, p1)), float(average_precision_score(y, p1))


def run(cfg: Config) -> list[dict]:
    """All seeds x levels x methods; returns the CSV rows (and writes the files)."""
    torch.set_num_threads(1)  # the cores are shared
    table = load(cfg.dataset, cfg.data)
    backend = get_backend(cfg.backend, **cfg.backend_options)
    levels = sorted(set(cfg.levels) | {cfg.noise})
    rows: list[dict] = []
    bar = tqdm(total=cfg.seeds * len(levels), desc=f"{cfg.dataset}/{cfg.backend}", unit="run")
    for seed in range(cfg.seeds):  # seeds and noise levels: the protocol's replicates
        train, test = stratified_split(table, 0.25, seed)
        fitted = backend.fit(train)
        auc = scores(test.y, direct_predict(fitted, test.x, fill=train))
        rows.append(_row(cfg, seed, 0.0, "clean", auc, 0.0))
        for k, level in enumerate(levels):
            noisy, _ = corrupt(test, level, rng=1000 * seed + k, domain=train.domain())
            rows.append(_row(cfg, seed, level, "direct", _direct(fitted, noisy, train, test), 0))
            t0 = time.perf_counter()
            rate = _rate(cfg, fitted, train, noisy, level)
            emission = Emission.from_table(train, rate, variant=cfg.variant)
            p, _ = tabrim_predict(
                fitted,
                emission,
                noisy,
                fill=train,
                form=cfg.form,
                chains=cfg.chains,
                burn_in=cfg.burn_in,
                samples=cfg.samples,
            )
            rows.append(
                _row(cfg, seed, level, "tabrim", scores(test.y, p), time.perf_counter() - t0, rate)
            )
            bar.update()
    bar.close()
    write(cfg, rows)
    return rows


def _direct(fitted, noisy, train, test) -> tuple[float, float]:
    return scores(test.y, direct_predict(fitted, noisy, fill=train))


def _rate(cfg: Config, fitted, train: Table, noisy: np.ndarray, level: float) -> float:
    if cfg.rate == "em":
        return estimate_rate(fitted, train, noisy)
    if cfg.rate == "protocol":
        return max(level, 0.01)
    return float(cfg.rate)


def _row(cfg, seed, level, method, auc, seconds, rate=float("nan")) -> dict:
    return dict(
        dataset=cfg.dataset,
        backend=cfg.backend,
        form=cfg.form,
        seed=seed,
        noise=level,
        method=method,
        auc_roc=auc[0],
        auc_pr=auc[1],
        rate=rate,
        seconds=seconds,
    )


def summary(rows: list[dict], cfg: Config) -> str:
    """Markdown: mean +- std over seeds at the main noise level, the paper's numbers beside."""
    paper = PAPER.get(cfg.dataset, {})
    lines = [
        f"### {cfg.dataset}, backend {cfg.backend}, {cfg.form} TabRIM ({cfg.variant}, rate "
        f"{cfg.rate}), noise {cfg.noise:.0%}, {cfg.seeds} seeds, chains {cfg.chains}, "
        f"{cfg.burn_in} burn-in + {cfg.samples} kept sweeps",
        "",
        "| method | AUC-ROC | AUC-PR | paper (TabPFN backend) ROC / PR |",
        "|---|---|---|---|",
    ]
    for method, level in (("clean", 0.0), ("direct", cfg.noise), ("tabrim", cfg.noise)):
        sel = [r for r in rows if r["method"] == method and np.isclose(r["noise"], level)]
        roc = np.array([r["auc_roc"] for r in sel])
        pr = np.array([r["auc_pr"] for r in sel])
        ref = paper.get(method)
        ref_txt = f"{ref[0]:.2f} / {ref[1]:.2f}" if ref else "-"
        lines.append(
            f"| {method} | {roc.mean():.3f} ± {roc.std():.3f} | {pr.mean():.3f} ± "
            f"{pr.std():.3f} | {ref_txt} |"
        )
    return "\n".join(lines) + "\n"


def write(cfg: Config, rows: list[dict]) -> None:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"{cfg.dataset}_{cfg.backend}_{cfg.form}"
    with open(f"{stem}.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    text = summary(rows, cfg)
    Path(f"{stem}.md").write_text(text)
    print(text)
    plot(rows, f"{stem}.png", cfg)
    print(f"wrote {stem}.csv, {stem}.md")


def plot(rows: list[dict], path: str, cfg: Config) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: skipping the AUC-vs-noise plot")
        return
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    for ax, metric in zip(axes, ("auc_roc", "auc_pr"), strict=True):
        for method in ("direct", "tabrim"):
            sel = [r for r in rows if r["method"] == method]
            levels = sorted({r["noise"] for r in sel})
            vals = [[r[metric] for r in sel if r["noise"] == lv] for lv in levels]
            mean, std = np.array([np.mean(v) for v in vals]), np.array([np.std(v) for v in vals])
            ax.plot(levels, mean, marker="o", label=method)
            ax.fill_between(levels, mean - std, mean + std, alpha=0.2)
        ax.set_xlabel("fraction of test values replaced")
        ax.set_ylabel(metric.replace("_", "-").upper())
        ax.legend()
    fig.suptitle(f"{cfg.dataset}, {cfg.backend} backend, {cfg.form} TabRIM")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"wrote {path}")
