"""Tests of rimppl.tasks.sudoku against independent checks.

The oracles here import nothing from rimppl: a set-based validity check of rows, columns and
boxes, and the complete list of 288 4x4 grids built by plain enumeration, which gives exact
solution counts for any 4x4 puzzle.
"""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import numpy as np
import pytest
import torch

from rimppl.tasks import sudoku as sd

TDOKU = Path("/work/shared/data/tdoku-puzzles")
SPECS = [sd.SUDOKU_4, sd.SUDOKU_6, sd.SUDOKU_9]
SPEC_IDS = ["4x4", "6x6", "9x9"]


# ---------------------------------------------------------------- independent oracles


def brute_valid(grid, box_rows: int, box_cols: int) -> bool:
    """Every row, column and box holds each of 1..n once (plain Python sets)."""
    n = box_rows * box_cols
    g = [list(map(int, grid[r * n : (r + 1) * n])) for r in range(n)]
    want = set(range(1, n + 1))
    rows = all(set(row) == want for row in g)
    cols = all({g[r][c] for r in range(n)} == want for c in range(n))
    boxes = all(
        {g[r][c] for r in range(r0, r0 + box_rows) for c in range(c0, c0 + box_cols)} == want
        for r0 in range(0, n, box_rows)
        for c0 in range(0, n, box_cols)
    )
    return rows and cols and boxes


def brute_consistent(puzzle, solution) -> bool:
    return all(p == 0 or p == s for p, s in zip(puzzle.tolist(), solution.tolist(), strict=True))


def valid_rows(grids, spec) -> bool:
    return all(brute_valid(g, spec.box_rows, spec.box_cols) for g in np.asarray(grids))


def _all_4x4_grids() -> np.ndarray:
    """All 288 solved 4x4 grids, by choosing rows among the 24 permutations."""
    perms = list(itertools.permutations(range(1, 5)))
    found = []
    for rows in itertools.product(perms, repeat=4):
        flat = [d for row in rows for d in row]
        if brute_valid(flat, 2, 2):
            found.append(flat)
    return np.array(found, dtype=np.int8)


ALL_4X4 = _all_4x4_grids()


def brute_count_4x4(puzzle: np.ndarray) -> int:
    clues = puzzle != 0
    return int((ALL_4X4[:, clues] == puzzle[clues]).all(axis=1).sum())


def tdoku_file(name: str) -> Path:
    path = TDOKU / name
    if not path.exists():
        pytest.skip(f"tdoku puzzle file {path} is absent")
    return path


def test_oracle_has_all_4x4_grids():
    assert len(ALL_4X4) == 288  # the known number of 4x4 Sudoku grids


