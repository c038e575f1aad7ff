"""Quality of PFN checkpoints against logistic regression and gradient boosting (ROC AUC).

    python benchmarks/pfn_quality.py                                   # the shipped checkpoint
    python benchmarks/pfn_quality.py --checkpoint old.safetensors new.safetensors --seeds 10

Real tables: Cleveland heart disease and Ljubljana breast cancer, stratified 75/25 splits over
``--seeds`` seeds (the split's seed), ROC AUC mean ± std over seeds; the PFN sees missing
cells as NaN in training *and* query rows (its missing marker), as the TabRIM backend does.
Synthetic: ``--synthetic`` held-out binary tables from the current prior (a seed never used
in training), 150 training and 100 test rows, mean ± std over tables. Baselines see the same
splits: logistic regression on standardised, median-imputed features with categoricals
one-hot (synthetic tables: the raw codes), and scikit-learn's HistGradientBoostingClassifier
(NaN native, categoricals marked as such on the real tables). Several checkpoints are
compared on the very same splits and tables.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import roc_auc_score
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from rimppl.models.tabular.pfn import PFN, load_pfn
from rimppl.models.tabular.pfn_prior import sample_tables
from rimppl.tabrim.data.sources import Source, load
from rimppl.tabrim.data.table import Table, stratified_split


def pfn_scores(model: PFN, x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray):
    """P(class 1) of the test rows, in context of the training rows (NaN kept)."""
    x = torch.as_tensor(np.r_[x_train, x_test], dtype=torch.float32)[None]
    y = torch.as_tensor(y_train, dtype=torch.long)[None]
    with torch.no_grad():
        return model(x, y, 2).softmax(-1)[0, :, 1].numpy()


def one_hot(x: np.ndarray, cats: list[int], card: np.ndarray) -> np.ndarray:
    """Numerics as they are, categoricals one-hot (all codes; missing: all zeros)."""
    cols = []
    for j in range(x.shape[1]):
        col = x[:, j]
        if j in cats:
            code = np.where(np.isnan(col), -1, col).astype(int)
            cols.append((code[:, None] == np.arange(card[j])).astype(float))
        else:
            cols.append(col[:, None])
    return np.concatenate(cols, 1)


def baseline_scores(name: str, x_tr, y_tr, x_te, cats: list[int], card: np.ndarray):
    if name == "logistic":
        z_tr, z_te = one_hot(x_tr, cats, card), one_hot(x_te, cats, card)
        med = np.nan_to_num(np.nanmedian(z_tr, 0))
        z_tr, z_te = np.where(np.isnan(z_tr), med, z_tr), np.where(np.isnan(z_te), med, z_te)
        model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000))
        return model.fit(z_tr, y_tr).predict_proba(z_te)[:, 1]
    mask = np.zeros(x_tr.shape[1], dtype=bool)
    mask[cats] = True
    model = HistGradientBoostingClassifier(categorical_features=mask, random_state=0)
    return model.fit(x_tr, y_tr).predict_proba(x_te)[:, 1]


def real_table(models: dict[str, PFN], table: Table, seeds: int) -> dict[str, list[float]]:
    aucs: dict[str, list[float]] = {name: [] for name in models} | {"logistic": [], "boosting": []}
    cats, card = table.categorical_indices(), table.cardinalities()
    for seed in range(seeds):
        train, test = stratified_split(table, 0.25, seed=seed)
        for name, model in models.items():
            p = pfn_scores(model, train.x, train.y, test.x)
            aucs[name].append(roc_auc_score(test.y, p))
        for name in ("logistic", "boosting"):
            p = baseline_scores(name, train.x, train.y, test.x, cats, card)
            aucs[name].append(roc_auc_score(test.y, p))
    return aucs


def synthetic_tables(models: dict[str, PFN], n_tables: int, seed: int = 12345):
    aucs: dict[str, list[float]] = {name: [] for name in models} | {"logistic": [], "boosting": []}
    g = torch.Generator().manual_seed(seed)
    done = 0
    while done < n_tables:
        n_features = int(torch.randint(2, 13, (1,), generator=g))
        batch = sample_tables(8, 250, n_features, generator=g)
        for x, y, c in zip(batch.x.numpy(), batch.y.numpy(), batch.n_classes, strict=True):
            tr, te = slice(0, 150), slice(150, None)
            if c != 2 or len(set(y[tr])) < 2 or len(set(y[te])) < 2:
                continue
            for name, model in models.items():
                aucs[name].append(roc_auc_score(y[te], pfn_scores(model, x[tr], y[tr], x[te])))
            for name in ("logistic", "boosting"):
                p = baseline_scores(name, x[tr], y[tr], x[te], [], np.zeros(n_features))
                aucs[name].append(roc_auc_score(y[te], p))
            done += 1
            if done == n_tables:
                break
    return aucs


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", nargs="*", default=[], help="default: the shipped one")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--synthetic", type=int, default=16, help="held-out prior tables")
    p.add_argument("--datasets", default="cleveland,ljubljana")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    models = {}
    for path in args.checkpoint or [None]:
        model, meta = load_pfn(path)
        name = "shipped" if path is None else Path(path).stem
        if name == "pfn" and path is not None:  # a run folder's pfn.safetensors: the run's name
            name = Path(path).resolve().parent.name
        models[name] = model
        print(f"{name}: {path or 'shipped'}: {meta.get('progress')}")
    start = time.time()
    rows = {}
    for dataset in args.datasets.split(","):
        rows[dataset] = real_table(models, load(Source(dataset=dataset))[0], args.seeds)
    if args.synthetic:
        rows[f"synthetic x{args.synthetic}"] = synthetic_tables(models, args.synthetic)
    names = list(next(iter(rows.values())))
    print(f"\nROC AUC, mean ± std ({args.seeds} split seeds; synthetic: over tables)")
    print(f"{'table':<16}" + "".join(f"{m:>20}" for m in names))
    for table, aucs in rows.items():
        cells = "".join(f"{np.mean(a):>12.3f} ± {np.std(a):.3f}" for a in aucs.values())
        print(f"{table:<16}{cells}")
    print(f"\n({time.time() - start:.0f} s)")


if __name__ == "__main__":
    main()
