"""``rimppl tabular``: the paper's TabRIM protocol on a noisy table, with baselines.

Per seed: a stratified split (25% test, seeded by the seed), the backend fitted once on the
training rows, then for each noise level a fraction of all observed test feature values
replaced by random values from each feature's *training* domain
(:func:`rimppl.tasks.tabular.corrupt`). Every random draw is seeded from the run's seed: the
noise of (seed, level) and the Gibbs chains of (seed, level) come from their own seed
sequences, so a level's noise does not depend on which other levels are in the list, and the
same command gives the same numbers.

Methods, all on the same splits and noisy rows, scored with AUC-ROC and AUC-PR: ``clean`` (the
backend on the clean test rows), ``direct`` (the backend straight on the noisy rows: the
paper's TabPFN row), ``tabrim`` (TabRIM over the same backend), and the baselines of
:mod:`rimppl.tabrim.baselines` (``logreg``, ``logreg-aug``, ``impute-mask``). The emission's rate
is the noise level (the paper's known eps; 0.01 at noise 0, where a rate of 0 would pin the
chains to the evidence) or, with ``rate="em"``, estimated from the unlabelled noisy rows.

A training split in which a feature has no observed value drops that feature for the seed
(all methods alike) and says so in the log and the results. Results go to a run folder
(:class:`~rimppl.tabrim.runfolder.RunFolder`: locked, configuration recorded): one
``seed-NNN.csv`` per finished seed, written as it finishes, and after every seed the
aggregates ``results.csv``, ``summary.md`` (mean ± std over seeds at the main level, the
paired difference TabRIM − direct with its standard error, the share of the noise gap
recovered, lost seeds, notes), ``summary.json`` and ``auc_vs_noise.png``. A rerun of the same
configuration skips the finished seeds (``--seeds`` may grow: more seeds extend the run); a
seed that fails is recorded as lost (with its error) and retried by the next rerun.
"""

from __future__ import annotations

import csv
import io
import json
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from rimppl.models.tabular.conditionals import get_backend
from rimppl.models.tabular.emission import VARIANTS, Emission
from rimppl.models.tabular.extras import require
from rimppl.tabrim import baselines
from rimppl.tabrim.datasets import Source, load
from rimppl.tabrim.machine import (
    FORMS,
    DegenerateWeightsError,
    direct_predict,
    estimate_rate,
    tabrim_predict,
)
from rimppl.tabrim.runfolder import RunFolder, atomic_write_text, check_writable
from rimppl.tasks.base import TaskError
from rimppl.tasks.tabular.table import Table, corrupt, stratified_split

# The paper's table (TabPFN backend, 25% noise): (AUC-ROC, AUC-PR)
PAPER = {
    "cleveland": {"direct": (0.85, 0.83), "tabrim": (0.87, 0.84)},
    "ljubljana": {"direct": (0.63, 0.42), "tabrim": (0.74, 0.54)},
}
METHODS = ("clean", "direct", "tabrim") + baselines.BASELINES
FIELDS = ("seed", "noise", "method", "auc_roc", "auc_pr", "rate", "seconds", "ess", "dropped")
TEST_SIZE = 0.25
RESAMPLE = ("never", "adaptive", "always")


@dataclass
class Config:
    """One protocol run (see the module docstring); ``source`` says which table."""

    source: Source = field(default_factory=lambda: Source(dataset="cleveland"))
    backend: str = "sklearn"
    backend_options: dict = field(default_factory=dict)
    seeds: int = 10
    noise: float = 0.25
    levels: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
    form: str = "folded"
    variant: str = "replace"
    rate: str | float = "protocol"  # "protocol", "em" or a number in (0, 1)
    chains: int = 4  # benchmarks/tabrim_chains.py: 1 chain is noisier, 16 hardly better
    burn_in: int = 5
    samples: int = 10
    resample: str = "never"  # the weighted form's chains: never | adaptive | always
    min_ess: float = 5.0  # the weighted form: refuse a median ESS per row below this
    baselines: tuple[str, ...] = baselines.BASELINES
    augment_copies: int = 10
    out: str | None = None  # default: results/tabular/<name>_<backend>_<form>
    overwrite: bool = False
    plot: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        check_config(self)

    @property
    def all_levels(self) -> list[float]:
        return sorted(set(self.levels) | {self.noise})

    @property
    def out_dir(self) -> Path:
        name = f"{self.source.name}_{self.backend}_{self.form}"
        return Path(self.out) if self.out else Path("results/tabular") / name

    def record(self) -> dict:
        """What the results depend on: everything but where and how they are shown."""
        from rimppl import __version__

        rec = asdict(self)
        for key in ("out", "overwrite", "plot", "progress"):
            rec.pop(key)
        rec["levels"] = self.all_levels
        rec["baselines"] = list(self.baselines)
        rec["test_size"] = TEST_SIZE
        rec["rimppl_version"] = __version__
        return rec


