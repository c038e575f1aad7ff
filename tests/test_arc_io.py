"""ARC loaders against the real files and their PROVENANCE counts, the arckit adapter with a
fake module, and every malformed input naming its file and task.

The counts oracle is the text of each data folder's PROVENANCE.md (verified there by an
independent copy), parsed here with regular expressions.
"""

from __future__ import annotations

import json
import re
import types
from pathlib import Path

import numpy as np
import pytest

from rimppl.tasks.arc import io
from rimppl.tasks.arc.build import SUBSETS, load_subset
from rimppl.tasks.base import TaskError

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} not found (the shared ARC copies are not on this machine)")
    return path


def provenance_counts() -> dict[str, tuple[int, int, int]]:
    """(tasks, train pairs, test inputs) per subset, read from the PROVENANCE files."""
    out = {}
    for folder, suffix in (("arc-agi-1", ""), ("arc-agi-2", "2")):
        text = _need(DATA / folder / "PROVENANCE.md").read_text()
        for name in ("training", "evaluation"):
            m = re.search(rf"- {name}: (\d+) tasks, (\d+) train pairs, (\d+) test pairs", text)
            out[name + suffix] = tuple(int(v) for v in m.groups())
    text = _need(DATA / "conceptarc" / "PROVENANCE.md").read_text()
    m = re.search(r"(\d+) tasks, (\d+) train \(demonstration\) pairs, (\d+) test inputs", text)
    out["concept"] = tuple(int(v) for v in m.groups())
    return out


@pytest.fixture(scope="module")
def subsets():
    _need(DATA / "arc-agi-1")
    return {name: load_subset(name, DATA) for name in SUBSETS}


def test_loader_counts_equal_provenance(subsets):
    want = provenance_counts()
    assert set(want) == set(subsets)
    for name, subset in subsets.items():
        assert subset.counts == want[name], name
        assert subset.has_solutions


def test_loaded_grids_equal_the_json(subsets):
    """A few tasks of every subset, compared cell by cell with a plain json.load."""
    rng = np.random.default_rng(0)
    for name, subset in subsets.items():
        for i in rng.choice(len(subset), 3, replace=False):
            p = subset.puzzles[i]
            if name == "concept":
                raw = json.loads((DATA / SUBSETS[name]).read_text())[p.id]
                sol = DATA / SUBSETS[name].replace("challenges", "solutions")
                outputs = json.loads(sol.read_text())[p.id]
                for t, o in zip(raw["test"], outputs, strict=True):
                    t["output"] = o
            else:
                raw = json.loads((DATA / SUBSETS[name] / f"{p.id}.json").read_text())
            for kind in ("train", "test"):
                for pair, entry in zip(getattr(p, kind), raw[kind], strict=True):
                    assert pair.input.tolist() == entry["input"]
                    assert pair.output.tolist() == entry["output"]
                    assert pair.input.dtype == np.uint8


def test_arc_agi_2_listing_files_match(subsets):
    for name in ("training", "evaluation"):
        listed = (DATA / "arc-agi-2" / "data" / f"{name}.txt").read_text().split()
        assert sorted(listed) == [p.id for p in subsets[name + "2"].puzzles]


# ---------------------------------------------------------------- arckit


class _FakeTask:
    def __init__(self, task_id, train, test):
        self.id, self.train, self.test = task_id, train, test


def _fake_arckit(tasks_train, tasks_eval):
    calls = []

    def load_data(version="latest"):
        calls.append(version)
        if version == "nope":
            raise ValueError(f"Unknown ARC dataset version: {version}")
        return tasks_train, tasks_eval

    return types.SimpleNamespace(load_data=load_data, calls=calls)


