"""What an ARC build yields and costs: tasks, pairs, identifiers, rows, memory and time.

Run ``python -m rimppl.tasks.arc.stats OPTION=VALUE ...`` with any :class:`ARCOptions`
(``split=0`` skips the test split, ``score=0`` the perfect-predictor scoring), e.g.::

    python -m rimppl.tasks.arc.stats version=arc1 num_aug=1000
    python -m rimppl.tasks.arc.stats version=arc1 canvas=10 num_aug=16

>>> import json, os, tempfile
>>> from rimppl.tasks.arc.task import ARCTask
>>> root = tempfile.mkdtemp()
>>> for sub, colour in (("a", 2), ("b", 3)):
...     os.makedirs(os.path.join(root, sub))
...     t = {"train": [{"input": [[1, 0]], "output": [[0, 1]]}],
...          "test": [{"input": [[colour, 0]], "output": [[0, colour]]}]}
...     _ = open(os.path.join(root, sub, f"{sub}1.json"), "w").write(json.dumps(t))
>>> task = ARCTask(subsets=(f"{root}/a", f"{root}/b"), test_subset=f"{root}/b", num_aug=3,
...                canvas=4)
>>> s = summary(task)
>>> s["identifiers"], s["training_rows"], s["test_rows"]
(9, 12, 4)
"""

from __future__ import annotations

import resource
import sys
import time
import warnings

import torch

from rimppl.tasks.arc.task import ARCTask


def summary(task: ARCTask, split: bool = True, score: bool = False) -> dict:
    """Counts, sizes (bytes) and build times (seconds) of ``task``'s data."""
    out: dict = {}
    t0 = time.perf_counter()
    b = task.build
    t1 = time.perf_counter()
    groups = task.groups
    t2 = time.perf_counter()
    ds = task.training_set
    t3 = time.perf_counter()
    out["subsets"] = b.counts()
    out["dropped"] = b.dropped
    out["excluded_pairs"] = len(b.excluded)
    out["identifiers"] = task.meta.num_puzzle_identifiers
    out["augmented_puzzles"] = len(groups)
    out["training_examples"] = len(ds.examples)
    out["training_rows"] = len(ds)
    ex = ds.examples
    arrays = (
        ex.inputs,
        ex.outputs,
        ex.input_shapes,
        ex.output_shapes,
        ds.example_puzzle,
        ds.example_index,
        groups.puzzle,
        groups.k,
        groups.perm,
        groups.start,
    )
    out["training_set_bytes"] = sum(a.nbytes for a in arrays)
    out["time_load_compose"], out["time_augment"] = t1 - t0, t2 - t1
    out["time_training_set"] = t3 - t2
    t = time.perf_counter()
    task.stream(0).draw(768, step=0)
    out["time_draw_768"] = time.perf_counter() - t
    if split:
        t = time.perf_counter()
        sp = task.test_split()
        out["time_test_split"] = time.perf_counter() - t
        out["test_rows"] = len(sp)
        out["test_split_bytes"] = sp.inputs.nbytes + sp.labels.nbytes
        if score:
            t = time.perf_counter()
            out["perfect_scores"] = task.score(sp, sp.labels, torch.zeros(len(sp)))
            out["time_score"] = time.perf_counter() - t
    return out


def main(argv: list[str]) -> None:
    options = dict(a.split("=", 1) for a in argv)
    split = options.pop("split", "1") != "0"
    score = options.pop("score", "1") != "0"
    torch.set_num_threads(1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        task = ARCTask(**options)
        s = summary(task, split=split, score=score)
    for w in caught:
        print(f"warning: {w.message}")
    print(task)
    for key, value in s.items():
        if key.endswith("bytes"):
            value = f"{value / 1e6:,.1f} MB"
        elif key.startswith("time"):
            value = f"{value:.2f} s"
        elif isinstance(value, int):
            value = f"{value:,}"
        print(f"{key:20s} {value}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    print(f"{'peak_rss':20s} {peak:.2f} GB")


if __name__ == "__main__":  # pragma: no cover
    main(sys.argv[1:])
