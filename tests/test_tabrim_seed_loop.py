"""The seed loop of benchmarks/tabrim_gap.py and tabrim_knobs.py (benchmarks/_tabrim_seeds.py)
on made-up scores (no fitting): a rerun computes only what the seed files lack, a torn seed
file is recomputed rather than counted, a write is atomic, and a stopped-and-resumed run
writes what a fresh run writes."""

from __future__ import annotations

import json

import pytest
from benchmark_modules import load

import rimppl.files

SEEDS = 3


def _fake_knobs(calls):
    """tabrim_knobs' ``variants`` with made-up scores: seed s, variant v -> s + len(v) / 10."""

    def variants(table, seed):
        assert table == "table"
        return {
            v: (lambda v=v: calls.append((seed, v)) or seed + len(v) / 10) for v in ("x4", "ab")
        }

    return variants


def _fake_gap(calls):
    def one_seed(table, seed, copies, wanted):
        calls.extend((seed, v) for v in sorted(wanted))
        return {v: seed + len(v) / 10 for v in wanted}

    return one_seed


def _script(monkeypatch, name, calls):
    mod = load(name)
    monkeypatch.setattr(mod, "load", lambda source: ("table",))
    if name == "tabrim_knobs":
        monkeypatch.setattr(mod, "variants", _fake_knobs(calls))
    else:
        monkeypatch.setattr(mod, "one_seed", _fake_gap(calls))
    real = mod.table_md
    monkeypatch.setattr(
        mod, "table_md", lambda name, runs: f"seeds {sorted(runs)}\n" + real(name, runs)
    )
    return mod


def _argv(out, seeds=SEEDS):
    argv = ["--source", "suite:birthwt", "--seeds", str(seeds), "--out", str(out)]
    return argv if seeds else [*argv, "--from-results"]


def _scores(folder):
    """seed file -> its scores without the timing."""
    out = {}
    for f in sorted(folder.glob("seed-*.json")):
        out[f.name] = {k: v for k, v in json.loads(f.read_text()).items() if k != "seconds"}
    return out


@pytest.mark.parametrize("name", ["tabrim_knobs", "tabrim_gap"])
def test_resume_skips_finished_seeds_and_equals_a_fresh_run(tmp_path, monkeypatch, name):
    calls = []
    mod = _script(monkeypatch, name, calls)
    mod.main(_argv(tmp_path / "fresh"))
    fresh = calls[:]
    assert {s for s, _ in fresh} == set(range(SEEDS))
    calls.clear()
    mod.main(_argv(tmp_path / "split", seeds=1))  # stopped after seed 0
    mod.main(_argv(tmp_path / "split"))  # resumed
    assert sorted(calls) == sorted(fresh)  # seed 0 not computed twice
    calls.clear()
    mod.main(_argv(tmp_path / "split"))
    assert calls == []  # all done: nothing computed
    a, b = tmp_path / "fresh" / "birthwt", tmp_path / "split" / "birthwt"
    assert _scores(a) == _scores(b) and len(_scores(a)) == SEEDS
    table = (tmp_path / "fresh" / "TABLE-birthwt.md").read_text()
    assert (tmp_path / "split" / "TABLE-birthwt.md").read_text() == table


@pytest.mark.parametrize("name", ["tabrim_knobs", "tabrim_gap"])
def test_a_torn_seed_file_is_recomputed_not_counted(tmp_path, monkeypatch, capsys, name):
    calls = []
    mod = _script(monkeypatch, name, calls)
    mod.main(_argv(tmp_path / "fresh"))
    want = _scores(tmp_path / "fresh" / "birthwt")
    mod.main(_argv(tmp_path / "r"))
    seed1 = tmp_path / "r" / "birthwt" / "seed-001.json"
    text = seed1.read_text()
    seed1.write_text(text[: len(text) // 2])  # a write cut short
    capsys.readouterr()
    mod.main(_argv(tmp_path / "r", seeds=0))  # --from-results: the torn file is not counted
    out, err = capsys.readouterr()
    assert "seed-001.json: not a finished seed" in err and "not counted" in err
    assert "seeds [0, 2]" in out
    calls.clear()
    mod.main(_argv(tmp_path / "r"))
    assert "seed-001.json: not a finished seed" in capsys.readouterr().err
    assert {s for s, _ in calls} == {1}  # only the torn seed, all of its variants
    assert _scores(tmp_path / "r" / "birthwt") == want


def test_seed_files_are_written_atomically(tmp_path, monkeypatch):
    """A write that dies midway leaves no seed file, so the next run computes the seed."""
    calls = []
    mod = _script(monkeypatch, "tabrim_knobs", calls)

    def dies_midway(f, data):
        f.write(data[: len(data) // 2])
        raise KeyboardInterrupt

    monkeypatch.setattr(rimppl.files, "_write_all", dies_midway)
    with pytest.raises(KeyboardInterrupt):
        mod.main(_argv(tmp_path, seeds=1))
    assert list((tmp_path / "birthwt").iterdir()) == []  # no torn file, no temporary
