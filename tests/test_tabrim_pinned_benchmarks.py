"""benchmarks/tabrim_chains.py and tabrim_speed.py run the first defaults' sweeps and sklearn
target model (what their recorded figures used: 5 burn-in + 10 kept sweeps, target C = 1), not
whatever the library's defaults are now; nothing is fitted or run here."""

from __future__ import annotations

import sys
from types import SimpleNamespace

import pytest
from benchmark_modules import load

from rimppl.models.tabular import conditionals
from rimppl.tabrim.data.csvtable import ColumnSpec, parse_csv
from rimppl.tabrim.machine import BURN_IN, SAMPLES

FIRST = {"burn_in": 5, "samples": 10}  # README: "the first default ... --burn-in 5 --samples 10"


class Stop(Exception):
    """Raised by a stand-in once the settings are seen."""


def test_the_first_defaults_are_not_todays():  # else the tests below could not fail
    assert (BURN_IN, SAMPLES) != (FIRST["burn_in"], FIRST["samples"])
    assert conditionals.get_backend("sklearn").target_C != 1.0


@pytest.mark.parametrize("backend, options", [("sklearn", {"target_C": 1.0}), ("pfn", {})])
def test_chains_benchmark_pins_every_setting(monkeypatch, backend, options):
    mod = load("tabrim_chains")
    seen = []

    def run(cfg):
        seen.append(cfg)
        if len(seen) == len(mod.SETTINGS):
            raise Stop  # all seen: before the table is printed
        return SimpleNamespace(summary=None)

    monkeypatch.setattr(mod, "run", run)
    monkeypatch.setattr(mod, "Source", lambda **kw: kw)
    with pytest.raises(Stop):
        mod.main(["--backend", backend, "--out", "unused"])
    assert [(c.form, c.chains, c.resample) for c in seen] == mod.SETTINGS
    for cfg in seen:
        assert (cfg.burn_in, cfg.samples, cfg.backend_options) == (*FIRST.values(), options)


def test_speed_benchmark_pins_its_sweeps_and_target(monkeypatch):
    mod = load("tabrim_speed")
    rows = "\n".join(f"{i % 7},{'ab'[i % 2]},{i % 3}" for i in range(40))
    table = parse_csv("a,b,y\n" + rows + "\n", ColumnSpec(target="y>0"))
    monkeypatch.setattr(mod, "load", lambda source: (table,))
    built = []

    def get_backend(name, **options):
        built.append(options)
        return conditionals.get_backend(name, **options)

    def tabrim_predict(fitted, emission, rows, **opts):
        assert fitted.target_head.est.C == 1.0
        assert {k: opts[k] for k in FIRST} == FIRST and opts["chains"] == 3
        raise Stop

    monkeypatch.setattr(mod, "get_backend", get_backend)
    monkeypatch.setattr(mod, "tabrim_predict", tabrim_predict)
    monkeypatch.setattr(sys, "argv", ["tabrim_speed.py", "--chains", "3", "--repeats", "1"])
    with pytest.raises(Stop):
        mod.main()
    assert built == [{"target_C": 1.0}]
