"""Conditional backends: the registry, the sklearn conditionals' shapes and probabilities, and
the real TabPFN package through a tiny random-weight checkpoint built offline."""

from __future__ import annotations

import dataclasses
import importlib.util
import warnings

import numpy as np
import pytest
import torch
from torch.distributions import Categorical, Normal

from rimppl.models.tabular.conditionals import (
    ConditionalBackend,
    FittedConditionals,
    backend_names,
    get_backend,
    register_backend,
)
from rimppl.models.tabular.emission import Emission
from rimppl.tabrim.data.table import Table, corrupt, stratified_split
from rimppl.tabrim.machine import direct_predict, tabrim_predict


def mixed_table(n: int = 120, seed: int = 0) -> Table:
    """Two categoricals (one with a code never seen) and two numerics, y depends on all."""
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 2, n)
    a = np.where(rng.random(n) < 0.8, y, 1 - y)  # codes 0, 1 of 3 (code 2 never occurs)
    b = rng.integers(0, 2, n)
    u = 2.0 * y + rng.normal(0, 1, n)
    v = u + rng.normal(0, 0.5, n)
    x = np.c_[a, b, u, v].astype(float)
    x[3, 1] = np.nan  # a missing training value
    return Table(
        ("a", "b", "u", "v"),
        ("categorical", "categorical", "numeric", "numeric"),
        (("p", "q", "r"), ("s", "t"), None, None),
        x,
        y,
        "y",
        ("neg", "pos"),
    )


def test_registry_resolves_names_and_rejects_unknown(monkeypatch):
    from rimppl.models.tabular import conditionals
    from rimppl.registry import Registry, UnknownNameError

    assert isinstance(conditionals.BACKENDS, Registry)
    monkeypatch.setattr(conditionals.BACKENDS, "_entries", dict(conditionals.BACKENDS._entries))
    assert {"sklearn", "tabpfn", "pfn"} <= set(backend_names())
    assert isinstance(get_backend("sklearn"), ConditionalBackend)
    with pytest.raises(UnknownNameError, match="unknown conditional backend 'nope'.*sklearn"):
        get_backend("nope")
    register_backend("sk2", lambda **kw: get_backend("sklearn", **kw))
    assert get_backend("sk2", model="boosting").model == "boosting"
    assert "sk2" in backend_names()
    with pytest.raises(TypeError, match="callable"):
        register_backend("bad", 3)


@pytest.mark.parametrize("model", ["logistic", pytest.param("boosting", marks=pytest.mark.slow)])
def test_sklearn_conditionals_shapes_and_probabilities(model):
    table = mixed_table()
    fitted = get_backend("sklearn", model=model).fit(table)
    assert isinstance(fitted, FittedConditionals)
    assert fitted.kinds == list(table.kinds) and fitted.cardinalities == [3, 2, 0, 0]
    x = torch.tensor(np.nan_to_num(table.x[:50]), dtype=torch.float32)
    y = torch.as_tensor(table.y[:50])
    cat = fitted.feature_conditional(x, 0, y)
    assert isinstance(cat, Categorical) and cat.probs.shape == (50, 3)
    assert torch.allclose(cat.probs.sum(-1), torch.ones(50))
    assert (cat.probs[:, 2] > 0).all() and (cat.probs[:, 2] < 0.01).all()  # unseen: a floor
    num = fitted.feature_conditional(x, 3, y)
    assert isinstance(num, Normal) and num.sample().shape == (50,)
    assert 0.3 < float(num.scale[0]) < 1.0  # v = u + N(0, 0.5): out-of-fold residual std
    probs = fitted.target_probs(x)
    assert probs.shape == (50, 2) and torch.allclose(probs.sum(-1), torch.ones(50))
    # the target is learnable: P(y = 1) higher on positive rows
    assert probs[y == 1, 1].mean() > probs[y == 0, 1].mean() + 0.2


