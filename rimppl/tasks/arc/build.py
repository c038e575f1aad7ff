"""The reference compositions of ARC subsets, CPU-sized selections, and the leak check.

Subsets by name (TRM's names), read from a data root holding ``arc-agi-1/``, ``arc-agi-2/``
and ``conceptarc/`` (the layout of ../shared/data):

=============  ============================================  ======================
name           file(s)                                        tasks / pairs / tests
=============  ============================================  ======================
training       arc-agi-1/data/training/*.json                 400 / 1302 / 416
evaluation     arc-agi-1/data/evaluation/*.json               400 / 1363 / 419
training2      arc-agi-2/data/training/*.json                 1000 / 3232 / 1076
evaluation2    arc-agi-2/data/evaluation/*.json               120 / 359 / 167
concept        conceptarc/arc-agi_concept_challenges.json     160 / 427 / 480
=============  ============================================  ======================

A subset may also be given as a path (a folder of task files, or a Kaggle challenges file
whose solutions file sits beside it) or as ``arckit:<version>/<train|eval>``.

Versions: ``arc1`` = training + evaluation + concept, tested on evaluation; ``arc2`` =
training2 + evaluation2 + concept, tested on evaluation2. Every demonstration pair is training
data, and so are the test pairs of every subset but the test subset; only the test subset's
test outputs are held out.

ARC-AGI-2's training set holds 376 ARC-AGI-1 evaluation tasks (their pairs reshuffled between
train and test) and its evaluation set 6 more, so sets of the two versions must not be mixed:
:func:`compose` refuses any composition in which a held-out test pair, or a test task's id,
occurs in the training data, and lists the tasks.

>>> from rimppl.tasks.arc.io import Pair, Puzzle, Subset
>>> import numpy as np
>>> g = lambda *v: np.array([v], dtype=np.uint8)
>>> a = Subset("a", (Puzzle("t1", (Pair(g(1), g(2)),), (Pair(g(3), g(4)),), "x"),), "x")
>>> b = Subset("b", (Puzzle("t2", (Pair(g(5), g(6)),), (Pair(g(3), g(4)),), "y"),), "y")
>>> compose([a, b], test="b", leaks="error")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
rimppl.tasks.arc.build.ARCLeakError: 1 training pair(s) equal a held-out test pair: ['a/t1 = t2']...
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from rimppl.tasks.arc import io
from rimppl.tasks.base import TaskError

SUBSETS = {
    "training": "arc-agi-1/data/training",
    "evaluation": "arc-agi-1/data/evaluation",
    "training2": "arc-agi-2/data/training",
    "evaluation2": "arc-agi-2/data/evaluation",
    "concept": "conceptarc/arc-agi_concept_challenges.json",
}
VERSIONS = {
    "arc1": (("training", "evaluation", "concept"), "evaluation"),
    "arc2": (("training2", "evaluation2", "concept"), "evaluation2"),
}


class ARCLeakError(TaskError):
    """A composition whose training data holds held-out test pairs (the message lists them)."""


def default_data_root() -> Path | None:
    """../shared/data beside the repository, if this is a checkout that has it."""
    here = Path(__file__).resolve()
    candidate = here.parents[3].parent / "shared" / "data"
    return candidate if (candidate / "arc-agi-1").is_dir() else None


def load_subset(spec: str, data_root: str | Path | None, need_solutions: bool = True) -> io.Subset:
    """The subset ``spec``: a name of :data:`SUBSETS`, ``arckit:<version>/<which>``, or a path."""
    if spec.startswith("arckit:"):
        version, _, which = spec[len("arckit:") :].partition("/")
        return io.load_arckit(version or "arcagi", which or "train", name=spec)
    if spec in SUBSETS:
        if data_root is None:
            raise TaskError(
                f"ARC subset {spec!r} is read from a data root holding arc-agi-1/, arc-agi-2/ "
                "and conceptarc/; none was found beside the repository: pass data_root=PATH"
            )
        path = Path(data_root) / SUBSETS[spec]
        if not path.exists():
            raise TaskError(f"ARC subset {spec!r}: {path} does not exist (check data_root)")
    else:
        path = Path(spec)
        if not path.exists():
            raise TaskError(
                f"ARC subset {spec!r} is neither a known name ({sorted(SUBSETS)}), nor "
                "arckit:<version>/<train|eval>, nor an existing folder or challenges file"
            )
    if path.is_dir():
        return io.load_task_dir(path, name=spec, need_solutions=need_solutions)
    return io.load_challenges(path, name=spec, need_solutions=need_solutions)


@dataclass(frozen=True, eq=False)
class ARCBuild:
    """The puzzles of a composition, training subsets and the test subset alike.

    ``is_test[i]`` marks the test subset's puzzles, whose test outputs are held out;
    ``excluded`` lists the (puzzle, training pair) positions left out because the pair equals a
    held-out test pair of another task; ``dropped`` counts, per subset, the puzzles a
    selection left out, ``oversized`` those of them left out because a grid exceeds the size
    (the others were cut by ``max_tasks``).
    """

    puzzles: tuple[io.Puzzle, ...]
    subset_of: tuple[str, ...]
    is_test: tuple[bool, ...]
    test_subset: str
    dropped: dict[str, int]
    excluded: frozenset[tuple[int, int]] = frozenset()
    oversized: dict[str, int] = field(default_factory=dict)

    def _all_training_pairs(self, i: int) -> tuple[io.Pair, ...]:
        p = self.puzzles[i]
        return p.train if self.is_test[i] else p.train + p.test

    def training_pairs(self, i: int) -> tuple[io.Pair, ...]:
        """The training examples of puzzle i: its demonstrations, plus its test pairs unless
        it is a test puzzle, less the excluded ones."""
        pairs = self._all_training_pairs(i)
        return tuple(q for j, q in enumerate(pairs) if (i, j) not in self.excluded)

    def visible_grids(self, i: int) -> list[np.ndarray]:
        """Every grid of puzzle i that training may see (no held-out test output)."""
        p = self.puzzles[i]
        grids = [g for pair in self.training_pairs(i) for g in (pair.input, pair.output)]
        if self.is_test[i]:
            grids += [t.input for t in p.test]
        return grids

    @property
    def test_indices(self) -> list[int]:
        return [i for i, t in enumerate(self.is_test) if t]

    def counts(self) -> dict[str, tuple[int, int, int]]:
        """Per subset: (tasks, demonstration pairs, test inputs) kept."""
        out: dict[str, list[int]] = {}
        for p, s in zip(self.puzzles, self.subset_of, strict=True):
            c = out.setdefault(s, [0, 0, 0])
            c[0], c[1], c[2] = c[0] + 1, c[1] + len(p.train), c[2] + len(p.test)
        return {s: tuple(c) for s, c in out.items()}


def selection_note(build: ARCBuild, size: int, max_tasks: int) -> str:
    """Per subset, the tasks a build keeps of those read and why it left the others out
    ("" when it keeps them all).

    >>> from rimppl.tasks.arc.io import Pair, Puzzle
    >>> p = Puzzle("t", (Pair(np.zeros((1, 1), np.uint8), np.zeros((1, 1), np.uint8)),), (), "-")
    >>> b = ARCBuild((p,), ("a",), (True,), "a", {"a": 3}, oversized={"a": 2})
    >>> selection_note(b, 10, 2)
    'tasks kept: a 1 of 4 (2 have a grid over 10x10, 1 cut by max_tasks=2)'
    """
    if not any(build.dropped.values()):
        return ""
    kept = {s: c[0] for s, c in build.counts().items()}
    parts = []
    for name, dropped in build.dropped.items():
        big = build.oversized.get(name, 0)
        why = [f"{big} {'has' if big == 1 else 'have'} a grid over {size}x{size}"] if big else []
        if dropped > big:
            why.append(f"{dropped - big} cut by max_tasks={max_tasks}")
        n = kept.get(name, 0)
        parts.append(f"{name} {n} of {n + dropped}" + (f" ({', '.join(why)})" if why else ""))
    return "tasks kept: " + ", ".join(parts)


def fits(puzzle: io.Puzzle, size: int) -> bool:
    """Every known grid of the puzzle has at most ``size`` rows and columns."""
    return all(max(g.shape) <= size for g in puzzle.grids())


def _order_key(task_id: str) -> bytes:
    """A fixed pseudo-random order of task ids (sorted ids would group ConceptARC's concepts)."""
    return hashlib.sha256(task_id.encode()).digest()


def select(subset: io.Subset, max_size: int = 0, max_tasks: int = 0) -> tuple[io.Puzzle, ...]:
    """The puzzles whose grids fit ``max_size`` (0: any), at most ``max_tasks`` of them (0:
    all), chosen deterministically by a hash of the id, returned in id order."""
    kept = [p for p in subset.puzzles if not max_size or fits(p, max_size)]
    if max_tasks and len(kept) > max_tasks:
        kept = sorted(kept, key=lambda p: _order_key(p.id))[:max_tasks]
        kept.sort(key=lambda p: p.id)
    return tuple(kept)


def _pair_key(pair: io.Pair) -> bytes:
    parts = [pair.input, pair.output]
    return b"|".join(np.array(g.shape, np.int64).tobytes() + g.tobytes() for g in parts)


LEAK_RULES = ("drop", "keep", "error")


def compose(
    subsets: list[io.Subset],
    test: str,
    max_size: int = 0,
    max_tasks: int = 0,
    leaks: str = "drop",
) -> ARCBuild:
    """The build of ``subsets`` (the test subset among them) with ``test`` as the test set;
    each subset is cut to ``max_size`` / ``max_tasks`` (see :func:`select`).

    Raises ARCLeakError where a test task's id occurs in a training subset (mixed versions).
    A training pair of another task equal to a held-out test pair (ARC-AGI-1 has one:
    training 40853293's test pair is evaluation 070dd51e's) is, by ``leaks``: ``"drop"``
    left out, with a warning; ``"keep"`` kept as the reference does, with a warning;
    ``"error"`` refused. Warns where a task id occurs in two training subsets.
    """
    if leaks not in LEAK_RULES:
        raise TaskError(f"ARC leaks must be one of {LEAK_RULES}, got {leaks!r}")
    names = [s.name for s in subsets]
    if test not in names:
        raise TaskError(f"the ARC test subset {test!r} is not among the subsets {names}")
    if len(set(names)) != len(names):
        raise TaskError(f"ARC subsets must be distinct, got {names}")
    puzzles, subset_of, is_test, dropped, oversized = [], [], [], {}, {}
    for s in subsets:
        kept = select(s, max_size, max_tasks)
        dropped[s.name] = len(s) - len(kept)
        oversized[s.name] = sum(not fits(p, max_size) for p in s.puzzles) if max_size else 0
        puzzles += kept
        subset_of += [s.name] * len(kept)
        is_test += [s.name == test] * len(kept)
    build = ARCBuild(
        tuple(puzzles), tuple(subset_of), tuple(is_test), test, dropped, oversized=oversized
    )
    if not build.test_indices:
        raise TaskError(
            f"the ARC test subset {test!r} has no puzzle left after the selection "
            f"(max_size={max_size}, max_tasks={max_tasks}): loosen it"
        )
    excluded = check_no_leak(build, leaks)
    if leaks == "drop" and excluded:
        build = replace(build, excluded=frozenset(excluded))
    return build


def _listing(ids) -> str:
    ids = sorted(ids)
    return f"{ids[:12]}{' ...' if len(ids) > 12 else ''}"


def check_no_leak(build: ARCBuild, leaks: str = "error") -> list[tuple[int, int]]:
    """Refuse test task ids in the training data; return the (puzzle, pair) positions of
    training pairs equal to another task's held-out test pair (or refuse them: ``"error"``)."""
    test_ids = {build.puzzles[i].id for i in build.test_indices}
    mixed = {}
    for i, p in enumerate(build.puzzles):
        if not build.is_test[i] and p.id in test_ids:
            mixed.setdefault(p.id, build.subset_of[i])
    if mixed:
        raise ARCLeakError(
            f"{len(mixed)} test task(s) of {build.test_subset!r} also occur in the training "
            f"subsets {sorted(set(mixed.values()))}: {_listing(mixed)}; ARC-AGI-2's sets "
            "contain ARC-AGI-1 evaluation tasks, so compose each version from its own "
            "subsets (version arc1 or arc2)"
        )
    held = {}
    for i in build.test_indices:
        for t in build.puzzles[i].test:
            if t.output is not None:
                held[_pair_key(t)] = build.puzzles[i].id
    hits, found = [], []
    for i, p in enumerate(build.puzzles):
        for j, pair in enumerate(build._all_training_pairs(i)):
            owner = held.get(_pair_key(pair))
            if owner is not None and owner != p.id:
                hits.append((i, j))
                found.append(f"{build.subset_of[i]}/{p.id} = {owner}")
    if found and leaks == "error":
        raise ARCLeakError(
            f"{len(found)} training pair(s) equal a held-out test pair: {_listing(found)}; "
            "pass leaks='drop' to leave them out or 'keep' to train on them as the reference does"
        )
    if found:
        action = "left out" if leaks == "drop" else "kept (the reference's choice)"
        warnings.warn(
            f"{len(found)} ARC training pair(s) equal a held-out test pair and are {action}: "
            f"{_listing(found)}",
            stacklevel=3,
        )
    seen: dict[str, str] = {}
    twice = set()
    for i, p in enumerate(build.puzzles):
        if p.id in seen and seen[p.id] != build.subset_of[i]:
            twice.add(p.id)
        seen.setdefault(p.id, build.subset_of[i])
    if twice:
        warnings.warn(
            f"{len(twice)} ARC task id(s) occur in two training subsets and are trained on "
            f"twice: {_listing(twice)}",
            stacklevel=3,
        )
    return hits
