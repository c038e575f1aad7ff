"""How much of the noise gap TabRIM could recover: its draws read other ways, and the ceiling.

    python benchmarks/tabrim_gap.py --seeds 20                      # Cleveland, resumable
    python benchmarks/tabrim_gap.py --source suite:pima --seeds 5
    python benchmarks/tabrim_gap.py --from-results                  # print what is done

The protocol of ``rimppl tabular`` (25% noise, sklearn backend, folded form, the same split,
noise and chain seeds, so ``tabrim`` here is the protocol's TabRIM row of the first defaults,
``--chains 4 --burn-in 5 --samples 10 --backend-options '{"target_C": 1.0}'``, to the last
digit, ``tabrim-x4`` that of ``--backend-options '{"target_C": 1.0}'`` and ``tabrim-x4-tcv``
today's default), and
per seed every variant on the same noisy test rows:

- ``tabrim``: the first default (``LEGACY_GIBBS``), P(Y | x) averaged over the 4 chains x 10
  kept sweeps per row, after 5 burn-in sweeps (``tabrim_predict``, as the protocol calls it);
- ``tabrim-x8``: 8 times the draws (16 chains x 20 kept sweeps, 10 burn-in);
- ``tabrim-x4`` / ``tabrim-x2``: 8 / 4 chains x 20 kept sweeps, 10 burn-in (4x / 2x the
  sweeps of the first default; x4 is the default since);
- ``tabrim-x4-tcv``: x4 with the target model's C chosen by inner cross-validated
  log-likelihood on the training rows (``--backend-options '{"target_C": "cv"}'``); its own
  ``direct-tcv`` and ``clean-tcv`` rows are the same backend's, for its own gap;
- ``tabrim-x4-tcvw``: the same with the C grid widened a step each way (``WIDE_GRID``, 0.01 to
  10: the default's 0.03 and 3 were its choice on 6 of the 10 suite tables), with its own
  ``direct-tcvw`` / ``clean-tcvw`` rows;
- ``tabrim-b45``: the default's draws after 45 burn-in sweeps instead of 5 (whether the chains
  had converged);
- ``aware-in`` / ``aware-oof``: a noise-aware target model: ``--copies`` noisy copies of the
  training rows (the protocol's channel), denoised by the chains (of the conditionals fitted
  on all training rows / out of fold, 5 folds), a logistic regression fitted on their kept
  states (each row's draws weighted to one row), averaged over the test rows' draws;
- ``soft``: the target model on each test row's posterior-mean design (probability-weighted
  one-hot codes) instead of averaging over draws;
- ``told-all`` / ``told-numeric`` / ``told-categorical``: the chains *told the noise mask*
  (replaced cells become missing) of all cells / numeric cells / categorical cells: no
  deployable method knows the mask, so ``told-all`` bounds what denoising with these
  conditionals can recover, and the two halves say which kind's cells cost most;
- ``logreg-aug`` and ``impute-mask``: the protocol's baselines, for reference.

``--suite-verdict VARIANT`` prints the suite table of ``benchmarks/tabrim_suite.py`` (its
``fixed`` runs, ``--suite``) with TabRIM's AUC-ROC replaced seed by seed by the variant's: the
same splits and noise, so the baselines need no rerun; a seed whose ``tabrim`` here differs
from the suite's TabRIM row is refused (not the same protocol).

Nothing reads a test label except the scores. Gap recovered = (method - direct) /
(clean - direct), with the backend's own clean and direct rows. Each finished seed is one JSON
file in ``<out>/<name>/``; a rerun skips it. Requires the sklearn backend's linear target (the
design of a state is its encoder's).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import StratifiedKFold

sys.path.insert(0, str(Path(__file__).parent))
import _tabrim_seeds  # noqa: E402

from rimppl.models.tabular.conditionals import get_backend  # noqa: E402
from rimppl.models.tabular.emission import Emission
from rimppl.tabrim import baselines
from rimppl.tabrim.data.sources import load
from rimppl.tabrim.data.table import CATEGORICAL, corrupt
from rimppl.tabrim.machine import LEGACY_GIBBS, direct_predict, tabrim_predict, tabrim_states
from rimppl.tabrim.protocol.seed import scores, split, stream, torch_seed

LEVEL = 0.25
VARIANTS = (
    "clean",
    "direct",
    "tabrim",
    "tabrim-x8",
    "tabrim-x4",
    "tabrim-x2",
    "tabrim-x4-tcv",
    "direct-tcv",
    "clean-tcv",
    "tabrim-x4-tcvw",
    "direct-tcvw",
    "clean-tcvw",
    "tabrim-b45",
    "aware-in",
    "aware-oof",
    "soft",
    "told-all",
    "told-numeric",
    "told-categorical",
    "logreg-aug",
    "impute-mask",
)  # the Gibbs settings of the tabrim-* variants (tabrim: the first default, LEGACY_GIBBS)
GIBBS = {
    "tabrim": LEGACY_GIBBS,
    "tabrim-x8": dict(chains=16, burn_in=10, samples=20),
    "tabrim-x4": dict(chains=8, burn_in=10, samples=20),
    "tabrim-x2": dict(chains=4, burn_in=10, samples=20),
    "tabrim-b45": LEGACY_GIBBS | dict(burn_in=45),
}
# fmt: skip
WIDE_GRID = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0)  # tabrim-x4-tcvw's: C_GRID and a step each way


def design(fitted, states: torch.Tensor) -> torch.Tensor:
    """(..., K) the target model's design of states (..., F)."""
    cols = fitted.target_head.cols
    flat = fitted.encoder(states.reshape(-1, states.shape[-1]), None)[:, cols]
    return flat.reshape(*states.shape[:-1], len(cols))