def test_sklearn_heads_match_sklearn_on_an_independently_built_design():
    """The batched encoder and full-width linear heads give what sklearn's own models give on
    a one-hot / standardised design built column by column in numpy (the oracle)."""
    table = mixed_table()
    fitted = get_backend("sklearn").fit(table)
    rng = np.random.default_rng(1)
    n = 40
    x = np.c_[rng.integers(0, 3, n), rng.integers(0, 2, n), rng.normal(size=(n, 2))]
    y = rng.integers(0, 2, n)
    mean, std = np.nanmean(table.x, 0), np.nanstd(table.x, 0)
    blocks = [
        np.eye(3)[x[:, 0].astype(int)],
        np.eye(2)[x[:, 1].astype(int)],
        ((x[:, 2] - mean[2]) / std[2])[:, None],
        ((x[:, 3] - mean[3]) / std[3])[:, None],
    ]
    y_block = np.eye(2)[y]
    filled = np.where(np.isnan(table.x), np.nanmedian(table.x, 0), table.x)
    filled[3, 1] = np.bincount(table.x[~np.isnan(table.x[:, 1]), 1].astype(int)).argmax()
    train_blocks = [
        np.eye(3)[filled[:, 0].astype(int)],
        np.eye(2)[filled[:, 1].astype(int)],
        ((filled[:, 2] - mean[2]) / std[2])[:, None],
        ((filled[:, 3] - mean[3]) / std[3])[:, None],
    ]
    xt, yt = torch.tensor(x, dtype=torch.float32), torch.as_tensor(y)
    z = fitted.encoder(xt, yt).double().numpy()
    assert np.allclose(z, np.concatenate(blocks + [y_block], 1), atol=1e-6)
    for i in range(4):
        design = np.concatenate([b for j, b in enumerate(blocks) if j != i] + [y_block], 1)
        est, got = fitted.heads[i].est, fitted.feature_conditional(xt, i, yt)
        if i < 2:
            want = np.zeros((n, (3, 2)[i]))
            want[:, est.classes_] = est.predict_proba(design)
            want = (1 - fitted.smoothing) * want + fitted.smoothing / want.shape[1]
            assert np.allclose(got.probs.double().numpy(), want, atol=1e-5)
        else:  # sklearn's Ridge refitted on the training rows, its out-of-fold residual std
            from sklearn.linear_model import Ridge
            from sklearn.model_selection import KFold, cross_val_predict

            train = np.concatenate(
                [b for j, b in enumerate(train_blocks) if j != i] + [np.eye(2)[table.y]], 1
            )
            ref = Ridge(alpha=1.0).fit(train, table.x[:, i])
            assert np.allclose(got.loc.double().numpy(), ref.predict(design), atol=1e-4)
            folds = KFold(5, shuffle=True, random_state=0)
            oof = cross_val_predict(Ridge(alpha=1.0), train, table.x[:, i], cv=folds)
            want = np.sqrt(np.mean((table.x[:, i] - oof) ** 2))
            assert np.isclose(float(got.scale[0]), want, rtol=1e-5)
    target = fitted.target_head.est.predict_proba(np.concatenate(blocks, 1))
    assert np.allclose(fitted.target_probs(xt).double().numpy(), target, atol=1e-5)


def test_feature_conditionals_see_at_most_fit_rows_rows_and_the_target_all():
    from sklearn.linear_model import LogisticRegression

    table = mixed_table(n=300, seed=2)
    capped = get_backend("sklearn", fit_rows=100, seed=5).fit(table)
    full = get_backend("sklearn", fit_rows=None, seed=5).fit(table)  # seed: the C search folds
    rows = np.sort(np.random.default_rng(5).choice(300, 100, replace=False))  # the stated rule
    design = capped.encoder(torch.as_tensor(np.nan_to_num(table.x)), torch.as_tensor(table.y))
    cols = capped.heads[0].cols.numpy()
    ref = LogisticRegression(max_iter=2000).fit(design.numpy()[rows][:, cols], table.x[rows, 0])
    assert np.allclose(capped.heads[0].est.coef_, ref.coef_, atol=1e-4)
    assert not np.allclose(full.heads[0].est.coef_, ref.coef_, atol=1e-2)
    assert np.allclose(capped.target_head.est.coef_, full.target_head.est.coef_)  # all rows
    for bad in (5, 2.5, True):
        with pytest.raises(ValueError, match="fit_rows must be an integer >= 10 or None"):
            get_backend("sklearn", fit_rows=bad)


def test_conditioning_on_y_is_checked_and_matters():
    table = mixed_table()
    fitted = get_backend("sklearn").fit(table)
    x = torch.zeros(4, 4)
    with pytest.raises(ValueError, match="pass the chain's y"):
        fitted.feature_conditional(x, 0, None)
    p0 = fitted.feature_conditional(x, 0, torch.zeros(4, dtype=torch.long)).probs
    p1 = fitted.feature_conditional(x, 0, torch.ones(4, dtype=torch.long)).probs
    assert (p1[:, 1] > p0[:, 1] + 0.2).all()  # a agrees with y 80% of the time
    free = get_backend("sklearn", condition_on_y=False).fit(table)
    assert not free.conditions_on_y
    assert free.feature_conditional(x, 0, None).probs.shape == (4, 3)


def test_sklearn_bad_input_fails_early():
    with pytest.raises(ValueError, match="choose one of"):
        get_backend("sklearn", model="forest")
    fitted = get_backend("sklearn").fit(mixed_table())
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        fitted.target_probs(torch.zeros(3, 5))
    with pytest.raises(IndexError, match="out of range"):
        fitted.feature_conditional(torch.zeros(3, 4), 7, torch.zeros(3, dtype=torch.long))
    one_class = mixed_table().take(np.flatnonzero(mixed_table().y == 0))
    with pytest.raises(ValueError, match="every class"):
        get_backend("sklearn").fit(one_class)


