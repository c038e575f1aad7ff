"""Run metrics on disk: ``metrics.jsonl`` (every record), ``train.csv``, ``eval.csv``, and
TensorBoard event files when ``torch.utils.tensorboard`` imports.

A record is a dict with ``kind`` ("train" or "eval") and ``step``. An eval record holds lists
indexed by supervision step (``exact[s - 1]`` after s steps); eval.csv has one row per
(step, supervision step), ready to plot accuracy per supervision step.

On resume from step s the writer drops records after s (an interrupted run may have logged
past its last checkpoint), so the files read as if the run had never stopped.

>>> import tempfile, json, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> w = MetricsWriter(d, tensorboard=False)
>>> w.log({"kind": "train", "step": 1, "loss": 2.0})
>>> w.log({"kind": "eval", "step": 1, "exact": [0.1, 0.2], "cell": [0.5, 0.6]})
>>> w.close()
>>> (d / "eval.csv").read_text().splitlines()[1]
'1,1,0.1,0.5,'
>>> [json.loads(line)["kind"] for line in (d / "metrics.jsonl").read_text().splitlines()]
['train', 'eval']
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

TRAIN_COLUMNS = (
    "step", "loss", "lm_loss", "q_loss", "exact", "token_acc", "halted", "halt_steps",
    "lr", "samples", "samples_per_s", "elapsed_s",
)  # fmt: skip
EVAL_COLUMNS = ("step", "sup_step", "exact", "cell", "blank")


def read_records(path: str | os.PathLike) -> list[dict]:
    """The records of a metrics.jsonl (empty if the file does not exist)."""
    path = Path(path)
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


class MetricsWriter:
    """Appends records to the run directory's files; a no-op when ``enabled`` is False (the
    ranks other than 0)."""

    def __init__(
        self,
        out_dir: str | os.PathLike,
        *,
        enabled: bool = True,
        resume_step: int | None = None,
        tensorboard: bool = True,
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
        self._jsonl = open(jsonl, "w")
        self._train = self._csv("train.csv", TRAIN_COLUMNS)
        self._eval = self._csv("eval.csv", EVAL_COLUMNS)
        for record in kept:
            self._write(record)
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self.tb = SummaryWriter(str(self.dir / "tensorboard"))
            except Exception:  # tensorboard is optional: the CSV/JSONL files are always there
                self.tb = None

    def _csv(self, name: str, columns):
        f = open(self.dir / name, "w", newline="")
        writer = csv.writer(f)
        writer.writerow(columns)
        return f, writer

    def _write(self, record: dict) -> None:
        self._jsonl.write(json.dumps(record) + "\n")
        if record["kind"] == "train":
            self._train[1].writerow([record.get(c, "") for c in TRAIN_COLUMNS])
        elif record["kind"] == "eval":
            blank = record.get("blank", [""] * len(record["exact"]))
            for s, row in enumerate(
                zip(record["exact"], record["cell"], blank, strict=True), start=1
            ):
                self._eval[1].writerow([record["step"], s, *row])

    def log(self, record: dict) -> None:
        if not self.enabled:
            return
        self._write(record)
        for f in (self._jsonl, self._train[0], self._eval[0]):
            f.flush()
        if self.tb is not None:
            step = record["step"]
            for key, value in record.items():
                if isinstance(value, (int, float)) and key != "step":
                    self.tb.add_scalar(f"{record['kind']}/{key}", value, step)
                elif isinstance(value, list) and value:
                    self.tb.add_scalar(f"{record['kind']}/{key}_final", value[-1], step)

    def close(self) -> None:
        if not self.enabled:
            return
        for f in (self._jsonl, self._train[0], self._eval[0]):
            f.close()
        if self.tb is not None:
            self.tb.close()
