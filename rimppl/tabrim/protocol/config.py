"""What one protocol run is: its :class:`Config`, checked field by field before any work.

A value a field cannot take raises :class:`~rimppl.tabrim.data.sources.FieldError` naming the
*field* (``chains: must be an integer >= 1, got 0``); ``rimppl tabular`` maps the field to its
flag. This is the protocol's one check of its options: the command line only parses text.

>>> Config(seeds=2, levels=(0.1,)).all_levels
[0.1, 0.25]
>>> Config(chains=0)
Traceback (most recent call last):
...
rimppl.tabrim.data.sources.FieldError: chains: must be an integer >= 1, got 0
"""

from __future__ import annotations

import numbers
from dataclasses import asdict, dataclass, field
from pathlib import Path

from rimppl.models.tabular.conditionals import BACKENDS
from rimppl.models.tabular.emission import VARIANTS
from rimppl.tabrim import baselines
from rimppl.tabrim.data.sources import FieldError, Source
from rimppl.tabrim.machine import FORMS

METHODS = ("clean", "direct", "tabrim") + baselines.BASELINES
TEST_SIZE = 0.25
RESAMPLE = ("never", "adaptive", "always")


@dataclass
class Config:
    """One protocol run (see :mod:`rimppl.tabrim.protocol`); ``source`` says which table."""

    source: Source = field(default_factory=lambda: Source(dataset="cleveland"))
    backend: str = "sklearn"
    backend_options: dict = field(default_factory=dict)
    seeds: int = 10
    noise: float = 0.25
    levels: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
    form: str = "folded"
    variant: str = "replace"
    rate: str | float = "protocol"  # "protocol", "em" or a number in (0, 1)
    chains: int = 4  # per test row; benchmarks/tabrim_chains.py measures the choice
    burn_in: int = 5
    samples: int = 10
    resample: str = "never"  # the weighted form's chains: never | adaptive | always
    min_ess: float = 5.0  # the weighted form: refuse a median ESS per row below this
    baselines: tuple[str, ...] = baselines.BASELINES
    augment_copies: int = 10
    select: bool = False  # TabRIM or direct chosen per seed by inner CV (rimppl.tabrim.select)
    out: str | None = None  # default: results/tabular/<name>_<backend>_<form>
    overwrite: bool = False
    plot: bool = True

    def __post_init__(self) -> None:
        check_config(self)

    @property
    def all_levels(self) -> list[float]:
        return sorted(set(self.levels) | {self.noise})

    @property
    def sweeps(self) -> int:
        """Gibbs sweeps per TabRIM prediction: burn-in + kept."""
        return self.burn_in + self.samples

    @property
    def out_dir(self) -> Path:
        name = f"{self.source.name}_{self.backend}_{self.form}"
        return Path(self.out) if self.out else Path("results/tabular") / name

    def record(self) -> dict:
        """What the results depend on: everything but where and how they are shown."""
        from rimppl import __version__

        rec = asdict(self)
        for key in ("out", "overwrite", "plot"):
            rec.pop(key)
        rec["levels"] = self.all_levels
        rec["baselines"] = list(self.baselines)
        rec["test_size"] = TEST_SIZE
        rec["rimppl_version"] = __version__
        return rec


def check_config(cfg: Config) -> None:
    """Refuse a configuration that cannot run, naming the field (before any work)."""
    _integer(cfg, "seeds", 1)
    _integer(cfg, "chains", 1)
    _integer(cfg, "samples", 1)
    _integer(cfg, "burn_in", 0)
    _integer(cfg, "augment_copies", 1)
    for name, level in [("noise", cfg.noise)] + [("levels", v) for v in cfg.levels]:
        if not _real(level) or not 0.0 <= level <= 1.0:
            raise FieldError(name, f"{_show(level)} is outside [0, 1]")
    if cfg.rate not in ("protocol", "em") and (not _real(cfg.rate) or not 0.0 < cfg.rate < 1.0):
        raise FieldError("rate", f"{_show(cfg.rate)} is outside (0, 1) (or 'protocol', 'em')")
    if not _real(cfg.min_ess) or cfg.min_ess < 0:
        raise FieldError("min_ess", f"must be a number >= 0, got {_show(cfg.min_ess)}")
    for name, choices in [("backend", sorted(BACKENDS.names())), ("form", FORMS),
                          ("variant", VARIANTS), ("resample", RESAMPLE)]:  # fmt: skip
        if getattr(cfg, name) not in choices:
            raise FieldError(name, f"{getattr(cfg, name)!r} is not one of {', '.join(choices)}")
    unknown = sorted(set(cfg.baselines) - set(baselines.BASELINES))
    if unknown:
        raise FieldError(
            "baselines", f"unknown baseline(s) {unknown}; choose from {list(baselines.BASELINES)}"
        )
    if not isinstance(cfg.select, bool):
        raise FieldError("select", f"must be true or false, got {cfg.select!r}")
    if not isinstance(cfg.backend_options, dict):
        raise FieldError(
            "backend_options",
            f"must be a dict (JSON object) of the backend's keyword arguments, e.g. "
            f'{{"model": "boosting"}}, got {cfg.backend_options!r}',
        )


def _integer(cfg: Config, name: str, low: int) -> None:
    value = getattr(cfg, name)
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < low:
        raise FieldError(name, f"must be an integer >= {low}, got {value!r}")


def _real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _show(value) -> str:
    return f"{value:g}" if _real(value) else repr(value)