def test_arckit_adapter_with_a_fake_module():
    a = np.array([[1, 2], [3, 4]])
    fake = _fake_arckit(
        [_FakeTask("bbb", [(a, a.T)], [(a, a[::-1])]), _FakeTask("aaa", [(a, a)], [(a, a)])],
        [_FakeTask("ccc", [(a, a)], [(a, a)])],
    )
    train = io.load_arckit("arcagi", "train", module=fake)
    assert fake.calls == ["arcagi"]
    assert [p.id for p in train.puzzles] == ["aaa", "bbb"]
    assert train.counts == (2, 2, 2)
    assert train.puzzles[1].train[0].output.tolist() == a.T.tolist()
    assert train.puzzles[1].test[0].output.dtype == np.uint8
    assert [p.id for p in io.load_arckit("arcagi", "eval", module=fake).puzzles] == ["ccc"]
    with pytest.raises(io.ARCFormatError, match="arckit cannot load it"):
        io.load_arckit("nope", "train", module=fake)
    with pytest.raises(io.ARCFormatError, match="'train' or 'eval'"):
        io.load_arckit("arcagi", "test", module=fake)
    bad = _fake_arckit([_FakeTask("bad1", [(a, a + 9)], [(a, a)])], [])
    with pytest.raises(io.ARCFormatError, match=r"arckit:arcagi/train: task bad1: .*outside 0-9"):
        io.load_arckit("arcagi", "train", module=bad)


