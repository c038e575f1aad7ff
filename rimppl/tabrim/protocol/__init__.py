"""``rimppl tabular``: the paper's TabRIM protocol on a noisy table, with baselines.

Per seed (:mod:`~rimppl.tabrim.protocol.seed`): a stratified split, the backend fitted once on
the training rows, then for each noise level the test rows corrupted and every method scored
on the same noisy rows with AUC-ROC and AUC-PR: ``clean`` (the backend on the clean test rows),
``direct`` (the backend straight on the noisy rows: the paper's TabPFN row), ``tabrim`` (TabRIM
over the same backend), and the baselines of :mod:`rimppl.tabrim.baselines` (``logreg``,
``logreg-aug``, ``impute-mask``). The emission's rate is the noise level (the paper's known
eps; 0.01 at noise 0, where a rate of 0 would pin the chains to the evidence) or, with
``rate="em"``, estimated from the unlabelled noisy rows. A training split in which a feature
has no observed value drops that feature for the seed (all methods alike) and says so.

The parts: :mod:`~rimppl.tabrim.protocol.config` (what a run is, checked field by field),
:mod:`~rimppl.tabrim.protocol.seed` (one seed, its seeding and its progress),
:mod:`~rimppl.tabrim.protocol.runner` (all seeds into a resumable run folder),
:mod:`~rimppl.tabrim.protocol.stats` (mean ± std, paired differences, the gap recovered) and
:mod:`~rimppl.tabrim.protocol.report` (CSV, markdown, JSON, the AUC-vs-noise plot).

>>> cfg = Config(seeds=2, levels=(0.25,), baselines=("logreg",), plot=False)
>>> cfg.record()["levels"], cfg.out_dir.name
([0.25], 'cleveland_sklearn_folded')
"""

from rimppl.tabrim.protocol.config import METHODS, TEST_SIZE, Config, check_config
from rimppl.tabrim.protocol.report import LABELS, PAPER, markdown
from rimppl.tabrim.protocol.runner import Progress, Results, run
from rimppl.tabrim.protocol.seed import run_seed, stream
from rimppl.tabrim.protocol.stats import summarise

__all__ = [
    "LABELS",
    "METHODS",
    "PAPER",
    "TEST_SIZE",
    "Config",
    "Progress",
    "Results",
    "check_config",
    "markdown",
    "run",
    "run_seed",
    "stream",
    "summarise",
]
