"""The resumable run over seeds: each seed once, written as it finishes, lost seeds recorded.

Results go to a :class:`~rimppl.files.RunFolder` (locked, configuration recorded): one
``seed-NNN.csv`` per finished seed, written as it finishes, and after every seed the
aggregates of :mod:`~rimppl.tabrim.protocol.report`. A rerun of the same configuration skips
the finished seeds (more seeds extend the run); a seed that fails is recorded as lost (with its
error in ``seed-NNN.lost``) and retried by the next rerun. ``progress`` gets a
:class:`Progress` for every step within a seed and for every seed finished, resumed or lost.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from rimppl.files import RunFolder, check_writable
from rimppl.models.tabular.conditionals import get_backend
from rimppl.models.tabular.extras import require
from rimppl.tabrim.data.sources import load
from rimppl.tabrim.machine import DegenerateWeightsError
from rimppl.tabrim.protocol.config import Config
from rimppl.tabrim.protocol.report import markdown, plot, read_rows, write_aggregates, write_rows
from rimppl.tabrim.protocol.seed import check_table, dropped_note, rows_note, run_seed
from rimppl.tasks.base import TaskError

# More (or fewer) seeds extend (or show part of) the same run: each seed stands alone;
# min_ess decides whether to refuse, not what a finished seed holds.
RESUME_IGNORES = ("seeds", "min_ess")


@dataclass(frozen=True)
class Progress:
    """Where a run is: ``finished`` of ``seeds`` seeds done; within seed ``seed``, step ``done``
    of its ``total`` (``stage`` says which, e.g. ``"noise 0.25: gibbs"``). When a seed ends
    (finished, resumed or lost: ``stage`` says which) ``finished`` counts it and done = total
    = 0."""

    name: str  # the run: dataset/backend/form
    seeds: int
    finished: int
    seed: int
    done: int
    total: int
    stage: str

    @property
    def fraction(self) -> float:
        """Seeds done, counting the current seed's share: in [0, seeds]."""
        return self.finished + (self.done / self.total if self.total else 0.0)


@dataclass
class Results:
    """What a run produced: all rows, lost seeds {seed: error}, notes, where it wrote."""

    rows: list[dict]
    lost: dict[int, str]
    notes: list[str]
    out: Path
    summary: dict


def run(cfg: Config, progress: Callable[[Progress], None] | None = None) -> Results:
    """All seeds x levels x methods, resuming finished seeds; writes as it goes."""
    torch.set_num_threads(1)  # the cores are shared
    require("sklearn", "tabular", "rimppl tabular (metrics and baselines)")
    if cfg.plot:
        require("matplotlib", "plot", "the AUC-vs-noise plot (or pass --no-plot)")
    check_writable(cfg.out_dir)  # before any work
    backend = get_backend(cfg.backend, **cfg.backend_options)
    table, name, digest, notes = load(cfg.source)
    check_table(table)  # before the run folder: a table no seed can score writes nothing
    notes = notes + [rows_note(table)]
    record = cfg.record() | {"dataset": name, "data_sha256": digest}
    if hasattr(backend, "settings"):  # its defaults too: a changed default is a changed run
        record["backend_settings"] = backend.settings()
    for note in notes:
        print(f"note: {note}")
    tell = progress or (lambda event: None)
    label = f"{name}/{cfg.backend}/{cfg.form}"
    with RunFolder(cfg.out_dir, record, overwrite=cfg.overwrite, ignore=RESUME_IGNORES) as folder:
        rows, lost = [], {}
        for seed in range(cfg.seeds):  # seeds: the protocol's replicates

            def step(done, total, stage, seed=seed):
                tell(Progress(label, cfg.seeds, seed, seed, done, total, stage))

            status = _one_seed(cfg, folder, table, backend, seed, rows, lost, notes, step)
            if status != "resumed":
                write_aggregates(folder.path, cfg, name, rows, lost, notes, record)
            tell(Progress(label, cfg.seeds, seed + 1, seed, 0, 0, status))
        if not rows:
            first = next(iter(lost.values()), "no seeds run")
            raise TaskError(f"every seed failed; the first: {first} (see {folder.path})")
        summary = write_aggregates(folder.path, cfg, name, rows, lost, notes, record)
        written = ["summary.md", "results.csv", "summary.json"]
        if cfg.plot:
            plot(rows, folder.path / "auc_vs_noise.png", name, cfg)
            written.append("auc_vs_noise.png")
        print(markdown(summary))
        print(f"wrote {folder.path}/{', '.join(written)}")
    return Results(rows, lost, notes, folder.path, summary)


def _one_seed(cfg, folder, table, backend, seed, rows, lost, notes, step) -> str:
    """Resume, run or lose one seed, extending rows / lost / notes; says which it was."""
    done, failed = folder.file(f"seed-{seed:03d}.csv"), folder.file(f"seed-{seed:03d}.lost")
    if done.exists():
        rows.extend(read_rows(done.read_text()))
        notes.extend(_seed_notes(rows, seed))
        return "resumed"
    t0 = time.perf_counter()
    try:
        seed_rows, seed_notes = run_seed(cfg, table, backend, seed, progress=step)
    except DegenerateWeightsError:
        raise  # the configuration, not the seed: every seed would fail alike
    except Exception as err:  # noqa: BLE001 - a lost seed is reported, not fatal
        lost[seed] = f"{type(err).__name__}: {' '.join(str(err).split())}"
        folder.write_text(failed.name, lost[seed] + "\n\n" + traceback.format_exc())
        print(f"seed {seed} lost: {lost[seed]}")
        return "lost"
    folder.write_text(done.name, write_rows(seed_rows))
    if failed.exists():
        failed.unlink()
    rows.extend(seed_rows)
    for note in seed_notes:
        print(f"note: {note}")
    notes.extend(seed_notes)
    return f"done in {time.perf_counter() - t0:.0f} s"


def _seed_notes(rows: list[dict], seed: int) -> list[str]:
    dropped = next((r["dropped"] for r in rows if r["seed"] == seed and r["dropped"]), "")
    return [dropped_note(seed, dropped.split(";"))] if dropped else []
