"""What one protocol run is: its :class:`Config`, checked field by field before any work.

Each simple field is a :func:`rimppl.settings.setting` (its bounds, choices and help), so the
check here and ``rimppl tabular``'s flags come from one description. A value a field cannot
take raises :class:`~rimppl.tabrim.data.sources.FieldError` naming the *field* (``chains: must
be an integer >= 1, got 0``); ``rimppl tabular`` maps the field to its flag.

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

from rimppl import __version__, settings
from rimppl.interpreters.resampling import RESAMPLE_MODES
from rimppl.models.tabular.conditionals import BACKENDS
from rimppl.models.tabular.emission import VARIANTS
from rimppl.settings import setting
from rimppl.tabrim import baselines
from rimppl.tabrim.data.sources import FieldError, Source
from rimppl.tabrim.machine import BURN_IN, CHAINS, FORMS, SAMPLES

METHODS = ("clean", "direct", "tabrim") + baselines.BASELINES
TEST_SIZE = 0.25


def _backends() -> list[str]:
    return sorted(BACKENDS.names())


def _level(default: float, help: str) -> float:
    return setting(default, low=0.0, high=1.0, help=help)


@dataclass
class Config:
    """One protocol run (see :mod:`rimppl.tabrim.protocol`); ``source`` says which table."""

    source: Source = field(default_factory=lambda: Source(dataset="cleveland"))
    backend: str = setting("sklearn", choices=_backends, help="the conditionals (a registry)")
    backend_options: dict = field(default_factory=dict)
    seeds: int = setting(10, low=1, help="replicates of split, noise and chains")
    noise: float = _level(0.25, "the noise level of the main table")
    levels: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
    form: str = setting("folded", choices=FORMS, help="the machine's form")
    variant: str = setting("replace", choices=VARIANTS, help="the emission's variant")
    rate: str | float = "protocol"  # "protocol", "em" or a number in (0, 1)
    # per test row (rimppl.tabrim.machine.CHAINS; the first default, LEGACY_GIBBS, is
    # --chains 4 --burn-in 5 --samples 10); benchmarks/tabrim_gap.py measures the choice
    chains: int = setting(CHAINS, low=1, help="chains per test row")
    burn_in: int = setting(BURN_IN, low=0, help="sweeps discarded per chain")
    samples: int = setting(SAMPLES, low=1, help="kept sweeps per chain")
    resample: str = setting("never", choices=RESAMPLE_MODES, help="weighted form: when to resample")
    min_ess: float = setting(
        5.0, low=0.0, help="weighted form: refuse a lower median ESS per row (0: accept)"
    )
    baselines: tuple[str, ...] = baselines.BASELINES
    augment_copies: int = setting(10, low=1, help="noisy copies per row of logreg-aug")
    select: bool = setting(
        False,
        help="per seed, TabRIM or direct prediction chosen by inner CV on the training rows "
        "(rimppl.tabrim.select)",
    )
    out: str | None = None  # default: results/tabular/<name>_<backend>_<form>
    overwrite: bool = setting(False, help="replace a folder of another configuration")
    plot: bool = setting(True, help="draw the AUC-vs-noise plot")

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
    settings.validate(cfg, error=FieldError)
    noise, _ = settings.specs(Config)["noise"]
    for level in cfg.levels:
        why = settings.problem(level, noise, float)
        if why is not None:
            raise FieldError("levels", why)
    if cfg.rate not in ("protocol", "em") and (not _real(cfg.rate) or not 0.0 < cfg.rate < 1.0):
        raise FieldError("rate", f"{_show(cfg.rate)} is outside (0, 1) (or 'protocol', 'em')")
    if cfg.resample != "never" and cfg.form != "weighted":
        raise FieldError(
            "resample",
            f"{cfg.resample!r} acts only on the weighted form's chains (the {cfg.form} form has "
            "no weights to resample by): add --form weighted, or drop --resample",
        )
    unknown = sorted(set(cfg.baselines) - set(baselines.BASELINES))
    if unknown:
        raise FieldError(
            "baselines", f"unknown baseline(s) {unknown}; choose from {list(baselines.BASELINES)}"
        )
    if not isinstance(cfg.backend_options, dict):
        raise FieldError(
            "backend_options",
            f"must be a dict (JSON object) of the backend's keyword arguments, e.g. "
            f'{{"model": "boosting"}}, got {cfg.backend_options!r}',
        )


def _real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _show(value) -> str:
    return f"{value:g}" if _real(value) else repr(value)
