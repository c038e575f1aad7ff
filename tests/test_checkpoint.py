"""Checkpoints: exact round trips, optimizer resumption, no pickle, atomic writes, RNG states."""

from __future__ import annotations

import json
import os
import pickle
import random
import signal
import subprocess
import sys
import textwrap
import time
from collections import OrderedDict
from dataclasses import replace

import numpy as np
import pytest
import safetensors
import safetensors.torch
import torch

from rimppl import checkpoint, files
from rimppl.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from rimppl.training.optim import AdamATan2


def assert_same(a, b, where="/"):
    """Equal values AND equal types all the way down (tensors: dtype, shape, bits)."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert torch.equal(a, b) or (a.is_floating_point() and torch.equal(a.isnan(), b.isnan()))
    elif isinstance(a, dict):
        assert list(a.keys()) == list(b.keys()), where
        for k in a:
            assert type(k) is type(list(b.keys())[list(a.keys()).index(k)]), f"{where}{k!r}"
            assert_same(a[k], b[k], f"{where}{k!r}/")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}{i}/")
    else:
        assert a == b, where


def small_net():
    return torch.nn.Sequential(
        torch.nn.Linear(4, 8), torch.nn.BatchNorm1d(8), torch.nn.ReLU(), torch.nn.Linear(8, 2)
    )


def train(net, opt, steps, seed):
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        x, y = torch.randn(16, 4, generator=gen), torch.randn(16, 2, generator=gen)
        opt.zero_grad()
        torch.nn.functional.mse_loss(net(x), y).backward()
        opt.step()


@pytest.fixture
def path(tmp_path):
    return tmp_path / "ckpt.safetensors"


def test_nested_state_round_trips_with_exact_types(path):
    net = small_net()
    adamw = torch.optim.AdamW(net.parameters(), lr=1e-2)
    train(net, adamw, 3, seed=1)
    base = torch.arange(12.0).reshape(3, 4)
    tied = torch.randn(3)
    state = {
        "model": net.state_dict(),  # an OrderedDict with _metadata; int64 num_batches_tracked
        "optim": adamw.state_dict(),  # int keys, tuples (betas), None, bools
        "bf16": torch.randn(5, dtype=torch.bfloat16),
        "ints": torch.tensor([-(2**40), 3], dtype=torch.int64),
        "mask": torch.tensor([True, False]),
        "bytes": torch.tensor([0, 255], dtype=torch.uint8),
        "scalar": torch.tensor(2.5, dtype=torch.float64),
        "empty": torch.zeros(0, 3),
        "transposed": base.t(),  # non-contiguous
        "row": base[1],  # shares memory with `transposed`
        "tied": [tied, tied],  # one object twice
        "nan": torch.tensor([float("nan"), 1.0]),
        "tuple": (1, 2.0, "three", None, (True,)),
        "int_keys": {0: "a", 7: [None, False], "7": "a string key"},
        "nested": [{"x": [1, [2, [3]]]}, ()],
        "size": torch.Size([2, 3]),
        "float": 0.1,
        "big": 2**70,
        "unicode": "ß∑",
    }
    save_checkpoint(path, state, meta={"step": 3, "config": {"lr": 1e-2}})
    loaded, meta = load_checkpoint(path)
    assert_same(state, loaded)
    assert meta == {"step": 3, "config": {"lr": 1e-2}}
    assert loaded["model"]._metadata == state["model"]._metadata
    assert loaded["tied"][0] is loaded["tied"][1]  # tied weights stay tied
    assert loaded["transposed"].is_contiguous()
    net2 = small_net()
    net2.load_state_dict(loaded["model"])


@pytest.mark.parametrize(
    "make_opt",
    [
        lambda ps: torch.optim.AdamW(ps, lr=1e-2, weight_decay=0.1),
        lambda ps: AdamATan2(ps, lr=1e-2, weight_decay=0.1),
    ],
    ids=["AdamW", "AdamATan2"],
)
def test_resumed_optimizer_continues_bit_identically(path, make_opt):
    torch.manual_seed(0)
    net = small_net()
    opt = make_opt(net.parameters())
    train(net, opt, 3, seed=1)
    save_checkpoint(path, {"model": net.state_dict(), "optim": opt.state_dict()})
    train(net, opt, 4, seed=2)  # the uninterrupted run

    state, _ = load_checkpoint(path)
    resumed = small_net()
    resumed.load_state_dict(state["model"])
    opt2 = make_opt(resumed.parameters())
    opt2.load_state_dict(state["optim"])
    train(resumed, opt2, 4, seed=2)
    for a, b in zip(net.state_dict().values(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_file_is_plain_safetensors_with_json_header(path):
    w = torch.randn(3, 2)
    save_checkpoint(path, {"model": {"w": w}, "step": 4}, meta={"run": "x"})
    flat = safetensors.torch.load_file(path)
    assert list(flat) == ["model/w"] and torch.equal(flat["model/w"], w)
    with safetensors.safe_open(path, framework="pt") as f:
        assert f.metadata()["rimppl.meta"] == '{"run": "x"}'


def test_loading_never_unpickles(path, monkeypatch):
    net = small_net()
    save_checkpoint(path, {"model": net.state_dict()})

    def refuse(*args, **kwargs):
        raise AssertionError("pickle was used")

    for name in ("loads", "load", "Unpickler"):
        monkeypatch.setattr(pickle, name, refuse)
    monkeypatch.setattr(torch, "load", refuse)
    state, _ = load_checkpoint(path)
    assert torch.equal(state["model"]["0.weight"], net[0].weight)


def test_plain_safetensors_file_loads_flat(path):
    safetensors.torch.save_file({"a": torch.ones(2)}, path)
    state, meta = load_checkpoint(path)
    assert list(state) == ["a"] and meta == {}


def test_unsupported_values_fail_before_writing(path):
    with pytest.raises(TypeError, match=r"ndarray at opt/x"):
        save_checkpoint(path, {"opt": {"x": np.zeros(2)}})
    with pytest.raises(TypeError, match="sparse_coo tensor at g"):
        save_checkpoint(path, {"g": torch.eye(2).to_sparse()})
    with pytest.raises(TypeError, match="meta must be JSON"):
        save_checkpoint(path, {}, meta={"f": object()})
    assert not path.exists()


def _crash_halfway(f, data):
    f.write(data[: len(data) // 2])
    raise OSError("simulated crash mid-write")


@pytest.mark.parametrize("where", ["write", "replace"])
def test_failed_write_leaves_previous_checkpoint(path, monkeypatch, where):
    save_checkpoint(path, {"w": torch.zeros(1000), "step": 1})
    before = path.read_bytes()
    if where == "write":
        monkeypatch.setattr(files, "_write_all", _crash_halfway)
    else:

        def crash_replace(src, dst):
            raise OSError("simulated crash before rename")

        monkeypatch.setattr(checkpoint.os, "replace", crash_replace)
    with pytest.raises(OSError, match="simulated"):
        save_checkpoint(path, {"w": torch.ones(1000), "step": 2})
    assert path.read_bytes() == before
    assert load_checkpoint(path)[0]["step"] == 1
    assert os.listdir(path.parent) == [path.name]  # no temporary left behind


_WRITER = textwrap.dedent(
    """
    import sys, torch
    from rimppl.checkpoint import save_checkpoint
    path, i = sys.argv[1], 0
    big = torch.empty(4_000_000)  # 16 MB per checkpoint
    while True:
        i += 1
        save_checkpoint(path, {"w": big.fill_(i), "i": i}, meta={"i": i})
        print(i, flush=True)
    """
)


def test_sigkill_mid_write_never_tears_the_checkpoint(path):
    """Kill a process that rewrites a 16 MB checkpoint in a loop; the file must always load."""
    killed_mid_write = 0
    for _ in range(2):
        proc = subprocess.Popen(
            [sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True
        )
        try:
            written = int(proc.stdout.readline())  # at least one checkpoint is complete
            end = time.monotonic() + 0.2
            while time.monotonic() < end:  # concurrent readers see whole files only
                state, meta = load_checkpoint(path)
                assert state["w"].eq(state["i"]).all() and meta["i"] == state["i"]
            end = time.monotonic() + 10
            while not _temporaries(path) and time.monotonic() < end:
                pass  # wait until a write is in flight, then kill it there
            before = set(_temporaries(path))
        finally:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
        killed_mid_write += bool(before & set(_temporaries(path)))  # its temp file survived
        state, meta = load_checkpoint(path)
        assert meta["i"] == state["i"] >= written and state["w"].eq(state["i"]).all()
    assert killed_mid_write > 0  # the kill really landed inside a write


def _temporaries(path):
    return [n for n in os.listdir(path.parent) if n.startswith(f".{path.name}.")]


def test_rng_state_reproduces_all_streams(path):
    def draw():
        # gauss first: it returns python's cached second gaussian, part of the state
        return torch.randn(4), np.random.randn(5), [random.gauss(0, 1), random.random()]  # noqa: NPY002

    torch.manual_seed(3)
    np.random.seed(3)  # noqa: NPY002 (the global generators are what rng_state captures)
    np.random.randn(1)  # noqa: NPY002 (leaves a cached gaussian in numpy's state)
    random.seed(3)
    random.gauss(0, 1)  # and in python's
    save_checkpoint(path, {"rng": rng_state()})
    expected = draw()
    draw()  # move every stream on
    set_rng_state(load_checkpoint(path)[0]["rng"])
    got = draw()
    assert torch.equal(got[0], expected[0])
    assert np.array_equal(got[1], expected[1])
    assert got[2] == expected[2]


def test_ordered_dict_and_dict_stay_distinct(path):
    state = {"o": OrderedDict(a=1), "d": {"a": 1}}
    save_checkpoint(path, state)
    loaded, _ = load_checkpoint(path)
    assert type(loaded["o"]) is OrderedDict and type(loaded["d"]) is dict


# --- training checkpoints: the format rimppl train writes (rimppl.training.trained) ----------


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    from dataclasses import replace

    from rimppl.training.presets import PRESETS
    from rimppl.training.trainer import Trainer

    out = tmp_path_factory.mktemp("trained")
    cfg = replace(PRESETS.build("tiny"), train_steps=1, eval_every=0, progress=False)
    Trainer(cfg, out).fit()
    return out / "checkpoint.safetensors"


def _eval_fails(capsys, ckpt, *needles):
    from rimppl.cli import main

    capsys.readouterr()
    assert main(["eval", "--checkpoint", str(ckpt), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)


def test_metadata_that_disagrees_with_the_state_is_refused_in_one_line(trained_run, tmp_path,
                                                                       capsys):  # fmt: skip
    state, meta = load_checkpoint(trained_run)
    assert meta["task"] == "sudoku" and json.loads(state["config"])["task"] == "sudoku"
    # The config says maze, the metadata sudoku: same header fields a splice would leave.
    config = {**json.loads(state["config"]), "task": "maze", "task_options": {}}
    spliced = tmp_path / "spliced.safetensors"
    save_checkpoint(spliced, {**state, "config": json.dumps(config)}, meta)
    _eval_fails(capsys, spliced, "metadata says task 'sudoku'", "config says 'maze'")
    future = tmp_path / "future.safetensors"
    save_checkpoint(future, state, {**meta, "format": "rimppl-train-9"})
    _eval_fails(capsys, future, "metadata format 'rimppl-train-9'", "rimppl-train-2")
    program = tmp_path / "program.safetensors"
    save_checkpoint(program, state, {**meta, "program": "hrm"})
    _eval_fails(capsys, program, "metadata says program 'hrm'")


def test_a_version_1_checkpoint_still_loads_with_its_task_options(trained_run, tmp_path):
    from rimppl.training.trained import load_trained

    state, meta = load_checkpoint(trained_run)
    new = json.loads(state["config"])
    # rimppl-train-1: the Sudoku options at the top level, and the interpreter key.
    old = {k: v for k, v in new.items() if k != "task_options"}
    old.update(new["task_options"], interpreter="unroll")
    v1 = tmp_path / "v1.safetensors"
    save_checkpoint(v1, {**state, "format": "rimppl-train-1", "config": json.dumps(old)},
                    {**meta, "format": "rimppl-train-1"})  # fmt: skip
    a, b = load_trained(trained_run), load_trained(v1)
    # the Sudoku options move under task_options, and a run from before the held-out rule
    # keeps the stream and split it had (holdout=1); everything else is the same config
    before = {**a.config.task_options, "holdout": 1}
    assert b.config == replace(a.config, task_options=before)
    assert b.task.options_dict() == {**a.task.options_dict(), "holdout": 1}
    for kind in ("ema", "raw"):
        wa, wb = a.reasoner(kind).state_dict(), b.reasoner(kind).state_dict()
        assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def test_resume_reads_its_checkpoint_once(trained_run, tmp_path, monkeypatch):
    from rimppl.cli import main

    calls = []
    real = checkpoint.load_checkpoint
    monkeypatch.setattr(
        checkpoint, "load_checkpoint", lambda *a, **k: calls.append(a) or real(*a, **k)
    )
    run = tmp_path / "run"
    run.mkdir()
    ckpt = run / "checkpoint.safetensors"
    ckpt.write_bytes(trained_run.read_bytes())
    (run / "config.json").write_bytes((trained_run.parent / "config.json").read_bytes())
    assert main(["train", "--resume", str(ckpt), "--set", "train_steps=2"]) == 0
    assert len([c for c in calls if str(c[0]) == str(ckpt)]) == 1


def _flip_payload_byte(src, dst, back: int = 3):
    """``src`` copied to ``dst`` with one bit flipped ``back`` bytes before the end (the tensor
    payload: safetensors writes it after the header)."""
    data = bytearray(src.read_bytes())
    assert len(data) - back >= 8 + int.from_bytes(data[:8], "little")  # inside the payload
    data[-back] ^= 0x10
    dst.write_bytes(bytes(data))


def test_a_flipped_byte_in_the_tensors_is_refused_naming_the_file(path, tmp_path):
    net = small_net()
    save_checkpoint(path, {"model": net.state_dict(), "step": 3}, meta={"run": "x"})
    bad = tmp_path / "bad.safetensors"
    _flip_payload_byte(path, bad)
    safetensors.torch.load(bad.read_bytes())  # safetensors alone loads it: no checksum there
    with pytest.raises(checkpoint.CorruptCheckpointError) as err:
        load_checkpoint(bad)
    assert str(err.value) == f"{bad}: checksum mismatch: the file is corrupt; retrain or restore it"
    state, meta = load_checkpoint(path)  # the untouched file still loads, exactly
    assert_same(state["model"], net.state_dict()) and meta == {"run": "x"}


def test_a_checkpoint_without_a_checksum_still_loads(path):
    """A file as save_checkpoint wrote it before the checksum: the rimppl header, no sha256."""
    save_checkpoint(path, {"model": {"w": torch.arange(6.0)}, "step": 2}, meta={"a": 1})
    with safetensors.safe_open(path, framework="pt") as f:
        header = f.metadata()
    assert len(header.pop("rimppl.sha256/2")) == 64
    old = path.with_name("old.safetensors")
    old.write_bytes(safetensors.torch.save({"model/w": torch.arange(6.0)}, metadata=header))
    state, meta = load_checkpoint(old)
    assert_same(state, {"model": {"w": torch.arange(6.0)}, "step": 2}) and meta == {"a": 1}


def test_a_corrupt_training_checkpoint_is_one_line(trained_run, tmp_path, capsys):
    bad = tmp_path / "checkpoint.safetensors"
    _flip_payload_byte(trained_run, bad, back=100)
    _eval_fails(capsys, bad, f"{bad}: checksum mismatch: the file is corrupt; retrain or restore")


def _flip_header_byte(src, dst, inside: bytes, at: bytes, bit: int):
    """``src`` copied to ``dst`` with ``bit`` flipped in the first byte of ``at`` that follows
    ``inside``, both in the safetensors header (where the rimppl metadata strings sit)."""
    data = bytearray(src.read_bytes())
    n = int.from_bytes(data[:8], "little")
    i = data.index(at, data.index(inside, 8, 8 + n), 8 + n)
    data[i] ^= bit
    dst.write_bytes(bytes(data))
    return dst


def test_a_flipped_byte_in_the_header_metadata_is_refused(path, tmp_path):
    """The digest covers the header's state and meta JSON and the tensor index, not only the
    payload: each flip below still parses (safetensors and JSON alike), so only it stops them."""
    w = torch.arange(6.0)
    save_checkpoint(path, {"model": {"w": w}, "step": 17}, meta={"config": {"lr": 0.25}})
    flips = {  # (after what, which byte, its bit): lr 0.25 -> 0.75, step 17 -> 57, F32 -> I32
        "meta": (b"rimppl.meta", b"25", 0x05),
        "state": (b"rimppl.state", b"17", 0x04),
        "dtype": (b'"dtype"', b"F32", 0x0F),
    }
    expected = "checksum mismatch: the file is corrupt; retrain or restore it"
    for name, (inside, at, bit) in flips.items():
        bad = _flip_header_byte(path, tmp_path / f"{name}.safetensors", inside, at, bit)
        safetensors.torch.load(bad.read_bytes())  # still a readable safetensors file
        with pytest.raises(checkpoint.CorruptCheckpointError) as err:
            load_checkpoint(bad)
        assert str(err.value) == f"{bad}: {expected}", name
    # read_meta reads the header only and does not verify (its docstring says so)
    assert checkpoint.read_meta(tmp_path / "meta.safetensors") == {"config": {"lr": 0.75}}
    state, meta = load_checkpoint(path)
    assert_same(state, {"model": {"w": w}, "step": 17}) and meta == {"config": {"lr": 0.25}}


def test_a_flipped_digest_key_is_refused_not_skipped(path, tmp_path):
    """``rimppl.sha256/2`` flipped into ``/3`` would otherwise load as a file with no digest."""
    save_checkpoint(path, {"step": 1, "w": torch.ones(2)}, meta={"a": 1})
    bad = _flip_header_byte(path, tmp_path / "key.safetensors", b"rimppl.sha256/", b"2", 0x01)
    with pytest.raises(checkpoint.CorruptCheckpointError, match=r"unknown header entries \['rim"):
        load_checkpoint(bad)


def test_a_checkpoint_with_the_payload_only_checksum_still_loads_and_is_checked(path, tmp_path):
    """A file as save_checkpoint wrote it with the first digest: ``rimppl.sha256``, the SHA-256
    of the payload alone (the bytes after the header)."""
    import hashlib

    w = torch.arange(6.0)
    save_checkpoint(path, {"model": {"w": w}, "step": 2}, meta={"a": 1})
    with safetensors.safe_open(path, framework="pt") as f:
        header = f.metadata()
    del header["rimppl.sha256/2"]
    plain = safetensors.torch.save({"model/w": w}, metadata=header)
    payload = plain[8 + int.from_bytes(plain[:8], "little") :]
    header["rimppl.sha256"] = hashlib.sha256(payload).hexdigest()
    old = tmp_path / "v1.safetensors"
    old.write_bytes(safetensors.torch.save({"model/w": w}, metadata=header))
    state, meta = load_checkpoint(old)
    assert_same(state, {"model": {"w": w}, "step": 2}) and meta == {"a": 1}
    bad = tmp_path / "v1-bad.safetensors"
    _flip_payload_byte(old, bad)
    with pytest.raises(checkpoint.CorruptCheckpointError, match="checksum mismatch"):
        load_checkpoint(bad)


def test_a_flipped_config_byte_in_a_training_checkpoint_is_one_line(trained_run, tmp_path, capsys):
    # the config is a JSON string inside the state JSON: train_steps 1 -> 3, still valid JSON
    bad = _flip_header_byte(trained_run, tmp_path / "checkpoint.safetensors",
                            b"train_steps", b"1", 0x02)  # fmt: skip
    _eval_fails(capsys, bad, f"{bad}: checksum mismatch: the file is corrupt; retrain or restore")