# -- TabPFN, offline, from tiny random-weight checkpoints of the package's v2 architecture ------
HAVE_TABPFN = importlib.util.find_spec("tabpfn") is not None


def tiny_checkpoint(path, regressor: bool) -> str:
    from tabpfn.architectures import tabpfn_v2

    opts = dict(emsize=32, nlayers=2, nhead=2, max_num_classes=0 if regressor else 10)
    if regressor:
        opts["num_buckets"] = 100
    cfg, _ = tabpfn_v2.parse_config(opts)
    state = tabpfn_v2.get_architecture(cfg).state_dict()
    if regressor:
        state["criterion.borders"] = torch.linspace(-4.0, 4.0, 101)
        state["criterion.losses_per_bucket"] = torch.zeros(100)
    blob = {
        "state_dict": state,
        "config": dataclasses.asdict(cfg),
        "architecture_name": "tabpfn_v2",
    }
    torch.save(blob, path)
    return str(path)


@pytest.mark.skipif(not HAVE_TABPFN, reason="tabpfn not installed: pip install 'rimppl[tabpfn]'")
def test_tabpfn_backend_runs_the_whole_pipeline_offline(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    warnings.filterwarnings("ignore", message="Running on CPU")
    clf = tiny_checkpoint(tmp_path / "clf.ckpt", regressor=False)
    reg = tiny_checkpoint(tmp_path / "reg.ckpt", regressor=True)
    table = mixed_table(60)
    train, test = stratified_split(table, 0.25, seed=0)
    fitted = get_backend("tabpfn", classifier_path=clf, regressor_path=reg).fit(train)
    assert isinstance(fitted, FittedConditionals)
    x = torch.tensor(np.nan_to_num(test.x), dtype=torch.float32)
    y = torch.as_tensor(test.y)
    cat = fitted.feature_conditional(x, 0, y)
    assert cat.probs.shape == (len(test), 3)
    num = fitted.feature_conditional(x, 2, y)
    assert num.sample().shape == (len(test),)
    assert torch.isfinite(num.log_prob(x[:, 2])).all()
    noisy, _ = corrupt(test, 0.25, rng=0, domain=train.domain())
    em = Emission.from_table(train, 0.25)
    for form in ("folded", "weighted"):
        probs, _ = tabrim_predict(
            fitted, em, noisy, fill=train, form=form, chains=2, burn_in=1, samples=2, min_ess=0
        )  # wiring, not quality: 4 kept states cannot reach the default min_ess
        assert probs.shape == (len(test), 2)
        assert torch.allclose(probs.sum(-1), torch.ones(len(test)), atol=1e-5)
    assert direct_predict(fitted, noisy, fill=train).shape == (len(test), 2)


@pytest.mark.skipif(not HAVE_TABPFN, reason="tabpfn not installed: pip install 'rimppl[tabpfn]'")
def test_tabpfn_backend_never_downloads(tmp_path):
    with pytest.raises(FileNotFoundError, match="no hub download"):
        get_backend("tabpfn", classifier_path=tmp_path / "missing.ckpt")
    with pytest.raises(ValueError, match="regressor_path"):
        clf = tiny_checkpoint(tmp_path / "clf.ckpt", regressor=False)
        get_backend("tabpfn", classifier_path=clf).fit(mixed_table(40))


def test_an_unknown_backend_option_is_one_line_naming_the_options(tmp_path, capsys):
    """--backend-options '{"nope": 1}' was a TypeError traceback from the backend's class: it
    is a user's mistake, named with the options the backend takes."""
    from rimppl.cli import main
    from rimppl.errors import RimError

    with pytest.raises(RimError, match=r"backend 'sklearn' has no option\(s\) \['nope'\].*'C'"):
        get_backend("sklearn", nope=1)
    assert get_backend("sklearn", C=3.0).name == "sklearn"  # a known option still builds
    bad_options = (({"C": "big"}, "C must be > 0 or 'cv'"), ({"model": "nope"}, "choose one of"))
    for bad, says in bad_options:
        with pytest.raises(RimError, match=f"backend 'sklearn' rejects the options .*{says}"):
            get_backend("sklearn", **bad)
    data = tmp_path / "t.csv"
    rng = np.random.default_rng(0)
    rows = [f"{a:.3f},{'xy'[i % 2]},{int(a > 0)}" for i, a in enumerate(rng.normal(size=40))]
    data.write_text("a,b,y\n" + "\n".join(rows) + "\n")
    argv = ["tabular", "--data", str(data), "--target", "y>0", "--categorical", "b",
            "--seeds", "1", "--levels", "0.25", "--baselines", "none", "--no-plot",
            "--no-progress", "--backend-options", '{"nope": 1}',
            "--out", str(tmp_path / "o")]  # fmt: skip
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "has no option(s) ['nope']" in err, err
