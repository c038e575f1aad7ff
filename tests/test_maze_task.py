"""MazeTask: the Task protocol (meta, resumable stream, held-out split, metrics, verifier),
files and the generation cache, and the held-out layouts never reaching training."""

import networkx as nx
import numpy as np
import pytest
import torch

from rimppl.tasks import TASKS, task_options
from rimppl.tasks.base import TaskError
from rimppl.tasks.grids import dihedral_batch
from rimppl.tasks.maze import task as maze_task
from rimppl.tasks.maze.encoding import Mazes, decode, layout_keys
from rimppl.tasks.maze.generate import generate_dataset, label_mazes
from rimppl.tasks.maze.io import write_maze_csv
from rimppl.tasks.maze.task import MazeTask

SMALL = dict(size=5, min_path=7, train_size=12, test_size=6, cache=False)


@pytest.fixture(scope="module")
def data():
    test, train = generate_dataset(5, 7, train=12, test=6, seed=0, holdout=True)  # as the task
    return train, test


def folder_with(tmp_path, train, test):
    write_maze_csv(tmp_path / "train.csv", train)
    write_maze_csv(tmp_path / "test.csv", test)
    return str(tmp_path)


def test_registered_with_typed_options():
    task = TASKS.build(
        "maze", size="5", min_path="7", train_size="12", test_size="6", cache="false"
    )
    assert isinstance(task, MazeTask) and task.options.size == 5 and task.options.cache is False
    o = task_options("maze")()
    assert (o.size, o.min_path, o.train_size, o.test_size) == (30, 110, 1000, 1000)
    assert not o.augment and o.data_dir == ""
    assert MazeTask().meta == maze_task.TaskMeta(6, 900, 1)  # lazy: nothing generated yet
    with pytest.raises(TaskError, match="no option"):
        TASKS.build("maze", walls=0.3)


@pytest.mark.parametrize(
    "options, match",
    [
        (dict(size=1), "size: must be an integer >= 2"),
        (dict(min_path=-1), "min_path: must be an integer >= 0"),
        (dict(size=10, min_path=110), "no 10x10 maze"),
        (dict(size=5, min_path=7, train_size=0), "must be >= 1 to generate"),
        (dict(workers=0), "workers must be >= 1"),
        (dict(data_dir="x", test_size=-1), "test_size must be >= 0"),
    ],
)
def test_bad_options_fail_at_construction(options, match):
    with pytest.raises(TaskError, match=match):
        MazeTask(**options)


def test_generated_split_is_the_generator_output_and_labels_pass(data):
    train, test = data
    task = MazeTask(**SMALL)
    split = task.test_split()
    assert split.inputs.dtype == torch.long and split.inputs.shape == (6, 25)
    assert np.array_equal(split.inputs.numpy(), test.inputs)
    assert (split.puzzle_ids == 0).all() and task.test_split() is split
    assert task.verify(split.inputs, split.labels).eq(0).all()
    assert torch.equal(split.info["shortest"], torch.as_tensor(test.ratings))


def test_stream_is_resumable_and_never_draws_test_layouts(data):
    train, test = data
    task = MazeTask(**SMALL)
    stream = task.stream(seed=3)
    a, b = stream.draw(16, step=5), task.stream(seed=3).draw(16, step=5)
    assert torch.equal(a.inputs, b.inputs) and torch.equal(a.labels, b.labels)
    assert not torch.equal(a.inputs, stream.draw(16, step=6).inputs)
    assert not torch.equal(a.inputs, stream.draw(16, step=5, rank=1).inputs)
    assert not torch.equal(a.inputs, task.stream(seed=4).draw(16, step=5).inputs)
    rows = {r.tobytes() for r in train.inputs.astype(np.int64)}
    assert all(r.tobytes() in rows for r in a.inputs.numpy())  # training rows, unchanged
    assert a.puzzle_ids.tolist() == [0] * 16
    assert not set(layout_keys(a.inputs)) & set(test.layouts())


def test_augmented_rows_are_dihedral_images_with_valid_optimal_labels(data):
    train, _ = data
    task = MazeTask(**SMALL, augment=True)
    batch = task.stream(seed=0).draw(64, step=1)
    grids = torch.as_tensor(train.inputs.astype(np.int64)).view(-1, 5, 5)
    images = {
        dihedral_batch(grids, np.full(len(grids), k)).flatten(1)[i].numpy().tobytes()
        for k in range(8)
        for i in range(len(grids))
    }
    assert all(r.numpy().tobytes() in images for r in batch.inputs)
    assert task.verify(batch.inputs, batch.labels).eq(0).all()  # still shortest paths
    relabelled, _ = label_mazes(batch.inputs.numpy().astype(np.uint8), 5)
    # ...but often not the tie rule's: why augmentation is off by default
    assert (relabelled != batch.labels.numpy()).any(1).sum() > 0


