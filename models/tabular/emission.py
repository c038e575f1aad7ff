"""Emission models P(e | x) for TabRIM: how a noisy test row e arises from clean features x.

Categorical features, three channels (``variant``):

- ``"replace"`` (default): with probability ``rate`` the value is replaced by a uniform draw
  from the feature's V codes, else kept: P(e | x) = (1 - rate) [e = x] + rate / V. This *is*
  the paper's noise protocol (:func:`rimppl.tabrim.data.table.corrupt`), so with the
  protocol's rate the posterior is exact Bayes under the true noise; it is the normalised
  symmetric channel with a per-feature eps_i = rate (V_i - 1) / V_i.
- ``"symmetric"``: P(e | x) = 1 - eps if e = x else eps / (V - 1) (normalised over e).
- ``"paper"``: w = 1 - eps if e = x else eps, the paper's Reweighter. Not normalised over e for
  V > 2; as a function of x it is the symmetric channel with a smaller match/mismatch ratio
  (1 - eps) / eps, i.e. it trusts the evidence less the more categories a feature has.

Numeric features, every variant uses the replacement channel with rate ``rate`` (``eps`` for
the other variants): P(e | x) = (1 - rate) delta(e - x) + rate / |D|, |D| the width of the
training domain. An equality test on reals carries no information (a continuous sample never
equals e), so:

- folded form (exact): x_i is drawn from the mixture of a point mass at e_i with weight
  (1 - rate) p(e_i | x_-i) and the conditional p(x_i | x_-i) with weight rate / |D|
  (:class:`PointMassMixture`);
- weighted form (approximate): the delta is smoothed to a Gaussian kernel N(e; x, h^2); the
  estimate is exact for that smoothed channel and tends to the folded one as h -> 0, at the
  price of more weight variance. Default h: 0.1 x the feature's training std, at least the
  value grid step (ages in whole years get h = 1).

Missing evidence (NaN) carries no information: its likelihood is 1 (log 0) for every x.

>>> import torch
>>> em = Emission(["categorical", "numeric"], [3, 0], rate=0.3, width=[0.0, 10.0],
...               bandwidth=[0.0, 0.5])
>>> x = torch.tensor([[1.0, 2.0]]); e = torch.tensor([[1.0, float("nan")]])
>>> em.log_likelihood(x, e).exp()          # 0.7 + 0.3 / 3, the numeric cell is missing
tensor([0.8000])
>>> em.table(e[:, 0], 0).exp()             # P(e_0 | x_0 = v) for v = 0, 1, 2
tensor([[0.1000, 0.8000, 0.1000]])
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor
from torch.distributions import Categorical, Distribution, Normal

from rimppl.fold import fold
from rimppl.tabrim.data.table import CATEGORICAL, NUMERIC, Table
from rimppl.weighted import Weighted

VARIANTS = ("replace", "symmetric", "paper")


class Emission:
    """A per-feature noise channel, batched over rows (see the module docstring).

    Args:
        kinds, cardinalities: per feature, as in the Table.
        rate: the replacement rate (``"replace"``) or eps (other variants), in (0, 1).
        variant: "replace", "symmetric" or "paper".
        width: per feature, |D| of numerics (ignored for categoricals).
        bandwidth: per feature, the Gaussian kernel h of the weighted numeric emission.
    """

    def __init__(
        self,
        kinds: Sequence[str],
        cardinalities: Sequence[int],
        rate: float,
        *,
        variant: str = "replace",
        width: Sequence[float] | None = None,
        bandwidth: Sequence[float] | None = None,
    ):
        if variant not in VARIANTS:
            raise ValueError(f"Emission(variant={variant!r}): choose one of {VARIANTS}")
        if not 0.0 < rate < 1.0:
            raise ValueError(f"Emission(rate={rate}): the noise rate must be in (0, 1)")
        f = len(kinds)
        if len(cardinalities) != f:
            raise ValueError("Emission: give one cardinality per feature")
        self.kinds, self.rate, self.variant = list(kinds), float(rate), variant
        self.categorical = torch.tensor([k == CATEGORICAL for k in kinds])  # (F,)
        self.card = torch.tensor(cardinalities, dtype=torch.float32).clamp(min=1)  # (F,)
        if (self.card[self.categorical] < 2).any():
            raise ValueError("Emission: a categorical feature needs at least 2 categories")
        numeric = ~self.categorical
        self.width = _per_feature(width, f, "width", numeric)
        self.bandwidth = _per_feature(bandwidth, f, "bandwidth", numeric)

    @classmethod
    def from_table(
        cls,
        train: Table,
        rate: float = 0.25,
        *,
        variant: str = "replace",
        bandwidth: float | Sequence[float] | None = None,
    ) -> Emission:
        """The channel of a training table's domain; ``bandwidth`` a float scales the std."""
        dom = train.domain()
        step = np.where(dom.decimals >= 0, 10.0 ** -np.maximum(dom.decimals, 0), 0.0)
        numeric = np.array([k == NUMERIC for k in train.kinds])
        width = np.where(numeric, dom.high - dom.low + step, 0.0)
        # A constant continuous feature: replacements draw the constant itself, so the
        # width never matters; any positive value keeps the channel well defined.
        width = np.where(numeric & ~(width > 0), 1.0, width)
        std = np.where(numeric, np.nanstd(np.where(numeric, train.x, 0.0), 0), 0.0)
        if bandwidth is None or np.isscalar(bandwidth):
            scale = 0.1 if bandwidth is None else float(bandwidth)
            h = np.where(numeric, np.maximum(scale * std, step), 0.0)
        else:
            h = np.asarray(bandwidth, dtype=np.float64)
        h = np.where(numeric & (h <= 0), 1e-3 * np.maximum(width, 1e-9), h)
        return cls(
            train.kinds,
            train.cardinalities().tolist(),
            rate,
            variant=variant,
            width=width.tolist(),
            bandwidth=h.tolist(),
        )

    # -- categorical cells -------------------------------------------------------------------
    def _match_mismatch(self) -> tuple[Tensor, Tensor]:
        """(F,) log P(e = x) and log P(e = v) for one v != x, per feature."""
        v, r = self.card, self.rate
        if self.variant == "replace":
            return torch.log(1 - r + r / v), torch.log(r / v)
        if self.variant == "symmetric":
            return torch.full_like(v, math.log(1 - r)), torch.log(r / (v - 1).clamp(min=1))
        return torch.full_like(v, math.log(1 - r)), torch.full_like(v, math.log(r))

    def table(self, e_i: Tensor, i: int) -> Tensor:
        """(N, V_i) log P(e_i | x_i = v) of categorical feature i, zeros where e_i is missing."""
        if not self.categorical[i]:
            raise ValueError(f"Emission.table: feature {i} is numeric; use fold()")
        match, miss = self._match_mismatch()
        codes = torch.arange(int(self.card[i]), device=e_i.device, dtype=e_i.dtype)
        out = torch.where(codes == e_i[:, None], match[i], miss[i]).to(e_i.dtype)
        return torch.where(e_i.isnan()[:, None], 0.0, out)

    # -- the weighted form ------------------------------------------------------------------
    def cell_log_likelihood(self, x: Tensor, e: Tensor) -> Tensor:
        """(N, F) log P(e_ij | x_ij), the numeric delta smoothed by the kernel; 0 if missing."""
        if x.shape != e.shape or x.shape[-1] != len(self.kinds):
            raise ValueError(
                f"Emission: x {tuple(x.shape)} and e {tuple(e.shape)} must both be "
                f"(N, {len(self.kinds)})"
            )
        match, miss = (t.to(x) for t in self._match_mismatch())
        cat = torch.where(x == e, match, miss)
        r = self.rate
        h, width = self.bandwidth.to(x), self.width.to(x)
        kernel = Normal(x, h.expand_as(x)).log_prob(torch.nan_to_num(e)) + math.log(1 - r)
        num = torch.logaddexp(kernel, (r / width).log().expand_as(x))
        out = torch.where(self.categorical.to(x.device), cat, num)
        return torch.where(e.isnan(), 0.0, out)

    def log_likelihood(self, x: Tensor, e: Tensor) -> Tensor:
        """(N,) log P(e | x), summed over features."""
        return self.cell_log_likelihood(x, e).sum(-1)

    def reweight(self, candidate: Tensor, previous: Tensor, e: Tensor) -> Weighted:
        """The weighted-form Reweighter handler: weigh the sweep's state by P(e | x)."""
        return Weighted(candidate, self.log_likelihood(candidate, e))

    # -- the folded form --------------------------------------------------------------------
    def fold(self, conditional: Distribution, e_i: Tensor, i: int) -> Distribution:
        """P(x_i | x_-i) P(e_i | x_i), normalised: exact for both kinds (module docstring)."""
        if self.categorical[i]:
            if not isinstance(conditional, Categorical):
                raise TypeError(
                    f"Emission.fold: categorical feature {i} needs a Categorical conditional, "
                    f"got {type(conditional).__name__}"
                )
            return fold(conditional, self.table(e_i, i).to(conditional.logits))
        return PointMassMixture(conditional, e_i, self.rate, float(self.width[i]))

    def replaced_probability(self, x: Tensor, e: Tensor) -> Tensor:
        """(N, F) P(cell was replaced | x, e) under the replace channel; NaN where e missing.

        The E-step of estimating the rate by EM. For a numeric cell of a folded chain, x = e
        means the point mass (kept; a replacement hits e exactly with probability 0).
        """
        v, r = self.card.to(x), self.rate
        same = (x == e).to(x.dtype)
        cat = (r / v) / ((1 - r) * same + r / v)
        out = torch.where(self.categorical.to(x.device), cat, 1.0 - same)
        return torch.where(e.isnan(), torch.nan, out)


