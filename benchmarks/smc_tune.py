"""Every particle method tuned alike: per checkpoint, each (method, weight, decoder) picks its
best setting on a validation split drawn apart from the test split, and is reported on test.

The runs are factored so that nothing is computed twice: the deterministic unroll (and the
unroll of K x as many steps) once per split; K independent noisy runs once per point of
``--independent-grid`` (they have no weight, so tempering, soft resampling and moves do not
apply to them); SMC once per point of ``--grid`` (the product of ParticleConfig fields'
values, the weight among them; grids joined by ``+`` are unioned), over ``--base`` settings
shared by both particle kinds. Every
row of a run keeps, beside the task's metrics, which puzzles it solved (``correct``, a 0/1
string in split order) and, with a verifier, ``covered``: the puzzles where some particle at
some weighted step had a verified answer (``first_verified`` finds it), and ``verified``:
the puzzles whose answer the verifier accepts, so ``smc_summary.py`` can pair methods puzzle
by puzzle. ``--metric`` picks what tuning maximises and the table reports: the task's
headline with ``correct`` (Maze: exact match, the label's own tie-rule path), or
``verified`` (Maze: any shortest path, its ``valid_optimal``).

For every (method, weight, decoder) row the setting with the best headline metric on
validation (ties: the first in grid order) is then run on the test split. Runs are kept in
``--results`` (JSON lines, one per (checkpoint, task overrides, split, K, kind, setting)) and
skipped when already there, so an interrupted run resumes and slices of a grid run apart
merge into one file (a line also keeps a fingerprint of its split's puzzles: one found for
other puzzles, e.g. validation rows moved by another ``--test-size``, is refused); the tuned
rows go to ``--table`` (JSON lines, rewritten per call for the checkpoints given), each with
the ``setup`` that fixes its test puzzles.

    python benchmarks/smc_tune.py --checkpoints runs/a runs/b --task-set task.num_blanks=24 \\
        --validation 128 --test-size 256 --particles 16 --independent-grid noise=0.1,0.3 \\
        --grid weight=verifier noise=0.3 soft=0,0.5 + weight=qhalt noise=0.3 \\
        --results benchmarks/results/smc-tune/results.jsonl
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import math
import sys
from pathlib import Path

import torch

from rimppl.evaluation.compare import compare
from rimppl.evaluation.particles import ParticleConfig, network_calls
from rimppl.evaluation.unroll import predict
from rimppl.evaluation.validation import validation_split
from rimppl.tasks.base import Split
from rimppl.training.trained import load_trained, resolve_checkpoint

FIELDS = {f.name: f for f in dataclasses.fields(ParticleConfig)}


def parse_grid(items: list[str]) -> list[dict]:
    """``["noise=0.1,0.3", "move_steps=0,2"]`` -> every combination, typed by the field."""
    axes = []
    for item in items:
        name, _, values = item.partition("=")
        if name not in FIELDS or not values:
            raise SystemExit(f"smc_tune: --grid {item}: want FIELD=V1,V2 with a ParticleConfig "
                             f"field ({', '.join(FIELDS)})")  # fmt: skip
        kind = type(FIELDS[name].default) if FIELDS[name].default is not None else float
        axes.append([(name, kind(v)) for v in values.split(",")])
    return [dict(combo) for combo in itertools.product(*axes)] or [{}]


def parse_groups(items: list[str]) -> list[dict]:
    """Grids joined by ``+`` -> the union of their products, in order, without repeats:
    ``["weight=verifier", "soft=0,0.5", "+", "weight=qhalt"]`` -> 3 settings."""
    groups, current = [], []
    for item in [*items, "+"]:
        if item == "+":
            groups += [g for g in parse_grid(current) if g not in groups]
            current = []
        else:
            current.append(item)
    return groups


def plan(args) -> list[tuple[str, dict]]:
    """The (kind, setting) runs of one validation sweep, in grid order (SMC's weight:
    verifier where a group does not name one)."""
    runs = [("unroll", {})]
    runs += [("independent", s) for s in parse_groups(args.independent_grid)]
    runs += [("smc", {"weight": "verifier", **s}) for s in parse_groups(args.grid)]
    return runs


def key(args, checkpoint: str, split, kind: str, setting: dict) -> str:
    """Everything a run depends on: the same key is the same run."""
    what = [checkpoint, sorted(args.task_set), split.name, len(split), args.particles,
            args.sup_steps, kind, {**args.base_settings, **setting}]  # fmt: skip
    return json.dumps(what, sort_keys=True)


def load_results(path: Path) -> dict[str, list[dict]]:
    """{key: rows} of a results file; the rows know the split they ran on (``_rows_sha``)
    where the line recorded it."""
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                done[rec["key"]] = [{**r, "_rows_sha": rec.get("rows_sha")} for r in rec["rows"]]
    return done


def rows_sha(split) -> str:
    """A fingerprint of a split's puzzles: the validation rows lie past ``--test-size``, so
    one key (split name and length) can name other rows under another --test-size."""
    data = torch.cat([split.inputs.long().flatten(), split.labels.long().flatten()])
    return hashlib.sha256(data.numpy().tobytes()).hexdigest()[:16]


def setup(args) -> dict:
    """What fixes a tuned row's test puzzles and compute (rows of different setups never
    go into one table: smc_summary refuses them)."""
    return dict(task_set=sorted(args.task_set), test_size=args.test_size,
                test_rows=args.test_rows, sup_steps=args.sup_steps)  # fmt: skip


def bits(mask: torch.Tensor) -> str:
    """(N,) bool -> "0110..." (what a results line stores per puzzle)."""
    return "".join("1" if b else "0" for b in mask.tolist())


def _unroll_rows(args, ctx, split) -> list[dict]:
    model, task, sup = ctx["model"], ctx["task"], ctx["sup_steps"]
    cycles, steps = model.compute(None, None)
    rows = []
    for mult in sorted({1, args.particles}):
        preds, q = predict(model, split, sup_steps=mult * sup, cycles=cycles, steps=steps)
        right = (preds[-1].long() == split.labels).all(-1)
        rows.append(dict(method="unroll", decoder=f"{mult * sup} steps", particles=1,
                         weight="-", calls=network_calls(mult * sup, cycles, steps, 1),
                         **task.score(split, preds[-1], q[-1]), correct=bits(right),
                         **_verified(task, split, preds[-1])))  # fmt: skip
    return rows


def _verified(task, split, answers) -> dict:
    """With a verifier, ``verified``: the puzzles whose answer it accepts (on Maze any
    shortest path, where ``correct`` wants the label's own path)."""
    if not getattr(task, "has_verifier", False):
        return {}
    return {"verified": bits(task.verify(split.inputs, answers.long()) == 0)}


def _particle_rows(args, ctx, split, kind: str, setting: dict) -> list[dict]:
    """SMC, or K independent runs (weight none, never resampled), with every decoder."""
    model, task = ctx["model"], ctx["task"]
    # Independent runs weigh and resample nothing: the base's weight and resampling settings
    # are SMC's (ParticleConfig refuses them where they would do nothing).
    unweighted = {"weight": "none", "resample": "never"}
    unweighted |= {f: FIELDS[f].default for f in ("lam", "form", "ess_threshold", "resampler")}
    fixed = unweighted if kind == "independent" else {}
    cfg = ParticleConfig(**{**args.base_settings, "particles": args.particles, **setting,
                            **fixed})  # fmt: skip
    runs: dict = {}
    rows = compare(model, task, split, cfg, sup_steps=ctx["sup_steps"], baselines=False,
                   batch_size=args.problems_per_batch, results=runs)  # fmt: skip
    res = runs["smc"]
    covered = None
    if "first_verified" in res.answers:
        covered = task.verify(split.inputs, res.answers["first_verified"]) == 0
    for row in rows:
        row["method"] = kind
        right = (res.answers[row["decoder"]].long() == split.labels).all(-1)
        row["correct"] = bits(right)
        row.update(_verified(task, split, res.answers[row["decoder"]]))
        if covered is not None:
            row["covered"] = bits(covered)
    return rows


def rows_for(args, done, path, ckpt, ctx, split, kind, setting) -> list[dict]:
    """The rows of one (checkpoint, split, kind, setting), from the results file or run now."""
    k, sha = key(args, ckpt, split, kind, setting), rows_sha(split)
    if k in done:
        ran_on = done[k][0].get("_rows_sha") if done[k] else None
        if ran_on is not None and ran_on != sha:
            raise SystemExit(f"smc_tune: --results {path}: {kind} {json.dumps(setting)} on "
                             f"{split.name} ran on other puzzles than these (another "
                             "--test-size moves the validation rows): use another --results "
                             "file")  # fmt: skip
    else:
        if kind == "unroll":
            rows = _unroll_rows(args, ctx, split)
        else:
            rows = _particle_rows(args, ctx, split, kind, setting)
        done[k] = rows
        with path.open("a") as f:
            f.write(json.dumps({"key": k, "rows": rows, "rows_sha": sha}) + "\n")
        print(f"  ran {ckpt} {split.name} {kind} {json.dumps(setting)}", flush=True)
    return [{f: v for f, v in r.items() if f != "_rows_sha"} for r in done[k]]


def load_context(args, ckpt: str) -> dict:
    trained = load_trained(resolve_checkpoint(ckpt))
    overrides = list(args.task_set) + ([f"task.test_size={args.test_size}"] if args.test_size
                                       else [])  # fmt: skip
    trained = trained.with_task_overrides(overrides)
    model = trained.reasoner("ema" if trained.has_ema else "raw").eval()
    return dict(trained=trained, model=model, task=trained.task,
                sup_steps=trained.config.test_time(args.sup_steps)[0])  # fmt: skip


def _per_run(scored: dict[tuple, list]) -> dict[tuple, list]:
    """SMC tuned per (weight): every decoder of an SMC weight gets the setting whose best
    decoder scored highest on validation (one test run per weight); ranked by that best
    score, ties by grid order."""
    out = {}
    for (method, weight, decoder), tries in scored.items():
        if method != "smc":
            out[(method, weight, decoder)] = tries
            continue
        peers = [t for (m, w, _), ts in scored.items() if (m, w) == (method, weight) for t in ts]
        order = [s for _, _, s in tries]
        top = {i: max(v for v, _, s in peers if s == order[i]) for i in range(len(order))}
        best = max(range(len(order)), key=lambda i: top[i])
        out[(method, weight, decoder)] = [tries[best]]  # the decoder's own validation score
    return out


def reuse_checkpoint(args, ckpt: str, done, path) -> list[dict]:
    """Each row at the setting it was tuned to in ``--settings-from`` (another K's tuned
    rows: validation there, never test), run on test only; the unroll at this K."""
    ctx = load_context(args, ckpt)
    test = _test_split(args, ctx["task"])
    head = ctx["task"].headline
    tuned = [json.loads(line) for line in Path(args.settings_from).read_text().splitlines()
             if line.strip()]  # fmt: skip
    tuned = [r for r in tuned if r["checkpoint"] == ckpt and r["method"] != "unroll"]
    if not tuned:
        raise SystemExit(f"smc_tune: --settings-from {args.settings_from}: no rows of {ckpt}")
    name = headline_name(args, ctx["task"])
    out = []
    for r in rows_for(args, done, path, ckpt, ctx, test, "unroll", {}):
        score, right = metric_of(args, r, head)
        out.append(dict(r, checkpoint=ckpt, particles_k=args.particles, setting={},
                        validation=None, test=score, correct=right, headline=name,
                        setup=setup(args)))  # fmt: skip
    for t in tuned:
        rows = rows_for(args, done, path, ckpt, ctx, test, t["method"], t["setting"])
        which = (t["method"], t["weight"], t["decoder"])
        row = next(r for r in rows if (r["method"], r["weight"], r["decoder"]) == which)
        score, right = metric_of(args, row, head)
        if t.get("headline", head) != name:
            raise SystemExit(f"smc_tune: --settings-from {args.settings_from}: tuned by "
                             f"{t.get('headline')!r}, this run scores {name!r}: pass the same "
                             "--metric")  # fmt: skip
        out.append(dict(row, checkpoint=ckpt, particles_k=args.particles, setting=t["setting"],
                        validation=t["validation"], tuned_at_k=t["particles_k"], test=score,
                        correct=right, headline=name, setup=setup(args)))  # fmt: skip
    return out


def _test_split(args, task) -> Split:
    test = task.test_split()
    if args.test_rows:  # the first rows of the test split; validation stays past all of it
        test = test.rows(slice(0, args.test_rows), provenance=f"first {args.test_rows} test rows")
    return test


def metric_of(args, row: dict, head: str) -> tuple[float, str]:
    """(score, per-puzzle bits) of a results row by ``--metric``: the task's headline and
    ``correct``, or ``verified`` (the share the verifier accepts) and its bits."""
    if args.metric == "headline":
        return row[head], row["correct"]
    if "verified" not in row:
        raise SystemExit(f"smc_tune: --metric verified: a {row['method']} row of --results has "
                         "no verified bits (a run from before them, or a task without a "
                         "verifier): use a new --results file")  # fmt: skip
    return row["verified"].count("1") / len(row["verified"]), row["verified"]


def headline_name(args, task) -> str:
    return task.headline if args.metric == "headline" else "verified"


def tune_checkpoint(args, ckpt: str, done, path) -> list[dict]:
    ctx = load_context(args, ckpt)
    task, head = ctx["task"], ctx["task"].headline
    val, test = validation_split(task, args.validation), _test_split(args, task)
    runs = plan(args)
    scored: dict[tuple, list] = {}
    for kind, setting in runs:
        for r in rows_for(args, done, path, ckpt, ctx, val, kind, setting):
            scored.setdefault((r["method"], r["weight"], r["decoder"]), []).append(
                (metric_of(args, r, head)[0], kind, setting)
            )
    if args.validation_only:  # exploring settings: no test split is touched
        return [dict(checkpoint=ckpt, method=m, weight=w, decoder=d, calls=0, setting=s,
                     validation=v, test=math.nan) for (m, w, d), t in scored.items()
                for v, _, s in t]  # fmt: skip
    if args.tune_smc == "run":
        scored = _per_run(scored)
    out = []
    for which, tries in scored.items():
        best_val, kind, best = max(tries, key=lambda t: t[0])  # max keeps the first of ties
        rows = rows_for(args, done, path, ckpt, ctx, test, kind, best)
        row = next(r for r in rows if (r["method"], r["weight"], r["decoder"]) == which)
        score, right = metric_of(args, row, head)
        out.append(dict(row, checkpoint=ckpt, particles_k=args.particles, setting=best,
                        validation=best_val, test=score, correct=right,
                        headline=headline_name(args, ctx["task"]), setup=setup(args)))  # fmt: skip
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoints", nargs="+", required=True)
    p.add_argument("--task-set", nargs="*", default=[], metavar="task.KEY=V",
                   help="task overrides for both splits (e.g. task.num_blanks=24)")  # fmt: skip
    p.add_argument("--independent-grid", nargs="*", default=[], metavar="FIELD=V1,V2")
    p.add_argument("--grid", nargs="*", default=[], metavar="FIELD=V1,V2",
                   help="SMC's grid (weight a field like the others); grids joined by + are "
                   "unioned")  # fmt: skip
    p.add_argument("--base", nargs="*", default=[], metavar="FIELD=V",
                   help="settings shared by every particle run (e.g. noise_on=latent)")  # fmt: skip
    p.add_argument("--tune-smc", choices=("row", "run"), default="row",
                   help="row: each SMC decoder picks its own setting; run: one setting per "
                   "SMC weight, the one whose best decoder is best on validation")  # fmt: skip
    p.add_argument("--settings-from", default=None, metavar="TUNED.jsonl",
                   help="no tuning: every row at the setting another K's tuned table chose "
                   "for it on validation, run on test")  # fmt: skip
    p.add_argument(
        "--validation-only",
        action="store_true",
        help="run and print the validation grid only (no tuned table written)",
    )
    p.add_argument("--validation", type=int, default=128, help="validation rows")
    p.add_argument("--metric", choices=("headline", "verified"), default="headline",
                   help="what tuning picks by and the table reports: the task's headline "
                   "metric (Maze: exact, the label's own path), or the share the verifier "
                   "accepts (Maze: any shortest path)")  # fmt: skip
    p.add_argument("--test-size", type=int, default=None)
    p.add_argument("--test-rows", type=int, default=None,
                   help="report on the first N rows of the --test-size split (the validation "
                   "rows lie past all --test-size of them)")  # fmt: skip
    p.add_argument("--particles", type=int, default=16)
    p.add_argument("--sup-steps", type=int, default=None)
    p.add_argument("--problems-per-batch", type=int, default=16)
    p.add_argument("--results", default="benchmarks/results/smc-tune/results.jsonl")
    p.add_argument("--table", default=None, help="tuned rows (default: tuned-K<K>.jsonl)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    args.base_settings = parse_grid(args.base)[0] if args.base else {}
    for bad in ("weight", "particles"):
        if bad in args.base_settings:
            raise SystemExit(f"smc_tune: --base {bad}: set it with --grid / --particles")
    path = Path(args.results)
    path.parent.mkdir(parents=True, exist_ok=True)
    done = load_results(path)
    run = reuse_checkpoint if args.settings_from else tune_checkpoint
    table = [row for c in args.checkpoints for row in run(args, c, done, path)]
    if not args.validation_only:
        out = Path(args.table or path.parent / f"tuned-K{args.particles}.jsonl")
        out.write_text("".join(json.dumps(r) + "\n" for r in table))
    print(f"{'method':>11} {'weight':>8} {'decoder':>20} {'calls':>6} {'val':>7} {'test':>7}  "
          "setting")  # fmt: skip
    for r in table:
        val = "-" if r["validation"] is None else f"{r['validation']:.4f}"
        print(f"{r['method']:>11} {r['weight']:>8} {r['decoder']:>20} {r['calls']:>6} "
              f"{val:>7} {r['test']:7.4f}  {json.dumps(r['setting'])}   "
              f"[{r['checkpoint']}]")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