def check_config(cfg: Config) -> None:
    """Refuse a configuration that cannot run, naming the option (before any work)."""
    if not isinstance(cfg.seeds, int) or cfg.seeds < 1:
        raise TaskError(f"--seeds must be an integer >= 1, got {cfg.seeds!r}")
    for name, level in [("--noise", cfg.noise)] + [("--levels", v) for v in cfg.levels]:
        if not isinstance(level, (int, float)) or not 0.0 <= level <= 1.0:
            raise TaskError(f"{name}: a noise level is a fraction in [0, 1], got {level!r}")
    if cfg.form not in FORMS:
        raise TaskError(f"--form must be one of {list(FORMS)}, got {cfg.form!r}")
    if cfg.resample not in RESAMPLE:
        raise TaskError(f"--resample must be one of {list(RESAMPLE)}, got {cfg.resample!r}")
    if cfg.variant not in VARIANTS:
        raise TaskError(f"--variant must be one of {list(VARIANTS)}, got {cfg.variant!r}")
    if cfg.rate not in ("protocol", "em"):
        if not isinstance(cfg.rate, (int, float)) or not 0.0 < cfg.rate < 1.0:
            raise TaskError(
                f"--rate must be 'protocol', 'em' or a number in (0, 1), got {cfg.rate!r}"
            )
    for name in ("chains", "samples"):
        if not isinstance(getattr(cfg, name), int) or getattr(cfg, name) < 1:
            raise TaskError(f"--{name} must be an integer >= 1")
    if not isinstance(cfg.min_ess, (int, float)) or cfg.min_ess < 0:
        raise TaskError(f"--min-ess must be a number >= 0, got {cfg.min_ess!r}")
    if not isinstance(cfg.burn_in, int) or cfg.burn_in < 0:
        raise TaskError("--burn-in must be an integer >= 0")
    unknown = sorted(set(cfg.baselines) - set(baselines.BASELINES))
    if unknown:
        raise TaskError(f"unknown baseline(s) {unknown}; choose from {list(baselines.BASELINES)}")
    if not isinstance(cfg.backend_options, dict):
        raise TaskError('--backend-options must be a JSON object, e.g. \'{"model": "boosting"}\'')


# -- seeding ------------------------------------------------------------------------------------
def level_key(level: float) -> int:
    """An integer naming a noise level (parts per million), for seed sequences."""
    return int(round(level * 1_000_000))


def stream(seed: int, level: float, purpose: int) -> np.random.SeedSequence:
    """The seed sequence of one (seed, level, purpose): independent of the other levels.

    Purposes: 0 the noise, 1 the Gibbs chains, 2 the augmentation copies, 3 EM.

    >>> a = np.random.default_rng(stream(3, 0.25, 0)).random()
    >>> a == np.random.default_rng(stream(3, 0.25, 0)).random() != \\
    ...     np.random.default_rng(stream(3, 0.3, 0)).random()
    True
    """
    return np.random.SeedSequence([seed, level_key(level), purpose])


def torch_seed(seq: np.random.SeedSequence) -> int:
    return int(seq.generate_state(1, dtype=np.uint64)[0] % (2**63 - 1))