_SCALAR = torch.Size()


class PointMassMixture(Distribution):
    """x = e with probability pi, else x ~ conditional; pi from the replacement channel.

    pi = (1 - r) p(e | x_-i) / ((1 - r) p(e | x_-i) + r / |D|): the folded posterior of a
    numeric feature under P(e | x) = (1 - r) delta(e - x) + r / |D|. Missing e: pi = 0.

    >>> import torch
    >>> d = PointMassMixture(Normal(torch.zeros(2), 1.0), torch.tensor([0.0, float("nan")]),
    ...                      rate=0.5, width=10.0)
    >>> d.point_probability            # (0.5 * 0.399) / (0.5 * 0.399 + 0.05)
    tensor([0.7996, 0.0000])
    """

    arg_constraints: dict = {}
    has_rsample = False

    def __init__(self, conditional: Distribution, e: Tensor, rate: float, width: float):
        self.conditional, self.e = conditional, e
        log_point = math.log(1 - rate) + conditional.log_prob(torch.nan_to_num(e))
        log_cont = torch.full_like(log_point, math.log(rate / width))
        pi = torch.sigmoid(log_point - log_cont)
        self.point_probability = torch.where(e.isnan(), 0.0, pi)
        super().__init__(batch_shape=e.shape, validate_args=False)

    def sample(self, sample_shape: torch.Size = _SCALAR) -> Tensor:
        draw = self.conditional.sample(sample_shape)
        point = torch.rand_like(draw) < self.point_probability
        return torch.where(point, self.e.expand_as(draw), draw)

    @property
    def mean(self) -> Tensor:
        pi = self.point_probability
        return pi * torch.nan_to_num(self.e) + (1 - pi) * self.conditional.mean


def _per_feature(values, f: int, what: str, numeric: Tensor) -> Tensor:
    if values is None:
        if numeric.any():
            raise ValueError(f"Emission: numeric features need {what}= (use from_table)")
        return torch.ones(f)
    out = torch.as_tensor(list(values), dtype=torch.float32)
    if out.shape != (f,):
        raise ValueError(f"Emission: {what} needs one value per feature ({f}), got {out.shape}")
    if (out[numeric] <= 0).any():
        raise ValueError(f"Emission: {what} must be > 0 for every numeric feature")
    return out.where(numeric, torch.ones(()))
