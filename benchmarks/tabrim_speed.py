"""TabRIM speed: the whole noisy test set of one dataset and seed as one batched Gibbs run vs
the same TabRIM computation one test row at a time, side by side in one run.

Both contenders fit nothing (the backend is fitted once, outside the timing) and run the same
chains, sweeps and handlers; only the batching differs. The sweeps (5 burn-in + 10 kept) and
the sklearn target model (C = 1) are the first defaults', pinned here (``FIRST``), so a rerun
measures what the first one did whatever the library's defaults are now.

    python benchmarks/tabrim_speed.py                          # Cleveland, sklearn, folded
    python benchmarks/tabrim_speed.py --dataset ljubljana --form weighted --chains 10
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from _timing import median_times, parse_with_threads  # noqa: E402

from rimppl.models.tabular.conditionals import get_backend  # noqa: E402
from rimppl.models.tabular.emission import Emission  # noqa: E402
from rimppl.tabrim.data.sources import Source, load  # noqa: E402
from rimppl.tabrim.data.table import corrupt, stratified_split  # noqa: E402
from rimppl.tabrim.machine import LEGACY_GIBBS, tabrim_predict  # noqa: E402

# the first defaults' sweeps and sklearn target (module doc); the chains are --chains
FIRST = {"burn_in": LEGACY_GIBBS["burn_in"], "samples": LEGACY_GIBBS["samples"]}
FIRST_BACKEND_OPTIONS = {"sklearn": {"target_C": 1.0}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="cleveland", choices=["cleveland", "ljubljana"])
    parser.add_argument("--backend", default="sklearn")
    parser.add_argument("--form", default="folded", choices=["folded", "weighted"])
    parser.add_argument("--chains", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--data", default=None)
    args = parse_with_threads(parser)

    table = load(Source(dataset=args.dataset, data=args.data))[0]
    train, test = stratified_split(table, 0.25, seed=0)
    fitted = get_backend(args.backend, **FIRST_BACKEND_OPTIONS.get(args.backend, {})).fit(train)
    noisy, _ = corrupt(test, 0.25, rng=0, domain=train.domain())
    noisy = torch.tensor(noisy, dtype=torch.float32)
    emission = Emission.from_table(train, 0.25)
    opts = dict(fill=train, form=args.form, chains=args.chains, min_ess=0.0, **FIRST)

    def batched():
        return tabrim_predict(fitted, emission, noisy, **opts)[0]

    def per_row():  # the straightforward loop the batched run replaces
        return torch.cat([tabrim_predict(fitted, emission, row[None], **opts)[0] for row in noisy])

    torch.manual_seed(0)
    t = median_times({"batched": batched, "per-row loop": per_row}, args.repeats)
    print(
        f"TabRIM on {args.dataset} ({len(test)} noisy test rows, {train.n_features} features), "
        f"{args.backend} backend, {args.form}, {args.chains} chain(s), {FIRST['burn_in']} burn-in "
        f"+ {FIRST['samples']} kept sweeps, {torch.get_num_threads()} thread(s)"
    )
    for name, sec in t.items():
        print(f"  {name:<13} {sec * 1e3:9.1f} ms")
    print(f"  per-row / batched = {t['per-row loop'] / t['batched']:.1f}x")


if __name__ == "__main__":
    main()