# -- one seed ------------------------------------------------------------------------------------
def scores(y: np.ndarray, p1: np.ndarray | torch.Tensor) -> tuple[float, float]:
    """(AUC-ROC, AUC-PR) of scores P(class 1)."""
    metrics = require("sklearn.metrics", "tabular", "the AUC metrics of rimppl tabular")
    p1 = p1.double().numpy() if isinstance(p1, torch.Tensor) else np.asarray(p1, np.float64)
    return (
        float(metrics.roc_auc_score(y, p1)),
        float(metrics.average_precision_score(y, p1)),
    )


def split(table: Table, seed: int) -> tuple[Table, Table, list[str]]:
    """(train, test, dropped): features with no observed training value are dropped."""
    train, test = stratified_split(table, TEST_SIZE, seed)
    dropped = train.unobserved_features()
    if dropped:
        train, test = train.drop_features(dropped), test.drop_features(dropped)
    return train, test, dropped


def run_seed(cfg: Config, table: Table, backend, seed: int) -> tuple[list[dict], list[str]]:
    """The rows (one per level x method) and notes of one seed."""
    train, test, dropped = split(table, seed)
    notes = [f"seed {seed}: dropped {dropped}: no observed training value"] if dropped else []
    if train.n_features == 0:
        raise TaskError("no feature has an observed training value")
    fitted = backend.fit(train)
    drop = ";".join(dropped)
    rows = []

    def add(level, method, auc, seconds=0.0, rate=float("nan"), ess=float("nan")):
        rows.append(dict(seed=seed, noise=level, method=method, auc_roc=auc[0], auc_pr=auc[1],
                         rate=rate, seconds=seconds, ess=ess, dropped=drop))  # fmt: skip

    add(0.0, "clean", scores(test.y, direct_predict(fitted, test.x, fill=train)[:, 1]))
    domain = train.domain()
    for level in cfg.all_levels:  # the protocol's replicates
        rng = np.random.default_rng(stream(seed, level, 0))
        noisy, mask = corrupt(test, level, rng=rng, domain=domain)
        add(level, "direct", scores(test.y, direct_predict(fitted, noisy, fill=train)[:, 1]))
        t0 = time.perf_counter()
        rate = _rate(cfg, fitted, train, noisy, level, seed)
        emission = Emission.from_table(train, rate, variant=cfg.variant)
        p, res = tabrim_predict(
            fitted, emission, noisy, fill=train, form=cfg.form, chains=cfg.chains,
            burn_in=cfg.burn_in, samples=cfg.samples, seed=torch_seed(stream(seed, level, 1)),
            resample=cfg.resample, min_ess=cfg.min_ess,
        )  # fmt: skip
        ess = float(res.ess.median()) if cfg.form == "weighted" else float("nan")
        add(level, "tabrim", scores(test.y, p[:, 1]), time.perf_counter() - t0, rate, ess)
        for name in cfg.baselines:
            add(level, name, scores(test.y, _baseline(cfg, name, train, noisy, mask, seed, level)))
    return rows, notes


def _baseline(cfg, name, train, noisy, mask, seed, level) -> np.ndarray:
    if name == "logreg":
        return baselines.logreg(train, noisy)
    if name == "logreg-aug":
        rng = np.random.default_rng(stream(seed, level, 2))
        return baselines.logreg_augmented(train, noisy, level, rng, cfg.augment_copies)
    return baselines.impute_mask(train, noisy, mask, seed)


def _rate(cfg: Config, fitted, train: Table, noisy: np.ndarray, level: float, seed: int) -> float:
    if cfg.rate == "em":
        return estimate_rate(fitted, train, noisy, seed=torch_seed(stream(seed, level, 3)))
    if cfg.rate == "protocol":
        return max(level, 0.01)
    return float(cfg.rate)


# -- the run ---------------------------------------------------------------------------------
@dataclass
class Results:
    """What a run produced: all rows, lost seeds {seed: error}, notes, where it wrote."""

    rows: list[dict]
    lost: dict[int, str]
    notes: list[str]
    out: Path
    summary: dict


