"""The in-project PFN: masking and invariances, prior sampler, checkpoints, TabRIM adapter."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from rimppl.models.tabular.conditionals import get_backend
from rimppl.models.tabular.conditionals.base import ConditionalBackend, FittedConditionals
from rimppl.models.tabular.conditionals.pfn import PFNBackend
from rimppl.models.tabular.pfn import PFN, PFNConfig, default_checkpoint, load_pfn, save_pfn
from rimppl.models.tabular.pfn_prior import sample_tables
from rimppl.tabrim.data.table import Table, stratified_split

CLEVELAND = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "uci-heart-disease"


@pytest.fixture
def tiny() -> PFN:
    torch.manual_seed(0)
    return PFN(PFNConfig(d_model=16, n_heads=2, n_layers=2, d_ff=32)).eval()


def _data(b=2, r=30, f=5, n_train=20, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(b, r, f, generator=g)
    x[0, 3, 1] = float("nan")  # a missing value
    y = torch.randint(0, 3, (b, n_train), generator=g)
    return x, y


def test_shapes_and_probabilities(tiny):
    x, y = _data()
    logits = tiny(x, y, n_classes=3)
    assert logits.shape == (2, 10, 10)
    assert torch.isinf(logits[..., 3:]).all()  # classes beyond n_classes are masked out
    probs = tiny.predict(tiny.fit(x[:, :20], y, 3), x[:, 20:])
    assert probs.shape == (2, 10, 3)
    assert torch.isfinite(probs).all() and (probs >= 0).all()
    torch.testing.assert_close(probs.sum(-1), torch.ones(2, 10))


def test_cached_context_equals_full_forward(tiny):
    x, y = _data()
    with torch.no_grad():
        full = tiny(x, y, 3).softmax(-1)[..., :3]
        cached = tiny.predict(tiny.fit(x[:, :20], y, 3), x[:, 20:])
    torch.testing.assert_close(full, cached)


def test_test_rows_do_not_influence_training_rows_or_each_other(tiny):
    x, y = _data()
    x2 = x.clone()
    x2[:, 20:] = torch.randn(2, 10, 5) * 10  # change every test row
    with torch.no_grad():
        ctx, ctx2 = tiny.fit(x[:, :20], y, 3), tiny.fit(x2[:, :20], y, 3)
        for a, b in zip(ctx.states, ctx2.states, strict=True):
            torch.testing.assert_close(a, b)
        # A test row's prediction does not depend on the other test rows.
        one = tiny(torch.cat([x[:, :20], x[:, 20:21]], 1), y, 3)
        torch.testing.assert_close(one[:, 0], tiny(x, y, 3)[:, 0])


def test_permutation_invariance_over_training_rows_and_features(tiny):
    x, y = _data()
    rows = torch.randperm(20)
    x_perm = torch.cat([x[:, rows], x[:, 20:]], 1)
    with torch.no_grad():
        base = tiny(x, y, 3)
        torch.testing.assert_close(tiny(x_perm, y[:, rows], 3), base)
        cols = torch.tensor([4, 2, 0, 1, 3])
        torch.testing.assert_close(tiny(x[..., cols], y, 3), base, atol=1e-5, rtol=1e-4)


def test_prior_shapes_and_determinism():
    a = sample_tables(6, 40, 7, generator=torch.Generator().manual_seed(3))
    b = sample_tables(6, 40, 7, generator=torch.Generator().manual_seed(3))
    c = sample_tables(6, 40, 7, generator=torch.Generator().manual_seed(4))
    assert a.x.shape == (6, 40, 7) and a.y.shape == (6, 40) and a.n_classes.shape == (6,)
    torch.testing.assert_close(a.x, b.x, equal_nan=True)
    assert torch.equal(a.y, b.y) and not torch.equal(a.y, c.y)
    assert ((a.n_classes >= 2) & (a.n_classes <= 10)).all()
    assert (a.y >= 0).all() and (a.y < a.n_classes[:, None]).all()


def test_checkpoint_round_trip_without_pickle(tiny, tmp_path, monkeypatch):
    path = tmp_path / "pfn.safetensors"
    save_pfn(tiny, path, progress={"tables_seen": 7})
    assert not list(tmp_path.glob("*.tmp"))  # written atomically, tmp file replaced

    def no_pickle(*args, **kwargs):
        raise AssertionError("pickle used")

    monkeypatch.setattr(torch, "load", no_pickle)
    model, meta = load_pfn(path)
    assert meta["progress"] == {"tables_seen": 7} and model.cfg == tiny.cfg
    x, y = _data()
    with torch.no_grad():
        torch.testing.assert_close(model(x, y, 3), tiny(x, y, 3))


def test_shipped_checkpoint_beats_chance_on_cleveland():
    if not default_checkpoint().exists():
        pytest.skip(f"no shipped checkpoint at {default_checkpoint()}")
    data = CLEVELAND / "processed.cleveland.data"
    if not data.exists():
        pytest.skip(f"Cleveland data absent: {data}")
    from sklearn.metrics import roc_auc_score

    from rimppl.tabrim.data.uci import load_cleveland

    model, _ = load_pfn()
    train, test = stratified_split(load_cleveland(CLEVELAND), 0.25, seed=0)
    x = torch.as_tensor(np.r_[train.x, test.x], dtype=torch.float32)[None]
    with torch.no_grad():
        p = model(x, torch.as_tensor(train.y)[None], 2).softmax(-1)[0, :, 1]
    assert roc_auc_score(test.y, p.numpy()) > 0.7


def _mixed_table(n=60, seed=0) -> Table:
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 2, n)
    a = (y + rng.integers(0, 2, n)) % 3  # categorical, 3 codes
    b = y + rng.normal(0, 0.5, n)  # numeric
    c = rng.integers(0, 12, n)  # 12 codes: more than max_classes, so merged into groups
    x = np.c_[a, b, c].astype(float)
    x[1, 1] = np.nan
    cats = (("p", "q", "r"), None, tuple(str(k) for k in range(12)))
    kinds = ("categorical", "numeric", "categorical")
    return Table(("a", "b", "c"), kinds, cats, x, y, "y", ("n", "p"))


@pytest.mark.parametrize("condition_on_y", [True, False])
def test_adapter_returns_valid_distributions(tiny, condition_on_y):
    backend = PFNBackend(model=tiny, condition_on_y=condition_on_y)
    assert isinstance(backend, ConditionalBackend) and backend.name == "pfn"
    table = _mixed_table()
    fitted = backend.fit(table)
    assert isinstance(fitted, FittedConditionals)
    assert fitted.kinds == list(table.kinds) and fitted.cardinalities == [3, 0, 12]
    x = torch.as_tensor(np.nan_to_num(table.x[:25]), dtype=torch.float32)
    y = torch.as_tensor(table.y[:25]) if condition_on_y else None
    for i, v in ((0, 3), (2, 12)):
        d = fitted.feature_conditional(x, i, y)
        assert d.probs.shape == (25, v)
        torch.testing.assert_close(d.probs.sum(-1), torch.ones(25))
        assert (d.probs > 0).all()  # smoothed: every code reachable
    d = fitted.feature_conditional(x, 1, y)
    s = d.sample()
    assert s.shape == (25,) and torch.isfinite(d.log_prob(s)).all()
    assert torch.isfinite(d.log_prob(x[:, 1])).all()  # training values have density
    assert torch.isfinite(d.log_prob(torch.full((25,), 1e3))).all()  # beyond D_train's range
    probs = fitted.target_probs(x)
    assert probs.shape == (25, 2)
    torch.testing.assert_close(probs.sum(-1), torch.ones(25))


def test_adapter_caches_contexts_and_matches_registry(tiny):
    fitted = PFNBackend(model=tiny).fit(_mixed_table())
    x = torch.zeros(4, 3)
    y = torch.zeros(4, dtype=torch.long)
    first = fitted.feature_conditional(x, 0, y).probs
    ctx = fitted._tasks[0].ctx
    torch.testing.assert_close(fitted.feature_conditional(x, 0, y).probs, first)
    assert fitted._tasks[0].ctx is ctx  # D_train encoded once, reused by every sweep
    if default_checkpoint().exists():
        assert get_backend("pfn").name == "pfn"


# -- checkpoints through rimppl.checkpoint --------------------------------------------------------
def test_load_pfn_refuses_files_that_are_not_pfn_checkpoints(tmp_path):
    from safetensors.torch import save_file

    from rimppl.checkpoint import save_checkpoint
    from rimppl.models.tabular.pfn import CheckpointFormatError

    other = tmp_path / "state.safetensors"
    save_checkpoint(other, {"model": {"w": torch.zeros(2)}}, meta={"step": 3})
    legacy = tmp_path / "flat.safetensors"
    save_file({"w": torch.zeros(2)}, str(legacy))
    for path in (other, legacy):
        with pytest.raises(CheckpointFormatError, match="is not a PFN checkpoint"):
            load_pfn(path)
    with pytest.raises(FileNotFoundError, match="rimppl pretrain-pfn"):
        load_pfn(tmp_path / "absent.safetensors")


def test_shipped_checkpoint_loads_in_the_checkpoint_format():
    model, meta = load_pfn()
    assert meta["kind"] == "rimppl.pfn" and meta["progress"]["tables_seen"] > 20_000
    assert isinstance(model, PFN) and not model.training


# -- the prior ---------------------------------------------------------------------------------
def test_prior_has_imbalanced_binary_tables_and_heavily_missing_columns():
    batch = sample_tables(400, 200, 6, generator=torch.Generator().manual_seed(0))
    binary = batch.n_classes == 2
    share = batch.y[binary].float().mean(1)
    minority = torch.minimum(share, 1 - share)
    assert (minority < 0.1).float().mean() > 0.1  # small heart tables are 6% / 94%
    assert (minority > 0.3).float().mean() > 0.3  # and balanced tables stay common
    missing = torch.isnan(batch.x).float().mean(1)  # (B, F) per column
    assert (missing > 0.3).any(1).float().mean() > 0.03  # columns mostly empty
    assert (missing == 0).all(1).float().mean() > 0.3  # and complete tables


# -- pretraining ----------------------------------------------------------------------------------
def _tiny_run(out, **kw):
    from rimppl.tabrim.pretrain import PretrainConfig

    base = dict(out=str(out), tables=96, batch=16, max_features=4, min_rows=30, max_rows=40,
                d_model=16, n_heads=2, n_layers=1, d_ff=32, eval_every=32, eval_tables=8,
                progress=False, save_every=1e9)  # fmt: skip
    return PretrainConfig(**(base | kw))


def test_binary_auc_matches_sklearn_with_ties():
    from sklearn.metrics import roc_auc_score

    from rimppl.tabrim.pretrain import binary_auc

    g = torch.Generator().manual_seed(0)
    score = torch.randint(0, 5, (6, 40), generator=g).float()  # many ties
    y = torch.randint(0, 2, (6, 40), generator=g)
    got = binary_auc(score, y)
    for b in range(6):
        assert got[b].item() == pytest.approx(roc_auc_score(y[b].numpy(), score[b].numpy()))
    assert binary_auc(score[:1], torch.zeros(1, 40, dtype=torch.long)).isnan().all()


def test_pretraining_resumes_exactly_where_it_stopped(tmp_path, monkeypatch):
    from rimppl.tabrim import pretrain as pt

    pt.pretrain(_tiny_run(tmp_path / "whole"))
    real, calls = pt.draw_batch, []

    def interrupted(cfg, g):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt  # Ctrl-C in the fourth step
        return real(cfg, g)

    monkeypatch.setattr(pt, "draw_batch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        pt.pretrain(_tiny_run(tmp_path / "split"))
    monkeypatch.setattr(pt, "draw_batch", real)
    summary = pt.pretrain(_tiny_run(tmp_path / "split"))
    assert summary["finished"] and summary["tables"] == 96
    whole, _ = load_pfn(tmp_path / "whole" / "pfn.safetensors")
    split, meta = load_pfn(tmp_path / "split" / "pfn.safetensors")
    for (k, a), b in zip(whole.state_dict().items(), split.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=k)
    assert meta["progress"]["tables_seen"] == 96
    records = [json.loads(line) for line in (tmp_path / "split" / "metrics.jsonl").open()]
    assert [r["tables"] for r in records] == [0, 32, 64, 96]  # no step logged twice
    assert all(0 <= r["held_out_auc"] <= 1 for r in records)
    assert all(r["s_per_1k_tables"] > 0 for r in records[1:])


def test_a_time_budget_spent_before_the_first_batch_still_trains_one(tmp_path):
    """--minutes 0.1 on a slow first evaluation used to stop after 0 tables."""
    from rimppl.tabrim.pretrain import pretrain

    summary = pretrain(_tiny_run(tmp_path / "r", minutes=1e-9))  # spent before the loop
    assert summary["tables"] == 16 and not summary["finished"]  # one batch, then the budget
    assert pretrain(_tiny_run(tmp_path / "r", minutes=1e-9))["tables"] == 32  # resumes: one more


def test_pretraining_refuses_finished_runs_and_other_configurations(tmp_path):
    from rimppl.files import RunFolderError
    from rimppl.tabrim.pretrain import PretrainError, pretrain

    pretrain(_tiny_run(tmp_path / "r", tables=32))
    with pytest.raises(PretrainError, match="finished run .*--overwrite"):
        pretrain(_tiny_run(tmp_path / "r", tables=32))
    with pytest.raises(RunFolderError, match="another configuration .*lr"):
        pretrain(_tiny_run(tmp_path / "r", tables=32, lr=3e-4))
    assert pretrain(_tiny_run(tmp_path / "r", tables=32, overwrite=True))["finished"]
    # warm start: the init's architecture and tables carry over
    more = pretrain(
        _tiny_run(
            tmp_path / "m", tables=32, d_model=8, init=str(tmp_path / "r" / "pfn.safetensors")
        )
    )
    assert more["tables_seen"] == 64
    assert load_pfn(tmp_path / "m" / "pfn.safetensors")[0].cfg.d_model == 16


def test_pretrain_pfn_subcommand(tmp_path, capsys):
    from rimppl.cli import main

    args = ["pretrain-pfn", "--out", str(tmp_path / "p"), "--tables", "32", "--batch", "16",
            "--max-rows", "40", "--min-rows", "30", "--d-model", "16", "--n-heads", "2",
            "--n-layers", "1", "--d-ff", "32", "--eval-tables", "8", "--no-progress"]  # fmt: skip
    assert main(args) == 0
    assert capsys.readouterr().out.startswith("finished: ")
    assert main(args) == 2  # finished: refused, one line
    assert "--overwrite" in capsys.readouterr().err
    assert main(args[:3] + ["--tables", "0"]) == 2
    assert "argument --tables: must be an integer >= 1, got 0" in capsys.readouterr().err
    assert main([*args, "--min-rows", "41"]) == 2  # above --max-rows 40: the config refuses it
    assert "error: --min-rows: must be <= max_rows (40), got 41" in capsys.readouterr().err
    # a width the heads do not divide: was torch's AssertionError, a traceback with status 1
    assert main([*args, "--d-model", "15", "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert "error: --d-model: must be a multiple of n_heads (2), got 15" in err
    assert "Traceback" not in err and err.count("\n") == 1
