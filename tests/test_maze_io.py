"""Maze CSV files and tokens: round trips, every malformed-file error naming file, line and
problem, and (when a copy is present) the published Maze-Hard files with the tie rule."""

from pathlib import Path

import numpy as np
import pytest
import torch

from rimppl.tasks.base import TaskError
from rimppl.tasks.maze.encoding import (
    CHARSET,
    Mazes,
    decode,
    encode,
    grid_size,
    layout_keys,
    maze_parts,
)
from rimppl.tasks.maze.generate import generate_dataset, label_mazes
from rimppl.tasks.maze.io import (
    HEADER,
    MazeFormatError,
    format_maze_csv,
    read_maze_csv,
    write_maze_csv,
)
from rimppl.tasks.maze.verifier import verify

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "maze-30x30-hard-1k"

Q = "S  # G  #"  # 3x3: rows "S  ", "# G", "  #"
A = "So #oG  #"  # the tie rule's path: S -> (0,1) -> (1,1) -> G, 3 moves
RING = "S    ##  ##   G "  # 4x4: a block of walls with a route on either side
AROUND = "Sooo ##o ##o  Go"  # the long way round: 7 moves (the short one has 5)


def write(tmp_path, text, name="m.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_tokens_round_trip_and_match_the_reference_ids():
    strings = ["".join(np.random.default_rng(i).choice(list(CHARSET), 16)) for i in range(5)]
    tokens = encode(strings)
    assert decode(tokens) == strings
    assert encode([CHARSET]).tolist() == [[1, 2, 3, 4, 5]]
    assert grid_size(900) == 30 and grid_size(4) == 2
    with pytest.raises(TaskError, match="not a square"):
        grid_size(10)
    with pytest.raises(TaskError, match="outside"):
        encode(["S.G#"])
    with pytest.raises(TaskError, match="row 1 has 3"):
        encode(["S G#", "SG#"])
    with pytest.raises(TaskError, match="not a maze character"):
        decode(torch.tensor([[0, 1, 2, 3]]))
    open_, start, goal = maze_parts(encode([Q]))
    assert open_.shape == (1, 3, 3) and (start.item(), goal.item()) == (0, 5)
    with pytest.raises(TaskError, match="2 'G' cells"):
        maze_parts(encode(["S G#G  # "]))
    assert layout_keys(encode([Q])) == layout_keys(encode([A])) != layout_keys(encode([Q[::-1]]))


def test_files_round_trip(tmp_path):
    test, train = generate_dataset(6, 9, train=5, test=3, seed=0)
    for mazes in (train, test):
        path = tmp_path / "x.csv"
        write_maze_csv(path, mazes)
        back = read_maze_csv(path)
        assert np.array_equal(back.inputs, mazes.inputs)
        assert np.array_equal(back.labels, mazes.labels)
        assert np.array_equal(back.ratings, mazes.ratings) and back.sources == mazes.sources
        assert back.size == 6
    assert read_maze_csv(path, limit=2).inputs.shape == (2, 36)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # atomic, clean


def test_any_size_is_read_and_the_label_is_checked_not_recomputed(tmp_path):
    # a 2x2 maze whose label is a shortest path, but not the tie rule's (Down first)
    path = write(tmp_path, "source,q,a,rating\nx,S  G,So G,2\n")
    mazes = read_maze_csv(path)
    assert mazes.size == 2 and decode(mazes.labels) == ["So G"]
    assert decode(label_mazes(mazes.inputs, 2)[0]) == ["S oG"]
    assert decode(label_mazes(encode([Q]).numpy().astype(np.uint8), 3)[0]) == [A]
    assert read_maze_csv(write(tmp_path, f"source,q,a,rating\nx,{Q},{A},3\n")).size == 3


BAD_FILES = [
    ("", ":1: expected the header source,q,a,rating, got an empty file"),
    ("source,question,answer,rating\n", ":1: expected the header"),
    (f"source,q,a,rating\nx,{Q},{A}\n", ":2: expected 4 fields"),
    (f"source,q,a,rating\n\nx,{Q},{A},3\n", ":2: blank line"),
    (f"source,q,a,rating\nx,{Q},{A},3\nx,S #G,So#G,2\n", ":3: ragged file: q has 4"),
    ("source,q,a,rating\nx,S  #G,So #G,2\n", ":2: q has 5 characters, not S\\*S"),
    ("source,q,a,rating\nx,S #G,So#G#,2\n", ":2: q has 4 characters, a has 5"),
    ("source,q,a,rating\nx,S  .  G  ,S  .  G  ,2\n", ":2: q has '.' at row 1, column 0"),
    ("source,q,a,rating\nx,S #G,S*#G,2\n", ":2: a has '\\*' at row 0, column 1"),
    ("source,q,a,rating\nx,So#G,So#G,2\n", ":2: q has a path cell 'o' at row 0, column 1"),
    ("source,q,a,rating\nx,S   ,S   ,2\n", ":2: q has 0 'G' cells"),
    ("source,q,a,rating\nx,SSG ,SSG ,2\n", ":2: q has 2 'S' cells"),
    (
        "source,q,a,rating\nx,S #G,S  G,2\n",
        ":2: a differs from q at row 1, column 0 \\(q '#', a ' '\\)",
    ),
    ("source,q,a,rating\nx,S #G,S oG,2\n", ":2: a differs from q at row 1, column 0"),
    ("source,q,a,rating\nx,S #G,So#G,two\n", ":2: rating 'two' is not an integer"),
    ("source,q,a,rating\nx,S #G,So#G,3\n", ":2: rating 3 is not the label's path length"),
    ("source,q,a,rating\nx,S #G,S #G,1\n", ":2: a is not a shortest path \\(the 'o' cells"),
    (
        f"source,q,a,rating\nx,{RING},{AROUND},7\n",
        ":2: a is not a shortest path \\(2 moves longer than the shortest path\\)",
    ),
]


@pytest.mark.parametrize("text, match", BAD_FILES)
def test_malformed_files_fail_naming_file_line_and_problem(tmp_path, text, match):
    path = write(tmp_path, text)
    with pytest.raises(MazeFormatError, match=f"^{path}{match}"):
        read_maze_csv(path)


@pytest.mark.parametrize("good_rows", [0, 1, 2000])  # 2000 rows: past the reader's buffer
def test_a_byte_that_is_not_utf8_fails_naming_file_line_and_column(tmp_path, good_rows):
    rows = f"x,{Q},{A},3\n" * good_rows
    path = tmp_path / "m.csv"
    path.write_bytes(f"source,q,a,rating\n{rows}".encode() + b"caf\xe9,S #G,So#G,2\n")
    line = good_rows + 2
    with pytest.raises(MazeFormatError) as err:
        read_maze_csv(path)
    assert str(err.value) == (
        f"{path}:{line}: is not UTF-8 text (byte 0xe9 at column 4: invalid continuation byte): "
        "save the file as UTF-8"
    )
    path.write_bytes(b"\xff" + path.read_bytes())  # in the header
    with pytest.raises(MazeFormatError, match=f"^{path}:1: is not UTF-8 text \\(byte 0xff at c"):
        read_maze_csv(path)


def test_rating_check_can_be_switched_off_for_files_with_other_ratings(tmp_path):
    path = write(tmp_path, "source,q,a,rating\nx,S #G,So#G,150\n")
    with pytest.raises(MazeFormatError, match="check_rating=False"):
        read_maze_csv(path)
    assert read_maze_csv(path, check_rating=False).ratings.tolist() == [150]


def test_header_with_bom_and_crlf_lines_are_read(tmp_path):
    path = tmp_path / "m.csv"
    path.write_bytes(b"\xef\xbb\xbfsource,q,a,rating\r\nx,S #G,So#G,2\r\n")
    assert read_maze_csv(path).ratings.tolist() == [2]


def test_written_text_is_the_reference_format():
    mazes = Mazes(encode([Q]).numpy(), encode([A]).numpy(), np.array([2]), ("me",))
    assert format_maze_csv(mazes) == f"{','.join(HEADER)}\nme,{Q},{A},2\n"


@pytest.mark.skipif(not DATA.exists(), reason=f"no copy of the published files at {DATA}")
def test_published_files_read_and_follow_the_tie_rule():
    """The notes' unverified claim: BFS scanning Down, Left, Right, Up with first
    discoverers reproduces every published label."""
    for name in ("train.csv", "test.csv"):
        mazes = read_maze_csv(DATA / name, check_rating=False)
        assert mazes.size == 30 and len(mazes) == 1000
        x = torch.as_tensor(mazes.inputs).long()
        assert verify(x, torch.as_tensor(mazes.labels).long()).eq(0).all()
        ours, _ = label_mazes(mazes.inputs, 30)
        assert np.array_equal(ours, mazes.labels)