def run(cfg: Config) -> Results:
    """All seeds x levels x methods, resuming finished seeds; writes as it goes."""
    torch.set_num_threads(1)  # the cores are shared
    require("sklearn", "tabular", "rimppl tabular (metrics and baselines)")
    if cfg.plot:
        require("matplotlib", "plot", "the AUC-vs-noise plot (or pass --no-plot)")
    check_writable(cfg.out_dir)  # before any work
    backend = get_backend(cfg.backend, **cfg.backend_options)
    table, name, digest, notes = load(cfg.source)
    record = cfg.record() | {"dataset": name, "data_sha256": digest}
    say = print
    for note in notes:
        say(f"note: {note}")
    # More (or fewer) seeds extend (or show part of) the same run: each seed stands alone;
    # min_ess decides whether to refuse, not what a finished seed holds.
    ignore = ("seeds", "min_ess")
    with RunFolder(cfg.out_dir, record, overwrite=cfg.overwrite, ignore=ignore) as folder:
        rows, lost = [], {}
        bar = tqdm(total=cfg.seeds, desc=f"{name}/{cfg.backend}/{cfg.form}", unit="seed",
                   disable=not cfg.progress)  # fmt: skip
        for seed in range(cfg.seeds):  # seeds: the protocol's replicates
            done, failed = folder.file(f"seed-{seed:03d}.csv"), folder.file(f"seed-{seed:03d}.lost")
            if done.exists():
                rows.extend(read_rows(done.read_text()))
                notes.extend(_seed_notes(rows, seed))
                bar.update()
                continue
            try:
                seed_rows, seed_notes = run_seed(cfg, table, backend, seed)
            except DegenerateWeightsError:
                raise  # the configuration, not the seed: every seed would fail alike
            except Exception as err:  # noqa: BLE001 - a lost seed is reported, not fatal
                lost[seed] = f"{type(err).__name__}: {' '.join(str(err).split())}"
                folder.write_text(failed.name, lost[seed] + "\n\n" + traceback.format_exc())
                say(f"seed {seed} lost: {lost[seed]}")
            else:
                folder.write_text(done.name, write_rows(seed_rows))
                if failed.exists():
                    failed.unlink()
                rows.extend(seed_rows)
                for note in seed_notes:
                    say(f"note: {note}")
                notes.extend(seed_notes)
            summary = write_aggregates(folder.path, cfg, name, rows, lost, notes, record)
            bar.update()
        bar.close()
        if not rows:
            first = next(iter(lost.values()), "no seeds run")
            raise TaskError(f"every seed failed; the first: {first} (see {folder.path})")
        summary = write_aggregates(folder.path, cfg, name, rows, lost, notes, record)
        if cfg.plot:
            plot(rows, folder.path / "auc_vs_noise.png", name, cfg)
        say(markdown(summary))
        say(f"wrote {folder.path}/summary.md, results.csv, summary.json")
    return Results(rows, lost, notes, folder.path, summary)


def _seed_notes(rows: list[dict], seed: int) -> list[str]:
    dropped = next((r["dropped"] for r in rows if r["seed"] == seed and r["dropped"]), "")
    return (
        [f"seed {seed}: dropped {dropped.split(';')}: no observed training value"]
        if dropped
        else []
    )


