"""Run metrics on disk: ``metrics.jsonl`` (every record), ``train.csv``, ``eval.csv``, and
TensorBoard event files when asked for (the ``tensorboard`` extra).

A record is a dict with ``kind`` ("train" or "eval") and ``step``. An eval record holds, for
each of the task's metrics (``metrics``: the names, headline first), a list indexed by
supervision step (``exact[s - 1]`` after s steps); eval.csv has one row per (step,
supervision step) and one column per metric, ready to plot.

On resume from step s the writer keeps the records up to s (an interrupted run may have logged
past its last checkpoint) and rewrites the files atomically (a temporary file, fsync, replace),
so a failure while rewriting leaves the old files whole. A torn last line (a crash mid-write)
is skipped with a warning; a torn line anywhere else is an error naming the file and line.

>>> import tempfile, json, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> w = MetricsWriter(d)
>>> w.log({"kind": "train", "step": 1, "loss": 2.0})
>>> w.log({"kind": "eval", "step": 1, "metrics": ["exact", "cell"], "exact": [0.1, 0.2],
...        "cell": [0.5, 0.6]})
>>> w.close()
>>> (d / "eval.csv").read_text().splitlines()[:2]
['step,sup_step,exact,cell', '1,1,0.1,0.5']
>>> [json.loads(line)["kind"] for line in (d / "metrics.jsonl").read_text().splitlines()]
['train', 'eval']
"""

from __future__ import annotations

import csv
import io
import json
import os
import warnings
from pathlib import Path

from rimppl.errors import RimError

TRAIN_COLUMNS = (
    "step", "loss", "lm_loss", "q_loss", "exact", "token_acc", "halted", "halt_steps",
    "lr", "samples", "samples_per_s", "elapsed_s",
)  # fmt: skip


class MetricsError(RimError):
    """A metrics file that cannot be read (names the file and the line)."""


def summary_writer():
    """TensorBoard's SummaryWriter class, or a one-line error naming the extra to install."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise RimError(
            "tensorboard=true needs TensorBoard: pip install 'rimppl[tensorboard]' "
            "(the CSV and JSONL metrics are written without it)"
        ) from None
    return SummaryWriter


def read_records(path: str | os.PathLike) -> list[dict]:
    """The records of a metrics.jsonl (empty if the file does not exist).

    A torn last line (a run killed mid-write) is dropped with a warning; any other unreadable
    line raises :class:`MetricsError` naming the file and the line.
    """
    path = Path(path)
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    records = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines):
                warnings.warn(
                    f"{path}: skipping a torn last line {i} (a run killed mid-write)", stacklevel=2
                )
                continue
            raise MetricsError(f"{path} line {i} is not JSON: the file is damaged") from None
        if not isinstance(record, dict) or "kind" not in record or "step" not in record:
            raise MetricsError(f"{path} line {i} is not a metrics record")
        records.append(record)
    return records


def _eval_columns(record: dict) -> list[str]:
    return list(record.get("metrics") or [k for k in ("exact", "cell", "blank") if k in record])


class MetricsWriter:
    """Appends records to the run directory's files; a no-op when ``enabled`` is False (the
    ranks other than 0)."""

    def __init__(
        self,
        out_dir: str | os.PathLike,
        *,
        enabled: bool = True,
        resume_step: int | None = None,
        tensorboard: bool = False,
    ):
        self.enabled = enabled
        self.tb = None
        if not enabled:
            return
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        jsonl = self.dir / "metrics.jsonl"
        kept = []
        if resume_step is not None:
            kept = [r for r in read_records(jsonl) if r.get("step", 0) <= resume_step]
        self._eval_columns: list[str] | None = None
        self._rewrite(kept)
        self._jsonl = open(jsonl, "a")
        self._train = open(self.dir / "train.csv", "a", newline="")
        self._eval = open(self.dir / "eval.csv", "a", newline="")
        if tensorboard:
            self.tb = summary_writer()(str(self.dir / "tensorboard"))

    # -- files -----------------------------------------------------------------------------
    def _rewrite(self, records: list[dict]) -> None:
        """Write the three files from ``records``, each atomically."""
        from rimppl.files import atomic_write

        jsonl = "".join(json.dumps(r) + "\n" for r in records)
        train, evals = io.StringIO(), io.StringIO()
        csv.writer(train).writerow(TRAIN_COLUMNS)
        eval_rows = io.StringIO()
        for r in records:
            if r["kind"] == "train":
                self._train_row(csv.writer(train), r)
            elif r["kind"] == "eval":
                self._eval_rows(csv.writer(eval_rows), r)
        if self._eval_columns is not None:
            csv.writer(evals).writerow(["step", "sup_step", *self._eval_columns])
        evals.write(eval_rows.getvalue())
        atomic_write(self.dir / "metrics.jsonl", jsonl.encode())
        atomic_write(self.dir / "train.csv", train.getvalue().encode())
        atomic_write(self.dir / "eval.csv", evals.getvalue().encode())

    @staticmethod
    def _train_row(writer, record: dict) -> None:
        writer.writerow([record.get(c, "") for c in TRAIN_COLUMNS])

    def _eval_rows(self, writer, record: dict) -> bool:
        """Rows of an eval record; returns True when the header must be written first."""
        columns = _eval_columns(record)
        first = self._eval_columns is None
        if first:
            self._eval_columns = columns
        columns = self._eval_columns
        for s in range(len(record[columns[0]])):
            writer.writerow(
                [record["step"], s + 1, *(record.get(c, [""] * (s + 1))[s] for c in columns)]
            )
        return first

    # -- logging ---------------------------------------------------------------------------
    def log(self, record: dict) -> None:
        if not self.enabled:
            return
        self._jsonl.write(json.dumps(record) + "\n")
        if record["kind"] == "train":
            self._train_row(csv.writer(self._train), record)
        elif record["kind"] == "eval":
            buf = io.StringIO()
            if self._eval_rows(csv.writer(buf), record):
                csv.writer(self._eval).writerow(["step", "sup_step", *self._eval_columns])
            self._eval.write(buf.getvalue())
        for f in (self._jsonl, self._train, self._eval):
            f.flush()
        if self.tb is not None:
            step = record["step"]
            for key, value in record.items():
                if isinstance(value, (int, float)) and key != "step":
                    self.tb.add_scalar(f"{record['kind']}/{key}", value, step)
                elif isinstance(value, list) and value and isinstance(value[-1], (int, float)):
                    self.tb.add_scalar(f"{record['kind']}/{key}_final", value[-1], step)

    def close(self) -> None:
        if not self.enabled:
            return
        for f in (self._jsonl, self._train, self._eval):
            f.close()
        if self.tb is not None:
            self.tb.close()