def mean_p1(model, z: torch.Tensor) -> np.ndarray:
    """(B,) P(class 1) of a fitted model averaged over the draws of z (S, B, C, K)."""
    s, b, c, k = z.shape
    p = model.predict_proba(z.reshape(-1, k).double().numpy())[:, 1]
    return p.reshape(s, b, c).mean((0, 2))


def aware_target(fitted, states: torch.Tensor, y: np.ndarray) -> LogisticRegression:
    """The target model fitted on the kept states (S, N, C, F) of noisy training rows with
    labels y (N,); each row's S x C draws weigh one row together (the clean fit's C)."""
    s, n, c, _ = states.shape
    z = design(fitted, states).permute(1, 0, 2, 3).reshape(n * s * c, -1)
    w = np.full(n * s * c, 1.0 / (s * c))
    model = LogisticRegression(C=fitted.target_head.est.C, max_iter=2000)
    return model.fit(z.double().numpy(), np.repeat(y, s * c), sample_weight=w)


def one_seed(table, seed: int, copies: int, wanted: set[str]) -> dict[str, float]:
    """The AUC-ROC of each wanted variant (clean, direct and tabrim always) on one seed."""
    backend = get_backend("sklearn", target_C=1.0)  # the first default's target, as stored
    train, test, _ = split(table, seed)
    fitted = backend.fit(train)
    domain = train.domain()
    noisy, mask = corrupt(test, LEVEL, rng=np.random.default_rng(stream(seed, LEVEL, 0)),
                          domain=domain)  # fmt: skip
    emission = Emission.from_table(train, LEVEL)
    chain_seed = torch_seed(stream(seed, LEVEL, 1))

    def states(fit, em, e, fill, seed_=chain_seed, **kw):
        return tabrim_states(fit, em, e, fill=fill, seed=seed_, **kw)

    def predicted(e, **gibbs) -> float:  # AUC-ROC of TabRIM's estimate, as the protocol's
        p, _ = tabrim_predict(fitted, emission, e, fill=train, seed=chain_seed, **gibbs)
        return scores(test.y, p[:, 1])[0]

    out = {
        name: scores(test.y, direct_predict(fitted, rows, fill=train)[:, 1])[0]
        for name, rows in (("clean", test.x), ("direct", noisy))
    }
    for name, gibbs in GIBBS.items():
        if name in wanted:
            out[name] = predicted(noisy, **gibbs)
    for tag, grid in (("tcv", None), ("tcvw", WIDE_GRID)):  # the target's C by inner CV
        if not {f"tabrim-x4-{tag}", f"direct-{tag}", f"clean-{tag}"} & wanted:
            continue
        tcv = get_backend("sklearn", target_C="cv", **({} if grid is None else {"C_grid": grid}))
        tcv = tcv.fit(train)
        p, _ = tabrim_predict(
            tcv, emission, noisy, fill=train, seed=chain_seed, **GIBBS["tabrim-x4"]
        )
        out[f"tabrim-x4-{tag}"] = scores(test.y, p[:, 1])[0]
        for name, rows in ((f"clean-{tag}", test.x), (f"direct-{tag}", noisy)):
            out[name] = scores(test.y, direct_predict(tcv, rows, fill=train)[:, 1])[0]
    drawn = (
        states(fitted, emission, noisy, train, **LEGACY_GIBBS)
        if {"aware-in", "aware-oof", "soft"} & wanted
        else None
    )
    if {"aware-in", "aware-oof"} & wanted:  # noisy copies of the training rows, denoised
        z_test = design(fitted, drawn)
        for name, s in _denoised_copies(backend, fitted, train, domain, seed, copies, wanted):
            out[name] = scores(test.y, mean_p1(aware_target(fitted, s, np.tile(train.y, copies)),
                                               z_test))[0]  # fmt: skip
    if "soft" in wanted:  # the posterior-mean design per row, through the clean target model
        z_mean = design(fitted, drawn).mean((0, 2)).double().numpy()
        out["soft"] = scores(test.y, fitted.target_head.est.predict_proba(z_mean)[:, 1])[0]
    numeric = np.array([k != CATEGORICAL for k in train.kinds])
    for name, told in (("told-all", mask), ("told-numeric", mask & numeric),
                       ("told-categorical", mask & ~numeric)):  # fmt: skip
        if name in wanted:
            out[name] = predicted(np.where(told, np.nan, noisy), **LEGACY_GIBBS)
    if "logreg-aug" in wanted:
        aug_rng = np.random.default_rng(stream(seed, LEVEL, 2))
        aug = baselines.logreg_augmented(train, noisy, LEVEL, aug_rng)
        out["logreg-aug"] = scores(test.y, aug)[0]
    if "impute-mask" in wanted:
        out["impute-mask"] = scores(test.y, baselines.impute_mask(train, noisy, mask, seed))[0]
    return out