def test_arckit_missing_fails_in_one_line_naming_pip(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_arckit(name, *args, **kwargs):
        if name == "arckit":
            raise ImportError("No module named 'arckit'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_arckit)
    with pytest.raises(io.ARCFormatError) as err:
        load_subset("arckit:arcagi/train", None)
    assert "pip install arckit" in str(err.value) and "\n" not in str(err.value)


# ---------------------------------------------------------------- malformed inputs

GOOD = {
    "train": [{"input": [[1, 2]], "output": [[2, 1]]}],
    "test": [{"input": [[3]], "output": [[4]]}],
}
SIDES = ["train.0.input", "train.0.output", "test.0.input", "test.0.output"]


def _task_with(path: str, value) -> dict:
    """GOOD with the grid at ``path`` ("train.0.input", ...) replaced by ``value``."""
    task = json.loads(json.dumps(GOOD))
    kind, index, side = path.split(".")
    task[kind][int(index)][side] = value
    return task


BAD_GRIDS = {
    "ragged": ([[1, 2], [3]], "ragged grid"),
    "colour 10": ([[1, 10]], "colour 10 at row 0, column 1 is outside 0-9"),
    "colour -1": ([[-1]], "colour -1"),
    "float cell": ([[1.0, 2]], "found float"),
    "bool cell": ([[True]], "found bool"),
    "string cell": ([["1"]], "found str"),
    "null cell": ([[None]], "found NoneType"),
    "no rows": ([], "non-empty list of rows"),
    "empty rows": ([[]], "empty grid"),
    "not a list": ("12", "non-empty list of rows"),
    "31 rows": ([[0]] * 31, "31x1 grid exceeds"),
    "31 columns": ([[0] * 31], "1x31 grid exceeds"),
}


@pytest.mark.parametrize("case", sorted(BAD_GRIDS))
@pytest.mark.parametrize("where", SIDES)
def test_bad_grid_in_a_task_file_names_file_and_task(tmp_path, case, where):
    value, message = BAD_GRIDS[case]
    path = tmp_path / "deadbeef.json"
    path.write_text(json.dumps(_task_with(where, value)))
    with pytest.raises(io.ARCFormatError) as err:
        io.load_task_dir(tmp_path)
    text = str(err.value)
    assert str(path) in text and "task deadbeef" in text and message in text
    assert isinstance(err.value, TaskError)


@pytest.mark.parametrize("case", ["ragged", "colour 10", "float cell", "31 rows", "empty rows"])
def test_bad_grid_in_a_combined_file_names_file_and_task(tmp_path, case):
    value, message = BAD_GRIDS[case]
    challenges = tmp_path / "arc-agi_x_challenges.json"
    challenges.write_text(json.dumps({"good1": GOOD, "task7": _task_with("train.0.input", value)}))
    with pytest.raises(io.ARCFormatError) as err:
        io.load_challenges(challenges)
    assert str(challenges) in str(err.value) and "task task7" in str(err.value)
    assert message in str(err.value)
    # ... and a bad grid in the solutions file names that file
    challenges.write_text(json.dumps({"task7": {**GOOD, "test": [{"input": [[3]]}]}}))
    solutions = tmp_path / "arc-agi_x_solutions.json"
    solutions.write_text(json.dumps({"task7": [value]}))
    with pytest.raises(io.ARCFormatError) as err:
        io.load_challenges(challenges)
    assert str(solutions) in str(err.value) and "task task7" in str(err.value)


def test_malformed_json_names_file_and_task(tmp_path):
    path = tmp_path / "cafe01.json"
    path.write_text('{"train": [{"input": [[1, 2]], "output": [[2, 1]]}], "test": [')
    with pytest.raises(io.ARCFormatError, match=rf"{path}: task cafe01: malformed JSON at line 1"):
        io.load_task_file(path)
    combined = tmp_path / "c_challenges.json"
    text = json.dumps({"aaa": GOOD, "bbb": GOOD})
    cut = text.rindex("[[4]]")
    combined.write_text(text[:cut] + "[[4,, ]]" + text[cut + 5 :])
    with pytest.raises(io.ARCFormatError) as err:
        io.load_challenges(combined)
    assert str(combined) in str(err.value) and "task bbb (near)" in str(err.value)


def test_a_file_that_is_not_utf8_names_file_task_and_byte(tmp_path):
    path = tmp_path / "cafe02.json"
    path.write_bytes(json.dumps(GOOD).encode().replace(b"[[3]]", b"[[3\xff]]"))
    with pytest.raises(io.ARCFormatError) as err:
        io.load_task_file(path)
    column = json.dumps(GOOD).index("[[3]]") + 4
    assert str(err.value) == (
        f"{path}: task cafe02: is not UTF-8 text (byte 0xff at line 1, column {column}: invalid "
        "start byte): save the file as UTF-8"
    )
    combined = tmp_path / "c_challenges.json"
    text = json.dumps({"aaa": GOOD, "bbb": GOOD}, indent=1).encode()
    cut = text.rindex(b"4")  # in task bbb, the last one
    combined.write_bytes(text[:cut] + b"\xc3(" + text[cut:])
    with pytest.raises(io.ARCFormatError) as err:
        io.load_challenges(combined)
    assert str(err.value).startswith(f"{combined}: task bbb (near): is not UTF-8 text (byte 0xc3")


@pytest.mark.parametrize(
    "cell, shown",
    [(10**30, "1000000000000000000000000000000"), (-(2**63) - 1, "-9223"), (256, "256")],
)
def test_a_huge_or_wrapping_cell_is_named_not_overflowed(tmp_path, cell, shown):
    path = tmp_path / "big.json"
    path.write_text(json.dumps(_task_with("test.0.output", [[1, 2], [3, cell]])))
    with pytest.raises(io.ARCFormatError) as err:
        io.load_task_file(path)
    assert str(err.value).startswith(
        f"{path}: task big: test input 0 output: colour {shown}"
    ) and str(err.value).endswith("at row 1, column 1 is outside 0-9")


def test_missing_pieces_name_file_and_task(tmp_path):
    cases = {
        "noout": ({"train": [{"input": [[1]]}], "test": GOOD["test"]}, "has no output"),
        "notest": ({"train": GOOD["train"]}, "'train' and 'test'"),
        "emptytrain": ({"train": [], "test": GOOD["test"]}, "no demonstration"),
        "emptytest": ({"train": GOOD["train"], "test": []}, "'test' must be a non-empty"),
        "listtask": ([1, 2], "'train' and 'test'"),
        "pairnotdict": ({"train": [[[1]]], "test": GOOD["test"]}, "an 'input' grid"),
    }
    for task_id, (content, message) in cases.items():
        folder = tmp_path / task_id
        folder.mkdir()
        (folder / f"{task_id}.json").write_text(json.dumps(content))
        with pytest.raises(io.ARCFormatError) as err:
            io.load_task_dir(folder)
        assert f"task {task_id}" in str(err.value) and message in str(err.value), task_id
        assert str(folder / f"{task_id}.json") in str(err.value)


def test_a_test_input_without_solution_only_where_one_is_needed(tmp_path):
    (tmp_path / "abc.json").write_text(json.dumps({**GOOD, "test": [{"input": [[3]]}]}))
    with pytest.raises(io.ARCFormatError, match=r"abc.json: task abc: test input 0 has no output"):
        io.load_task_dir(tmp_path)
    subset = io.load_task_dir(tmp_path, need_solutions=False)
    assert subset.puzzles[0].test[0].output is None and not subset.has_solutions
    # a challenges file without a solutions file beside it: the same rule
    challenges = tmp_path / "k_challenges.json"
    challenges.write_text(json.dumps({"abc": {**GOOD, "test": [{"input": [[3]]}]}}))
    with pytest.raises(io.ARCFormatError, match=r"k_challenges.json: task abc: test input 0"):
        io.load_challenges(challenges)
    assert not io.load_challenges(challenges, need_solutions=False).has_solutions


def test_solutions_that_disagree_with_challenges(tmp_path):
    challenges = tmp_path / "s_challenges.json"
    solutions = tmp_path / "s_solutions.json"
    tasks = {"t1": {**GOOD, "test": [{"input": [[3]]}, {"input": [[5]]}]}, "t2": GOOD}
    challenges.write_text(json.dumps(tasks))
    cases = {
        "missing task": ({"t1": [[[4]], [[6]]]}, "task t2: the solutions disagree"),
        "extra task": ({"t1": [[[4]], [[6]]], "t2": [[[4]]], "t3": [[[1]]]}, "task t3"),
        "too few": ({"t1": [[[4]]], "t2": [[[4]]]}, "task t1: 1 solutions for the 2 test inputs"),
        "not a list": ({"t1": 4, "t2": [[[4]]]}, "task t1: 4 solutions for the 2"),
        "inline differs": ({"t1": [[[4]], [[6]]], "t2": [[[9]]]}, "task t2: solution 0 disagrees"),
    }
    for case, (answers, message) in cases.items():
        solutions.write_text(json.dumps(answers))
        with pytest.raises(io.ARCFormatError) as err:
            io.load_challenges(challenges)
        assert str(solutions) in str(err.value) and message in str(err.value), case
    solutions.write_text(json.dumps({"t1": [[[4]], [[6]]], "t2": [[[4]]]}))
    subset = io.load_challenges(challenges)
    assert subset.counts == (2, 2, 3) and subset.puzzles[0].test[1].output.tolist() == [[6]]


def test_duplicate_task_ids_and_listing_mismatch(tmp_path):
    combined = tmp_path / "d_challenges.json"
    good = json.dumps(GOOD)
    combined.write_text(f'{{"aa": {good}, "aa": {good}}}')
    with pytest.raises(io.ARCFormatError, match=r"d_challenges.json: task aa: the key 'aa' "):
        io.load_challenges(combined)
    folder = tmp_path / "training"
    folder.mkdir()
    (folder / "t1.json").write_text(json.dumps(GOOD))
    (tmp_path / "training.txt").write_text("t1\nt2\n")
    with pytest.raises(io.ARCFormatError, match=r"training.txt: task t2: the listing disagrees"):
        io.load_task_dir(folder)
    (tmp_path / "training.txt").write_text("t1\n")
    assert io.load_task_dir(folder).counts == (1, 1, 1)


def test_unknown_subsets_and_missing_roots_are_one_line_errors(tmp_path):
    with pytest.raises(TaskError, match="neither a known name"):
        load_subset("trainnig", DATA)
    with pytest.raises(TaskError, match="pass data_root=PATH"):
        load_subset("training", None)
    with pytest.raises(TaskError, match="does not exist"):
        load_subset("training", tmp_path)
    with pytest.raises(io.ARCFormatError, match="holds no"):
        io.load_task_dir(tmp_path)