def write_rows(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(FIELDS), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def read_rows(text: str) -> list[dict]:
    out = []
    for r in csv.DictReader(io.StringIO(text)):
        out.append({k: (r[k] if k in ("method", "dropped") else float(r[k])) for k in FIELDS})
        out[-1]["seed"] = int(out[-1]["seed"])
    return out


# -- aggregates ----------------------------------------------------------------------------------
def summarise(
    cfg: Config, name: str, rows: list[dict], lost: dict, notes: list, record: dict
) -> dict:
    """Mean ± std per method at the main level, paired TabRIM − direct, the gap recovered."""
    level = cfg.noise
    per = {}
    for method in METHODS:
        lv = 0.0 if method == "clean" else level
        sel = sorted((r for r in rows if r["method"] == method and np.isclose(r["noise"], lv)),
                     key=lambda r: r["seed"])  # fmt: skip
        if not sel:
            continue
        per[method] = {
            "seeds": [r["seed"] for r in sel],
            **{m: _stats([r[m] for r in sel]) for m in ("auc_roc", "auc_pr")},
        }
    out = {
        "dataset": name, "noise": level, "seeds_done": len({r["seed"] for r in rows}),
        "seeds_lost": {str(k): v for k, v in lost.items()}, "methods": per, "notes": notes,
        "config": record,
    }  # fmt: skip
    if "tabrim" in per and "direct" in per:
        out["paired"] = {}
        for m in ("auc_roc", "auc_pr"):
            t = _by_seed(rows, "tabrim", level, m)
            d = _by_seed(rows, "direct", level, m)
            c = _by_seed(rows, "clean", 0.0, m)
            common = sorted(set(t) & set(d))
            diff = np.array([t[s] - d[s] for s in common])
            se = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan")
            out["paired"][m] = {"mean": float(diff.mean()), "se": se, "n": len(diff)}
            gap = np.mean([c[s] for s in common]) - np.mean([d[s] for s in common])
            for stats in per.values():
                stats.setdefault("gap_recovered", {})[m] = (
                    float((stats[m]["mean"] - per["direct"][m]["mean"]) / gap) if gap > 0 else None
                )
    if "tabrim" in per:  # TabRIM against every other method, paired over the same seeds
        out["paired_vs"] = {}
        for method in per:
            if method in ("tabrim", "clean"):
                continue
            t, o = (
                _by_seed(rows, "tabrim", level, "auc_roc"),
                _by_seed(rows, method, level, "auc_roc"),
            )
            diff = np.array([t[s] - o[s] for s in sorted(set(t) & set(o))])
            se = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan")
            out["paired_vs"][method] = {"mean": float(diff.mean()), "se": se, "n": len(diff)}
    seconds = [
        r["seconds"] for r in rows if r["method"] == "tabrim" and np.isclose(r["noise"], level)
    ]
    ess = [r["ess"] for r in rows if r["method"] == "tabrim" and np.isclose(r["noise"], level)]
    out["tabrim_seconds"] = _stats(seconds) if seconds else None
    out["tabrim_median_ess"] = _stats(ess) if ess and not np.isnan(ess).all() else None
    out["levels"] = {
        method: {f"{lv:g}": float(np.mean([r["auc_roc"] for r in rows if r["method"] == method
                                           and np.isclose(r["noise"], lv)]))
                 for lv in cfg.all_levels}
        for method in METHODS if method != "clean" and any(r["method"] == method for r in rows)
    }  # fmt: skip
    return out


def _by_seed(rows, method, level, metric) -> dict[int, float]:
    return {
        r["seed"]: r[metric]
        for r in rows
        if r["method"] == method and np.isclose(r["noise"], level)
    }


def _stats(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    return {
        "mean": float(v.mean()),
        "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
        "n": int(v.size),
    }


LABELS = {
    "clean": "clean rows (backend, no noise)",
    "direct": "direct (backend on noisy rows)",
    "tabrim": "TabRIM",
    "logreg": "logistic regression",
    "logreg-aug": "logistic regression, noise-augmented",
    "impute-mask": "IterativeImputer + logreg (told the noise mask)",
}


def markdown(summary: dict) -> str:
    """The summary as a markdown table, the paper's numbers beside."""
    cfg = summary["config"]
    name, level = summary["dataset"], summary["noise"]
    paper = PAPER.get(name, {})
    lost = summary["seeds_lost"]
    lines = [
        f"### {name}: backend {cfg['backend']}, {cfg['form']} TabRIM ({cfg['variant']}, rate "
        f"{cfg['rate']}), noise {level:.0%}, {summary['seeds_done']} seeds"
        + (f" ({len(lost)} lost: {', '.join(lost)})" if lost else " (none lost)")
        + f", {cfg['chains']} chain(s), {cfg['burn_in']} burn-in + {cfg['samples']} kept sweeps"
        + (f", resample {cfg['resample']}" if cfg["form"] == "weighted" else ""),
        "",
        "| method | AUC-ROC | AUC-PR | gap recovered (ROC) | paper (TabPFN) ROC / PR |",
        "|---|---|---|---|---|",
    ]
    for method, st in summary["methods"].items():
        ref = paper.get(method)
        gap = (st.get("gap_recovered") or {}).get("auc_roc")
        gap_txt = "-" if gap is None or method == "clean" else f"{gap:+.0%}"
        ref_txt = f"{ref[0]:.2f} / {ref[1]:.2f}" if ref else "-"
        lines.append(
            f"| {LABELS.get(method, method)} | {_pm(st['auc_roc'])} | {_pm(st['auc_pr'])} | "
            f"{gap_txt} | {ref_txt} |"
        )
    if "paired" in summary:
        p = summary["paired"]
        roc, pr = p["auc_roc"], p["auc_pr"]
        lines += [
            "",
            "TabRIM − direct, paired over seeds (mean ± standard error): AUC-ROC "
            f"{roc['mean']:+.3f} ± {roc['se']:.3f}, AUC-PR {pr['mean']:+.3f} ± {pr['se']:.3f} "
            f"(n = {roc['n']}). Gap recovered: (method − direct) / (clean − direct).",
        ]
    vs = {m: d for m, d in summary.get("paired_vs", {}).items() if m != "direct"}
    if vs:
        parts = [f"{m} {d['mean']:+.3f} ± {d['se']:.3f}" for m, d in vs.items()]
        lines.append("TabRIM − baseline, AUC-ROC paired over seeds: " + ", ".join(parts) + ".")
    if summary.get("tabrim_seconds"):
        s = summary["tabrim_seconds"]
        lines.append(f"TabRIM time per run: {s['mean']:.2f} ± {s['std']:.2f} s.")
    if summary.get("tabrim_median_ess"):
        e = summary["tabrim_median_ess"]
        kept = cfg["chains"] * cfg["samples"]
        lines.append(f"Weighted form: median ESS per row {e['mean']:.1f} (of {kept} kept states).")
    levels = summary.get("levels", {})
    if levels:
        lvs = list(next(iter(levels.values())))
        lines += ["", "AUC-ROC by noise level:", "",
                  "| method | " + " | ".join(lvs) + " |", "|---|" + "---|" * len(lvs)]  # fmt: skip
        for method, vals in levels.items():
            lines.append(f"| {method} | " + " | ".join(f"{vals[lv]:.3f}" for lv in lvs) + " |")
    if summary["notes"]:
        lines += ["", "Notes:"] + [f"- {n}" for n in dict.fromkeys(summary["notes"])]
    return "\n".join(lines) + "\n"


def _pm(stats: dict) -> str:
    return f"{stats['mean']:.3f} ± {stats['std']:.3f}"


def write_aggregates(out: Path, cfg, name, rows, lost, notes, record) -> dict:
    summary = summarise(cfg, name, rows, lost, notes, record)
    atomic_write_text(out / "results.csv", write_rows(sorted(rows, key=lambda r: r["seed"])))
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out / "summary.md", markdown(summary))
    return summary


def plot(rows: list[dict], path: Path, name: str, cfg: Config) -> None:
    matplotlib = require("matplotlib", "plot", "the AUC-vs-noise plot (or pass --no-plot)")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, metric in zip(axes, ("auc_roc", "auc_pr"), strict=True):
        for method in METHODS[1:]:
            sel = [r for r in rows if r["method"] == method]
            if not sel:
                continue
            levels = sorted({r["noise"] for r in sel})
            vals = [[r[metric] for r in sel if r["noise"] == lv] for lv in levels]
            mean, std = np.array([np.mean(v) for v in vals]), np.array([np.std(v) for v in vals])
            ax.plot(levels, mean, marker="o", label=method)
            if method in ("direct", "tabrim"):
                ax.fill_between(levels, mean - std, mean + std, alpha=0.15)
        ax.set_xlabel("fraction of test values replaced")
        ax.set_ylabel(metric.replace("_", "-").upper())
        ax.legend(fontsize=7)
    fig.suptitle(f"{name}, {cfg.backend} backend, {cfg.form} TabRIM")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