def _denoised_copies(backend, fitted, train, domain, seed: int, copies: int, wanted: set[str]):
    """(name, kept states (S, copies x N, C, F)) of ``copies`` noisy copies of the training
    rows, denoised by the chains of the conditionals fitted on all training rows (aware-in)
    and of those fitted out of fold (aware-oof, 5 folds)."""
    stacked = np.concatenate([train.x] * copies)
    noisy, _ = corrupt(stacked, LEVEL, rng=np.random.default_rng(stream(seed, LEVEL, 6)),
                       domain=domain)  # fmt: skip
    chain_seed = torch_seed(stream(seed, LEVEL, 7))
    emission = Emission.from_table(train, LEVEL)
    if "aware-in" in wanted:
        yield "aware-in", tabrim_states(fitted, emission, noisy, fill=train, seed=chain_seed,
                                        **LEGACY_GIBBS)  # fmt: skip
    if "aware-oof" in wanted:
        row = np.tile(np.arange(len(train)), copies)
        parts = []
        folds = StratifiedKFold(5, shuffle=True, random_state=seed).split(train.x, train.y)
        for k, (tr, va) in enumerate(folds):  # folds, not rows
            inner, pick = train.take(tr), np.flatnonzero(np.isin(row, va))
            s = tabrim_states(backend.fit(inner), Emission.from_table(inner, LEVEL), noisy[pick],
                              fill=inner, seed=chain_seed + 1 + k, **LEGACY_GIBBS)  # fmt: skip
            parts.append((pick, s))
        oof = torch.empty(parts[0][1].shape[0], len(row), *parts[0][1].shape[2:])
        for pick, s in parts:  # five folds
            oof[:, torch.as_tensor(pick)] = s
        yield "aware-oof", oof


def table_md(name: str, runs: dict[int, dict]) -> str:
    seeds = sorted(runs)
    present = [v for v in VARIANTS if all(v in runs[s] for s in seeds)]
    get = {v: np.array([runs[s][v] for s in seeds]) for v in present}
    gap = get["clean"].mean() - get["direct"].mean()
    lines = [f"### {name}: noise {LEVEL:.0%}, sklearn backend, folded TabRIM, {len(seeds)} seeds; "
             "AUC-ROC", "", "| variant | AUC-ROC mean | gap recovered | − tabrim, paired ± SE |",
             "|---|---|---|---|"]  # fmt: skip
    for v in present:
        d = get[v] - get["tabrim"]
        se = d.std(ddof=1) / np.sqrt(d.size) if d.size > 1 else float("nan")
        rec = "-" if v == "clean" else f"{(get[v].mean() - get['direct'].mean()) / gap:+.0%}"
        rows = OWN_ROWS.get(v, {})
        if rows and set(rows.values()) <= set(get):  # its own backend's rows too
            own = get[rows["clean"]].mean() - get[rows["direct"]].mean()
            rec += f" (own clean/direct: {(get[v].mean() - get[rows['direct']].mean()) / own:+.0%})"
        lines.append(f"| {v} | {get[v].mean():.4f} | {rec} | {d.mean():+.4f} ± {se:.4f} |")
    return "\n".join(lines) + "\n"


# The variant a suite run equals, by its (chains, burn_in, samples, target model's C option),
# and the direct / clean rows of each variant's own backend (the default's where not named)
REFERENCE = {
    (4, 5, 10, None): "tabrim",
    (8, 10, 20, None): "tabrim-x4",
    (8, 10, 20, "cv"): "tabrim-x4-tcv",
}
OWN_ROWS = {
    "tabrim-x4-tcv": {"direct": "direct-tcv", "clean": "clean-tcv"},
    "tabrim-x4-tcvw": {"direct": "direct-tcvw", "clean": "clean-tcvw"},
}