# ---------------------------------------------------------------- geometry


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_spec_units_and_peers_match_row_column_box_rules(spec):
    n, br, bc = spec.n, spec.box_rows, spec.box_cols
    assert spec.cells == n * n and spec.vocab_size == n + 2
    assert spec.bands * br == n and spec.stacks * bc == n
    units = spec.units
    assert units.shape == (3 * n, n)
    assert all(len(set(u.tolist())) == n for u in units)
    assert (np.bincount(units.ravel(), minlength=spec.cells) == 3).all()

    def rc(i):
        return divmod(i, n)

    for i in range(spec.cells):
        r, c = rc(i)
        want = {
            j
            for j in range(spec.cells)
            if j != i
            and (
                rc(j)[0] == r
                or rc(j)[1] == c
                or (rc(j)[0] // br, rc(j)[1] // bc) == (r // br, c // bc)
            )
        }
        assert set(spec.peers[i].tolist()) == want


def test_spec_rejects_unsupported_sizes():
    with pytest.raises(ValueError, match="positive int"):
        sd.SudokuSpec(0, 3)
    with pytest.raises(ValueError, match="n <= 9"):
        sd.SudokuSpec(4, 4)


# ---------------------------------------------------------------- parsing

GOOD = "4...3.......6..8..........1....5..9..8....6...7.2........1.27..5.3....4.9........"
GOOD_LINES_4X4 = ["12..34....4....3", "1...............", "................", "...4..3..2..1..."]


def test_parse_blanks_digits_and_round_trip():
    g = sd.parse_grid(GOOD)
    assert g.shape == (81,) and g.dtype == np.int8
    assert g[0] == 4 and g[1] == 0 and (g > 0).sum() == sum(ch != "." for ch in GOOD)
    assert sd.format_grid(g) == GOOD
    assert (sd.parse_grid(GOOD.replace(".", "0")) == g).all()
    assert (sd.parse_grid("  " + GOOD + "\r\n") == g).all()


def test_parse_wrong_length_names_expected_and_got():
    with pytest.raises(sd.SudokuFormatError, match="expected 81 characters.*got 80"):
        sd.parse_grid(GOOD[:80])
    with pytest.raises(ValueError, match="expected 16 characters for a 4x4 grid, got 81"):
        sd.parse_grid(GOOD, sd.SUDOKU_4)


def test_parse_bad_character_names_char_and_position():
    with pytest.raises(sd.SudokuFormatError, match=r"bad character 'x' at index 10 \(r2c2\)"):
        sd.parse_grid(GOOD[:10] + "x" + GOOD[11:])
    # Digits beyond n are bad characters for a small grid.
    with pytest.raises(sd.SudokuFormatError, match=r"bad character '5' at index 3 \(r1c4\)"):
        sd.parse_grid("...5............", sd.SUDOKU_4)


@pytest.mark.parametrize(
    "cells, unit",
    [((0, 8), "row 1"), ((2, 74), "column 3"), ((60, 80), "box 9")],
)
def test_parse_contradictory_clues_name_digit_and_unit(cells, unit):
    g = ["."] * 81
    for c in cells:
        g[c] = "5"
    a, b = (f"r{c // 9 + 1}c{c % 9 + 1}" for c in cells)
    msg = f"contradictory clues: digit 5 appears twice in {unit} \\({a} and {b}\\)"
    with pytest.raises(sd.SudokuFormatError, match=msg):
        sd.parse_grid("".join(g))


def test_parse_solution_requires_complete_valid_grid():
    sol = "1234341223414123"
    assert brute_valid(sd.parse_solution(sol, sd.SUDOKU_4), 2, 2)
    with pytest.raises(sd.SudokuFormatError, match="incomplete solution: 2 blank cells"):
        sd.parse_solution("12.434122341412.", sd.SUDOKU_4)
    with pytest.raises(sd.SudokuFormatError, match="invalid solution: digit 1 appears twice"):
        sd.parse_solution("1134341223414123", sd.SUDOKU_4)


def test_parse_batch_matches_parse_grid_and_locates_errors():
    texts = GOOD_LINES_4X4
    batch = sd.parse_batch(texts, sd.SUDOKU_4)
    assert batch.shape == (len(texts), 16)
    for row, text in zip(batch, texts, strict=True):
        assert (row == sd.parse_grid(text, sd.SUDOKU_4)).all()
    bad = texts[:3] + ["12é" + "." * 13] + texts[3:]
    with pytest.raises(sd.SudokuFormatError, match="entry 3: bad character 'é' at index 2"):
        sd.parse_batch(bad, sd.SUDOKU_4, locate=lambda i: f"entry {i}")
    with pytest.raises(sd.SudokuFormatError, match="grid 1: wrong length"):
        sd.parse_batch([texts[0], texts[0] + "."], sd.SUDOKU_4)
    with pytest.raises(sd.SudokuFormatError, match="grid 0: incomplete solution"):
        sd.parse_batch(texts[:1], sd.SUDOKU_4, solved=True)
    assert sd.parse_batch([], sd.SUDOKU_4).shape == (0, 16)


# ---------------------------------------------------------------- readers


def _write_csv(path: Path, rows, header=("source", "question", "answer", "rating")):
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\r\n")
        w.writerow(header)
        w.writerows(rows)


@pytest.fixture(scope="module")
def puzzles9():
    """Six 9x9 puzzles with unique solutions, made by the generator (45 blanks)."""
    return sd.make_puzzles(6, 45, rng=7, unique=True)


def test_read_sudoku_extreme_round_trip(tmp_path, puzzles9):
    p, s = puzzles9
    rows = [
        (f"src{i}", sd.format_grid(q).replace(".", "0" if i % 2 else "."), sd.format_grid(a), i)
        for i, (q, a) in enumerate(zip(p, s, strict=True))
    ]
    path = tmp_path / "train.csv"
    _write_csv(path, rows)
    data = sd.read_sudoku_extreme(path, chunk=4)  # two chunks
    assert len(data) == 6 and data.sources[2] == "src2"
    assert (data.questions == p).all() and (data.answers == s).all()
    assert data.ratings.tolist() == list(range(6))
    assert len(sd.read_sudoku_extreme(path, limit=2)) == 2


def test_read_sudoku_extreme_errors_name_the_line(tmp_path, puzzles9):
    p, s = (np.asarray([sd.format_grid(g) for g in x]) for x in puzzles9)
    good = [("a", p[0], s[0], 3), ("b", p[1], s[1], 5)]
    cases = [
        ([good[0], ("b", p[1], s[1])], "expected 4 fields, got 3"),
        ([good[0], ("b", p[1], s[1], "hard")], "rating must be an integer, got 'hard'"),
        ([good[0], ("b", p[1][:-1] + "x", s[1], 1)], "question: bad character 'x' at index 80"),
        ([good[0], ("b", p[1], s[1][:80], 1)], "answer: wrong length: expected 81"),
        ([good[0], ("b", p[1], s[0], 1)], "answer disagrees with the question at r"),
    ]
    for rows, msg in cases:
        path = tmp_path / "bad.csv"
        _write_csv(path, rows)
        with pytest.raises(sd.SudokuFormatError, match=f"bad.csv:3: .*{msg}"):
            sd.read_sudoku_extreme(path)
    _write_csv(tmp_path / "hdr.csv", good, header=("question", "answer"))
    with pytest.raises(sd.SudokuFormatError, match="hdr.csv:1: expected the header"):
        sd.read_sudoku_extreme(tmp_path / "hdr.csv")


def test_read_tdoku_skips_comments_blanks_and_crlf(tmp_path):
    path = tmp_path / "toy"
    path.write_bytes(
        b"# comment\r\n#\r\n\r\n12..34....4....3\r\n\n1...............\n# end\n................"
    )
    g = sd.read_tdoku(path, sd.SUDOKU_4)
    assert [sd.format_grid(x, sd.SUDOKU_4) for x in g] == GOOD_LINES_4X4[:3]
    assert len(sd.read_tdoku(path, sd.SUDOKU_4, limit=2)) == 2
    path.write_text("# c\n12..34....4....3\n11..............\n")
    with pytest.raises(sd.SudokuFormatError, match="toy:3: contradictory clues: digit 1"):
        sd.read_tdoku(path, sd.SUDOKU_4)
    path.write_text("12..34....4....3:1\n")
    with pytest.raises(sd.SudokuFormatError, match="read_tdoku_tests"):
        sd.read_tdoku(path, sd.SUDOKU_4)


@pytest.mark.parametrize(
    "name, count, unique, clues",
    [
        ("puzzles2_17_clue", 49158, 49158, (17, 17)),
        ("puzzles3_magictour_top1465", 1465, 1465, (17, 28)),
        ("puzzles5_forum_hardest_1905_11+", 48766, None, (20, 37)),
        ("puzzles7_serg_benchmark", 10000, 9994, None),
    ],
)
def test_tdoku_files_have_the_verified_counts(name, count, unique, clues):
    g = sd.read_tdoku(tdoku_file(name))
    assert g.shape == (count, 81)
    if unique is not None:
        assert len(np.unique(g, axis=0)) == unique
    n_clues = (g > 0).sum(axis=1)
    if clues is not None:
        assert (n_clues.min(), n_clues.max()) == clues


def test_tdoku_test_puzzles_reader_and_solver_agree_with_the_file():
    tests = sd.read_tdoku_tests(tdoku_file("test_puzzles"))
    assert len(tests) == 43
    assert tests.has_solution.sum() == (tests.num_solutions == 1).sum() > 0
    assert {0, 1}.issubset(set(tests.num_solutions.tolist())) and tests.num_solutions.max() > 100
    for puzzle, k, given, has in zip(
        tests.puzzles, tests.num_solutions, tests.solutions, tests.has_solution, strict=True
    ):
        assert sd.count_solutions(puzzle, limit=int(k) + 1) == k
        if has:
            found = sd.solve_unique(puzzle)
            assert (found == given).all()
            assert brute_valid(found, 3, 3) and brute_consistent(puzzle, found)


def test_read_tdoku_tests_rejects_bad_lines(tmp_path):
    path = tmp_path / "t"
    for text, msg in [
        ("12..34....4....3:x\n", "num_solutions must be a non-negative integer"),
        ("12..34....4....3:2:1234341223414123\n", "a solution is given but num_solutions is 2"),
        ("12..34....4....3:1:1234341221434321\n", "answer disagrees with the question at r4c4"),
        ("12..34....4....3\n", r"expected puzzle:num_solutions\[:solution\]"),
    ]:
        path.write_text("12..34....4....3:1:1234341223414123\n" + text)
        with pytest.raises(sd.SudokuFormatError, match=f"t:2: .*{msg}"):
            sd.read_tdoku_tests(path, sd.SUDOKU_4)


# ---------------------------------------------------------------- solver


def test_solver_counts_match_enumeration_on_4x4():
    rng = np.random.default_rng(0)
    for _ in range(150):
        grid = ALL_4X4[rng.integers(len(ALL_4X4))].copy()
        blanks = rng.integers(0, 17)
        grid[rng.permutation(16)[:blanks]] = 0
        want = brute_count_4x4(grid)
        assert sd.count_solutions(grid, sd.SUDOKU_4, limit=1000) == want
        found = sd.find_solutions(grid, sd.SUDOKU_4, limit=1000)
        matches = ALL_4X4[(ALL_4X4[:, grid != 0] == grid[grid != 0]).all(axis=1)]
        assert {f.tobytes() for f in found} == {m.tobytes() for m in matches}
    assert sd.count_solutions(np.zeros(16, np.int8), sd.SUDOKU_4, limit=1000) == 288


def test_solver_limit_caps_the_count():
    assert sd.count_solutions("." * 81, limit=5) == 5
    assert sd.count_solutions("." * 81) == 2


def test_solve_unique_errors_are_clear():
    with pytest.raises(sd.MultipleSolutionsError, match="several solutions"):
        sd.solve_unique("12..............", sd.SUDOKU_4)
    # No two clues clash, yet r1c3 and r1c4 must both be 4: the 3 at r2c4 blocks 3 in box 2.
    no_sol = sd.parse_grid("12.....3........", sd.SUDOKU_4)
    assert brute_count_4x4(no_sol) == 0
    with pytest.raises(sd.NoSolutionError, match="no solution"):
        sd.solve_unique(no_sol, sd.SUDOKU_4)
    clash = np.zeros(16, np.int8)
    clash[[0, 1]] = 2  # equal clues in a row, given as an array so parsing cannot catch it
    assert sd.count_solutions(clash, sd.SUDOKU_4) == 0
    with pytest.raises(ValueError, match="16 integer digits in 0..4"):
        sd.count_solutions(np.full(16, 7), sd.SUDOKU_4)
    with pytest.raises(ValueError, match="dtype float64"):
        sd.count_solutions(np.zeros(16), sd.SUDOKU_4)


def test_label_puzzles_solves_hard_puzzles_validly():
    puzzles = sd.read_tdoku(tdoku_file("puzzles3_magictour_top1465"), limit=25)
    sols = sd.label_puzzles(puzzles, progress=False)
    assert sols.shape == (25, 81)
    for p, s in zip(puzzles, sols, strict=True):
        assert brute_valid(s, 3, 3) and brute_consistent(p, s)
    with pytest.raises(sd.MultipleSolutionsError, match="puzzle 1: "):
        sd.label_puzzles([puzzles[0], "." * 81], progress=False)


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_solver_on_generated_unique_puzzles(spec):
    p, s = sd.make_puzzles(4, spec.cells // 2, rng=3, spec=spec, unique=True)
    for puzzle, sol in zip(p, s, strict=True):
        assert (sd.solve_unique(puzzle, spec) == sol).all()


# ---------------------------------------------------------------- generators


@pytest.mark.parametrize("method", ["search", "pattern"])
@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_random_solutions_are_valid_varied_and_seeded(spec, method):
    g = sd.random_solutions(12, 5, spec, method=method)
    assert g.shape == (12, spec.cells) and g.dtype == np.int8
    assert valid_rows(g, spec)
    assert len({row.tobytes() for row in g}) > 6  # varied, not one grid repeated
    assert (sd.random_solutions(12, 5, spec, method=method) == g).all()
    assert not (sd.random_solutions(12, 6, spec, method=method) == g).all()


def test_random_solutions_rejects_unknown_method():
    with pytest.raises(ValueError, match="unknown method 'magic'"):
        sd.random_solutions(1, 0, method="magic")


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_make_puzzles_blanks_exactly_the_stated_number(spec):
    p, s = sd.make_puzzles(20, spec.cells - 3, rng=1, spec=spec)
    assert ((p == 0).sum(axis=1) == spec.cells - 3).all()
    assert all(brute_consistent(a, b) for a, b in zip(p, s, strict=True))
    assert valid_rows(s, spec)
    p2, s2 = sd.make_puzzles(20, spec.cells - 3, rng=1, spec=spec)
    assert (p == p2).all() and (s == s2).all()


def test_make_puzzle_unique_keeps_a_unique_solution_by_enumeration():
    rng = np.random.default_rng(11)
    for grid in ALL_4X4[rng.permutation(288)[:40]]:
        p = sd.make_puzzle(grid, 16, rng, sd.SUDOKU_4, unique=True)
        assert brute_count_4x4(p) == 1 and brute_consistent(p, grid)
        # Asked for more blanks than possible, it stops at a minimal puzzle: every clue left
        # is needed (4x4 puzzles need at least 4 clues).
        assert (p > 0).sum() >= 4
        for cell in np.flatnonzero(p):
            fewer = p.copy()
            fewer[cell] = 0
            assert brute_count_4x4(fewer) > 1
        half = sd.make_puzzle(grid, 6, rng, sd.SUDOKU_4, unique=True)
        assert (half == 0).sum() == 6 and brute_count_4x4(half) == 1


def test_make_puzzle_unique_9x9_and_seed(puzzles9):
    p, s = puzzles9
    assert ((p == 0).sum(axis=1) == 45).all()
    for puzzle in p:
        assert sd.count_solutions(puzzle) == 1
    p2, _ = sd.make_puzzles(6, 45, rng=7, unique=True)
    assert (p == p2).all()
    with pytest.raises(ValueError, match="num_blanks must be in 0..81"):
        sd.make_puzzle(s[0], 82)


# ---------------------------------------------------------------- tokens


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_encode_decode_round_trip(spec):
    p, _ = sd.make_puzzles(5, spec.cells // 2, rng=2, spec=spec)
    tokens = sd.encode(p, spec)
    assert tokens.dtype == torch.int64 and tokens.shape == (5, spec.cells)
    assert torch.equal(tokens, torch.from_numpy(p.astype(np.int64)) + 1)
    assert tokens.min() >= sd.BLANK and tokens.max() < spec.vocab_size
    assert (sd.decode(tokens, spec) == p).all()
    strings = sd.decode(tokens, spec, as_strings=True)
    assert torch.equal(sd.encode(strings, spec), tokens)


def test_reference_9x9_tokens_and_errors():
    t = sd.encode(GOOD)
    assert sd.SUDOKU_9.vocab_size == 11 and t.shape == (1, 81)
    assert t[0, 0] == 5 and t[0, 1] == 1  # digit 4 -> 5, blank -> 1
    pad = t.clone()
    pad[0, 0] = sd.PAD
    assert sd.decode(pad)[0, 0] == 0  # PAD reads as a blank
    with pytest.raises(ValueError, match="tokens must be in 0..10"):
        sd.decode(t + 5)
    with pytest.raises(ValueError, match="digits must be in 0..4"):
        sd.encode(np.full((1, 16), 5), sd.SUDOKU_4)


# ---------------------------------------------------------------- augmentations

AUGMENTATIONS = {
    "digits": sd.permute_digits,
    "bands": sd.shuffle_bands,
    "rows": sd.shuffle_rows_within_bands,
    "stacks": sd.shuffle_stacks,
    "columns": sd.shuffle_columns_within_stacks,
    "transpose": sd.transpose,
    "all": sd.augment,
}


def _batch(spec, size=32):
    """size puzzles (half blank) with solutions; row 0 repeated so rows can be compared."""
    p, s = sd.make_puzzles(size, spec.cells // 2, rng=4, spec=spec, method="pattern")
    p[: size // 2], s[: size // 2] = p[0], s[0]
    return p, s


@pytest.mark.parametrize(
    "spec, name",
    [
        pytest.param(spec, name, id=f"{sid}-{name}")
        for spec, sid in zip(SPECS, SPEC_IDS, strict=True)
        for name in AUGMENTATIONS
        # transpose is no symmetry of 2x3 boxes; its refusal is tested below
        if not (name == "transpose" and spec.box_rows != spec.box_cols)
    ],
)
def test_augmentation_maps_valid_to_valid_and_keeps_clues(spec, name):
    fn = AUGMENTATIONS[name]
    p, s = _batch(spec)
    ap, as_ = fn(p, s, 0, spec)
    assert ap.shape == p.shape and ap.dtype == p.dtype
    assert valid_rows(as_, spec)
    assert all(brute_consistent(a, b) for a, b in zip(ap, as_, strict=True))
    assert ((ap == 0).sum(1) == (p == 0).sum(1)).all()
    assert not (as_ == s).all(axis=1).all()  # it changed something
    # Independent across rows: the 16 identical input rows do not all come out the same.
    assert len({row.tobytes() for row in as_[:16]}) > 1
    bp, bs = fn(p, s, 0, spec)
    assert (ap == bp).all() and (as_ == bs).all()  # deterministic under a seed
    cp, _ = fn(p, s, 1, spec)
    assert not (cp == ap).all()


def _line_ids(spec, axis: int) -> np.ndarray:
    """A (64, C) batch whose cells hold their row (axis 0) or column (axis 1) number."""
    r, c = np.divmod(np.arange(spec.cells), spec.n)
    return np.broadcast_to((r, c)[axis], (64, spec.cells)).copy()


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_line_shuffles_move_whole_lines_within_their_groups(spec):
    n, br, bc = spec.n, spec.box_rows, spec.box_cols
    rows = _line_ids(spec, 0)
    cols = _line_ids(spec, 1)
    for fn, ids, size, keep_order in [
        (sd.shuffle_bands, rows, br, True),
        (sd.shuffle_rows_within_bands, rows, br, False),
        (sd.shuffle_stacks, cols, bc, True),
        (sd.shuffle_columns_within_stacks, cols, bc, False),
    ]:
        out = fn(ids, None, 0, spec)[0].reshape(64, n, n)
        if ids is cols:
            out = out.transpose(0, 2, 1)
        src = out[:, :, 0]  # (64, n): source line of each output line
        assert (out == src[:, :, None]).all()  # whole lines move
        assert all(sorted(row.tolist()) == list(range(n)) for row in src)
        groups = src.reshape(64, n // size, size)
        if keep_order:  # group shuffles keep the lines' order inside a group
            assert (np.diff(groups, axis=-1) == 1).all()
            assert len({tuple(g[:, 0]) for g in groups}) > 1
        else:  # within-group shuffles never leave the group
            assert (groups // size == np.arange(n // size)[:, None]).all()
            assert len({g.tobytes() for g in groups}) > 1


def test_transpose_is_identity_or_transpose_and_refuses_non_square_boxes():
    spec = sd.SUDOKU_9
    ids = np.broadcast_to(np.arange(81), (200, 81))
    out = sd.transpose(ids, None, 0, spec)[0]
    flipped = (out == np.arange(81).reshape(9, 9).T.ravel()).all(1)
    same = (out == np.arange(81)).all(1)
    assert (flipped ^ same).all() and 60 < flipped.sum() < 140  # p = 0.5
    assert (sd.transpose(ids, None, 0, spec, p=1.0)[0] == out[flipped][0]).all()
    with pytest.raises(ValueError, match="not a symmetry of 2x3 boxes"):
        sd.transpose(ids[:, :36], None, 0, sd.SUDOKU_6)
    # augment leaves transpose out for 2x3 boxes instead of producing 3x2-box grids.
    six = np.broadcast_to(np.arange(36), (50, 36))
    off = dict(digits=False, bands=False, rows=False, stacks=False, columns=False)
    assert (sd.augment(six, None, 0, sd.SUDOKU_6, **off)[0] == six).all()


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_digit_permutation_is_a_per_row_bijection_shared_with_the_solution(spec):
    p, s = _batch(spec)
    ap, as_ = sd.permute_digits(p, s, 3, spec)
    assert ((ap == 0) == (p == 0)).all()  # geometry untouched
    for row in range(len(p)):
        mapping = dict(zip(s[row].tolist(), as_[row].tolist(), strict=True))
        assert sorted(mapping) == sorted(mapping.values()) == list(range(1, spec.n + 1))
        clue = p[row] > 0
        assert [mapping[d] for d in p[row][clue].tolist()] == ap[row][clue].tolist()


def test_augmentation_rejects_mismatched_shapes():
    p, s = _batch(sd.SUDOKU_4)
    with pytest.raises(ValueError, match="same shape as puzzles"):
        sd.augment(p, s[:3], 0, sd.SUDOKU_4)
    with pytest.raises(ValueError, match=r"shape \(B, 81\)"):
        sd.augment(p, s, 0)


# ---------------------------------------------------------------- metrics


def test_accuracies_against_hand_counts():
    labels = torch.tensor([[2, 3, 4, 5], [5, 4, 3, 2], [2, 2, 2, 2]])
    inputs = torch.tensor([[2, 1, 1, 5], [1, 1, 1, 1], [2, 2, 2, 1]])
    pred = torch.tensor([[2, 3, 4, 5], [5, 4, 0, 2], [2, 2, 2, 3]])
    assert sd.exact_match_accuracy(pred, labels).item() == pytest.approx(1 / 3)
    # blank cells: row 0 two (both right), row 1 four (three right), row 2 one (wrong)
    assert sd.blank_cell_accuracy(pred, labels, inputs).item() == pytest.approx(5 / 7)
    logits = torch.nn.functional.one_hot(pred, 11).float()  # (B, C, V) argmax -> pred
    assert sd.exact_match_accuracy(logits, labels).item() == pytest.approx(1 / 3)
    assert torch.isnan(sd.blank_cell_accuracy(labels, labels, labels))
    with pytest.raises(ValueError, match="token tensors"):
        sd.exact_match_accuracy(pred[:, :3], labels)


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
def test_valid_solutions_agrees_with_brute_force(spec):
    p, s = sd.make_puzzles(64, spec.cells // 2, rng=8, spec=spec)
    rng = np.random.default_rng(0)
    pred = s.copy()
    for row in range(1, 64):  # corrupt most rows in one of three ways
        kind = row % 4
        i, j = rng.choice(spec.cells, 2, replace=False)
        if kind == 1:
            pred[row, [i, j]] = pred[row, [j, i]]  # swap two cells
        elif kind == 2:
            pred[row, i] = 0  # leave a blank
        elif kind == 3:
            pred[row, i] = pred[row, i] % spec.n + 1  # change one digit
    want = [
        brute_valid(g, spec.box_rows, spec.box_cols) and brute_consistent(q, g)
        for q, g in zip(p, pred, strict=True)
    ]
    got = sd.valid_solutions(sd.encode(pred, spec), sd.encode(p, spec), spec)
    assert got.tolist() == want and 16 <= sum(want) < 64
    # A valid grid that ignores a clue is not a solution of that puzzle.
    other = sd.encode(sd.random_solutions(1, 9, spec), spec)
    clue_rows = sd.encode(p[:1], spec)
    assert sd.valid_solutions(other, None, spec).item()
    assert sd.valid_solutions(other, clue_rows, spec).item() == brute_consistent(
        p[0], sd.decode(other, spec)[0]
    )
    # A Latin square (every row and column a permutation) whose boxes repeat digits.
    r, c = np.divmod(np.arange(spec.cells), spec.n)
    latin = (r + c) % spec.n + 1
    assert not brute_valid(latin, spec.box_rows, spec.box_cols)
    assert not sd.valid_solutions(sd.encode(latin, spec), None, spec).item()
    padded = sd.encode(s[:1], spec)
    padded[0, 0] = sd.PAD
    assert not sd.valid_solutions(padded, None, spec).item()