def test_augmentation_never_turns_a_training_maze_into_a_test_layout(tmp_path, data):
    train, test = data
    turned = dihedral_batch(torch.as_tensor(test.inputs[:1].astype(np.int64)).view(1, 5, 5), [1])
    q = turned.reshape(1, 25).numpy().astype(np.uint8)
    a, r = label_mazes(q, 5)
    extra = Mazes(
        np.concatenate([train.inputs, q]),
        np.concatenate([train.labels, a]),
        np.concatenate([train.ratings, r]),
        train.sources + ("turned",),
    )
    task = MazeTask(
        size=5, data_dir=folder_with(tmp_path, extra, test), train_size=0, test_size=0, augment=True
    )
    drawn = task.stream(seed=0).draw(4000, step=0)
    assert not set(layout_keys(drawn.inputs)) & set(test.layouts())
    assert (drawn.inputs == torch.as_tensor(q.astype(np.int64))).all(1).any()  # still drawn


def test_score_tells_exact_from_valid_optimal_from_valid(data):
    # 12 test mazes: under the held-out rule the first 6 of seed 0 all have one shortest path
    task = MazeTask(**{**SMALL, "test_size": 12})
    split = task.test_split()
    perfect = task.score(split, split.labels, q_halt=None)
    assert perfect == {"exact": 1.0, "valid_optimal": 1.0, "valid": 1.0, "cell": 1.0}
    bare = task.score(split, split.inputs, q_halt=None)
    assert bare["exact"] == bare["valid"] == bare["valid_optimal"] == 0 and 0 < bare["cell"] < 1
    # another shortest path than the label's, for every row that has one
    preds, others = split.labels.clone(), 0
    for i, row in enumerate(split.inputs):
        g = nx.grid_2d_graph(5, 5)
        g.remove_nodes_from([divmod(int(c), 5) for c in torch.nonzero(row == 1)[:, 0]])
        s, t = (divmod(int(torch.nonzero(row == k)[0]), 5) for k in (3, 4))
        for path in nx.all_shortest_paths(g, s, t):
            cand = row.clone()
            cand[[r * 5 + c for r, c in path[1:-1]]] = 5
            if not torch.equal(cand, split.labels[i]):
                preds[i], others = cand, others + 1
                break
    assert others > 0
    scores = task.score(split, preds, q_halt=None)
    assert scores["exact"] == pytest.approx(1 - others / len(split))
    assert scores["valid_optimal"] == scores["valid"] == 1.0
    assert task.headline == "exact" and task.has_verifier


def test_verify_checks_the_row_length():
    task = MazeTask(**SMALL)
    with pytest.raises(TaskError, match="rows of 9 tokens"):
        task.verify(torch.ones(1, 9, dtype=torch.long), torch.ones(1, 9, dtype=torch.long))


def test_data_dir_reads_files_and_checks_them(tmp_path, data):
    train, test = data
    folder = folder_with(tmp_path, train, test)
    task = MazeTask(size=5, data_dir=folder, train_size=0, test_size=4)
    assert len(task.test_split()) == 4
    assert task.stream(seed=0).draw(2, step=0).inputs.shape == (2, 25)
    with pytest.raises(TaskError, match="holds 5x5 mazes but the task's size is 30: pass size=5"):
        MazeTask(data_dir=folder).test_split()
    with pytest.raises(TaskError, match="has 6 rows; the task asks for 10"):
        MazeTask(size=5, data_dir=folder, train_size=0, test_size=10).test_split()
    with pytest.raises(TaskError, match="no train.csv"):
        MazeTask(size=5, data_dir=str(tmp_path / "nowhere")).test_split()
    overlap = tmp_path / "overlap"
    overlap.mkdir()
    folder_with(overlap, train, train)
    with pytest.raises(TaskError, match="12 wall layouts are in both"):
        MazeTask(size=5, data_dir=str(overlap), train_size=0, test_size=0).test_split()


def test_generated_data_is_cached_and_read_back(tmp_path, monkeypatch, data):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    options = {**SMALL, "cache": True}
    first = MazeTask(**options)
    first.stream(seed=0)  # training draws both splits (a test split alone: test_maze_pace)
    x = first.test_split().inputs
    files = sorted(p.name for p in first.cache_dir.iterdir())
    assert files == ["test.csv", "train.csv"] and str(first.cache_dir).startswith(str(tmp_path))

    def no_generation(*args, **kwargs):
        raise AssertionError("the cache was not used")

    monkeypatch.setattr(maze_task, "generate_dataset", no_generation)
    again = MazeTask(**options)
    assert torch.equal(again.test_split().inputs, x)
    assert decode(again.stream(seed=0).draw(1, step=0).inputs)[0].count("S") == 1
    other = MazeTask(**{**options, "data_seed": 1})
    assert other.cache_dir != first.cache_dir
    with pytest.raises(AssertionError, match="cache was not used"):
        other.stream(seed=0)