def suite_reference(config: dict) -> str:
    """The variant here that a suite run of this ``config.json`` equals (ValueError: none)."""
    target_c = config.get("backend_settings", {}).get("target_C")
    target_c = config["backend_options"].get("target_C", target_c)
    key = (config["chains"], config["burn_in"], config["samples"], target_c)
    if config["backend"] != "sklearn" or key not in REFERENCE or config["rate"] != "protocol":
        raise ValueError(f"no variant here is the suite's run {key} ({config['backend']}, rate "
                         f"{config['rate']}); those known: {REFERENCE}")  # fmt: skip
    return REFERENCE[key]


def suite_verdict(out: Path, suite: Path, variant: str) -> str:
    """The suite's fixed table with TabRIM's AUC-ROC replaced by ``variant`` (module doc), and
    direct / clean by the variant's own backend's where it has its own (OWN_ROWS)."""
    sys.path.insert(0, str(Path(__file__).parent))
    import tabrim_suite  # noqa: PLC0415  (a sibling script, not a package)

    found = {}
    for name in tabrim_suite.SUITE:  # tables, not rows
        runs = _tabrim_seeds.read_runs(out / name)
        rows = tabrim_suite._rows(suite / f"{name}_fixed")
        runs = {k: r for k, r in runs.items() if variant in r}
        if not runs or not rows:
            continue
        ref = suite_reference(json.loads((suite / f"{name}_fixed" / "config.json").read_text()))
        swap = {"tabrim": (ref, variant)} | {
            m: (OWN_ROWS.get(ref, {}).get(m, m), OWN_ROWS.get(variant, {}).get(m, m))
            for m in ("direct", "clean")
        }
        mine = []
        for r in rows:  # one seed's rows at a time
            if r["seed"] not in runs:
                continue
            run = runs[r["seed"]]
            if r["method"] in swap and swap[r["method"]][0] != swap[r["method"]][1]:
                mine_, theirs = swap[r["method"]]
                if mine_ not in run:
                    raise ValueError(f"{name} seed {r['seed']}: no {mine_!r} here to check the "
                                     f"suite's {r['method']} row against")  # fmt: skip
                # TabRIM's row to the last digit; direct / clean to 1e-3 (titanic seed 2's
                # logistic fit differs by 1e-4 in AUC between the two runs, TabRIM's does not)
                tol = 1e-12 if r["method"] == "tabrim" else 1e-3
                if not np.isclose(r["auc_roc"], run[mine_], rtol=0, atol=tol):
                    raise ValueError(f"{name} seed {r['seed']}: {mine_} here {run[mine_]} is not "
                                     f"the suite's {r['method']} {r['auc_roc']}: not the same "
                                     "protocol")  # fmt: skip
                r = r | {"auc_roc": run[theirs]}
            mine.append(r)
        found[name] = mine
    if not found:
        raise ValueError(f"no suite table has both {out}/<table> seeds with {variant!r} and "
                         f"{suite}/<table>_fixed rows")  # fmt: skip
    return tabrim_suite.table(found, f"fixed, TabRIM = {variant}")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _tabrim_seeds.add_arguments(p, out="benchmarks/results/tabrim-gap")
    p.add_argument("--copies", type=int, default=2, help="noisy copies of the training rows")
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help="variants to run (CSV; clean, direct and tabrim always)")  # fmt: skip
    p.add_argument("--suite-verdict", metavar="VARIANT", help="the suite table with TabRIM "
                   "replaced by VARIANT (runs nothing)")  # fmt: skip
    p.add_argument("--suite", default="benchmarks/results/tabrim-suite")
    args = p.parse_args(argv)
    if args.suite_verdict:
        try:
            print(suite_verdict(Path(args.out), Path(args.suite), args.suite_verdict))
        except ValueError as err:
            p.error(str(err))
        return
    wanted = {v for v in args.variants.split(",") if v} | {"clean", "direct", "tabrim"}
    if wanted - set(VARIANTS):
        p.error(f"unknown variant(s) {sorted(wanted - set(VARIANTS))}; choose from "
                f"{', '.join(VARIANTS)}")  # fmt: skip
    torch.set_num_threads(1)  # the cores are shared
    always = {"clean", "direct", "tabrim"}
    _tabrim_seeds.run(
        p, args, todo=lambda table, seed, done: wanted - set(done),
        compute=lambda table, seed, todo: one_seed(table, seed, args.copies, todo | always),
        table_md=table_md, line=lambda seed, res: f"tabrim {res['tabrim']:.3f}", load=load,
    )  # fmt: skip


if __name__ == "__main__":
    main()
