"""The resumable seed loop of the paired TabRIM benchmarks (tabrim_gap.py, tabrim_knobs.py).

Each finished seed is one JSON file ``<out>/<name>/seed-NNN.json`` (variant -> score, plus
``seconds``), written atomically, so an interrupted write leaves the old file or none. A
rerun computes only what a seed's file lacks; a file that does not read as a finished seed
(a torn write of an older version, an edit) is said on stderr and recomputed whole, never
counted. ``TABLE-<name>.md`` is made from the seed files after the loop.

A benchmark gives :func:`run` three functions: ``todo(table, seed, done)`` (the work a seed's
file lacks), ``compute(table, seed, work)`` (its scores) and ``table_md(name, runs)``
(``tests/test_tabrim_seed_loop.py`` runs it on made-up scores).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import threadpoolctl

from rimppl.files import atomic_write_text
from rimppl.tabrim.data.sources import FieldError, Source


def add_arguments(p: argparse.ArgumentParser, out: str) -> None:
    """The options every seed-loop benchmark takes (``out``: the default --out)."""
    p.add_argument("--source", default="cleveland", help="cleveland, ljubljana or suite:<name>")
    p.add_argument("--data", default="../shared/data", help="the UCI presets' folder")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--out", default=out)
    p.add_argument("--from-results", action="store_true", help="only print what is done")


def seed_path(folder: Path, seed: int) -> Path:
    return folder / f"seed-{seed:03d}.json"


def read_seed(path: Path) -> dict | None:
    """A finished seed's results; None when ``path`` does not read as one (module doc)."""
    try:
        done = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    numbers = isinstance(done, dict) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in done.values()
    )
    return done if numbers and "seconds" in done else None


def read_runs(folder: Path) -> dict[int, dict]:
    """seed -> results of the finished seed files in ``folder`` (an unreadable one is said on
    stderr and left out)."""
    runs = {}
    for f in sorted(folder.glob("seed-*.json")):  # files, not rows
        done = read_seed(f)
        if done is None:
            print(f"{f}: not a finished seed (a torn or edited file): not counted; a run "
                  "without --from-results recomputes it", file=sys.stderr)  # fmt: skip
        else:
            runs[int(f.stem[5:])] = done
    return runs


def run_seeds(table, folder: Path, seeds: int, todo, compute, line) -> None:
    """Compute and store what each of ``seeds`` lacks: ``todo(table, seed, done)`` says the
    work left (falsy: none), ``compute(table, seed, work)`` its results (a dict of numbers),
    ``line(seed, results)`` the progress line for stderr."""
    for seed in range(seeds):  # seeds, each its own file
        path = seed_path(folder, seed)
        done = read_seed(path) if path.exists() else {}
        if done is None:
            print(f"{path}: not a finished seed (a torn or edited file): recomputing it",
                  file=sys.stderr, flush=True)  # fmt: skip
            done = {}
        work = todo(table, seed, done)
        if not work:
            continue
        t0 = time.perf_counter()
        with threadpoolctl.threadpool_limits(1):
            res = compute(table, seed, work)
        res["seconds"] = done.get("seconds", 0.0) + time.perf_counter() - t0
        atomic_write_text(path, json.dumps(done | res, indent=1) + "\n")
        print(f"seed {seed}: {line(seed, res)} ({res['seconds']:.0f} s)", file=sys.stderr,
              flush=True)  # fmt: skip


def run(
    p: argparse.ArgumentParser,
    args: argparse.Namespace,
    *,
    todo: Callable,
    compute: Callable,
    table_md: Callable[[str, dict], str],
    line: Callable[[int, dict], str],
    load: Callable | None = None,
) -> str | None:
    """The benchmark of :func:`add_arguments`' options: the source's table (``load``, default
    :func:`rimppl.tabrim.data.sources.load`), :func:`run_seeds` unless ``--from-results``, then
    ``TABLE-<name>.md`` of every finished seed, printed and returned (None: no seed yet)."""
    if load is None:
        from rimppl.tabrim.data.sources import load  # noqa: PLC0415  (the default, patchable)
    suite = args.source.startswith("suite:")
    try:
        source = Source(dataset=args.source, data=None if suite else args.data)
    except FieldError as err:
        p.error(str(err))
    name = args.source.replace("suite:", "")
    folder = Path(args.out) / name
    folder.mkdir(parents=True, exist_ok=True)
    if not args.from_results:
        table, *_ = load(source)
        run_seeds(table, folder, args.seeds, todo, compute, line)
    runs = read_runs(folder)
    if not runs:
        return None
    text = table_md(name, runs)
    atomic_write_text(Path(args.out) / f"TABLE-{name}.md", text)
    print(text)
    return text
