"""Fold an emission likelihood into a full conditional: P(x_i | x_-i) * P(e_i | x_i).

A Gibbs chain over P(X) reweighted by P(e | x) and a chain whose conditionals are folded with
the emission target the same posterior P(X | e); the folded chain needs no weights. ``fold``
builds the folded conditional for the two cases that have a closed form:

- a Categorical (or OneHotCategorical) conditional and a log-likelihood table (..., V) giving
  log P(e_i | x_i = v) for each of the V values;
- a Normal conditional and a Normal emission e_i ~ N(x_i, r^2), passed as ``Normal(e_i, r)``
  (conjugate: the product is Normal).

>>> import torch
>>> from torch.distributions import Categorical
>>> from rimppl import fold
>>> prior = Categorical(probs=torch.tensor([[0.5, 0.5]]))
>>> eps = 0.1   # e = 1 was observed through a channel that flips with probability eps
>>> fold(prior, torch.tensor([[eps, 1 - eps]]).log()).probs
tensor([[0.1000, 0.9000]])
"""

from __future__ import annotations

import torch
from torch.distributions import Categorical, Distribution, Normal, OneHotCategorical

from rimppl.errors import InvalidWeightError, SiteShapeError, UnsupportedSiteError
from rimppl.gaussian import Gaussian


def fold(conditional: Distribution, likelihood: torch.Tensor | Normal) -> Distribution:
    """The normalised product of a conditional and an emission likelihood (see module doc).

    ``rim.Gaussian`` counts as a Normal on either side.
    """
    if isinstance(conditional, Gaussian):
        conditional = conditional.to_distribution()
    if isinstance(likelihood, Gaussian):
        likelihood = likelihood.to_distribution()
    if isinstance(conditional, (Categorical, OneHotCategorical)):
        if not isinstance(likelihood, torch.Tensor):
            raise UnsupportedSiteError(
                "fold: a Categorical conditional needs a log-likelihood table tensor (..., V)"
            )
        logits = conditional.logits
        if likelihood.shape[-1] != logits.shape[-1]:
            raise SiteShapeError(
                f"fold: the log-likelihood table has {likelihood.shape[-1]} values per row but "
                f"the conditional has {logits.shape[-1]} categories"
            )
        _check_rows(conditional.batch_shape, likelihood.shape[:-1])
        if torch.isnan(likelihood).any() or (likelihood == float("inf")).any():
            raise InvalidWeightError("fold: the log-likelihood table holds NaN or +inf")
        joint = logits + likelihood
        impossible = (joint == float("-inf")).all(-1)
        if impossible.any():
            rows = impossible.nonzero().tolist()
            raise InvalidWeightError(
                f"fold: the evidence is impossible in {len(rows)} row(s) (first at index "
                f"{tuple(rows[0])}): the log-likelihood table is -inf at every value the "
                "conditional allows"
            )
        return type(conditional)(logits=joint)
    if isinstance(conditional, Normal) and isinstance(likelihood, Normal):
        _check_rows(conditional.batch_shape, likelihood.batch_shape)
        prec = conditional.scale.pow(-2) + likelihood.scale.pow(-2)
        loc = (
            conditional.loc * conditional.scale.pow(-2) + likelihood.loc * likelihood.scale.pow(-2)
        ) / prec
        return Normal(loc, prec.rsqrt())
    raise UnsupportedSiteError(
        f"fold has no closed form for a {type(conditional).__name__} conditional with a "
        f"{type(likelihood).__name__} likelihood; supported: Categorical/OneHotCategorical with "
        "a log-likelihood table, Normal with a Normal emission"
    )


def _check_rows(conditional: torch.Size, likelihood: torch.Size) -> None:
    """The likelihood broadcasts up to the conditional's rows, or one shared conditional (a
    single row) to the likelihood's, never both past the other: a (B, 1) emission against (B,)
    conditionals would fold every row with every other row's evidence."""
    try:
        joint = torch.broadcast_shapes(conditional, likelihood)
    except RuntimeError:
        joint = None
    if joint != conditional and not (joint == likelihood and conditional.numel() == 1):
        raise SiteShapeError(
            f"fold: the likelihood's batch shape {tuple(likelihood)} does not fit the "
            f"conditional's {tuple(conditional)}"
            + (f" (it would broadcast to {tuple(joint)})" if joint is not None else "")
            + "; give one likelihood per conditional row"
        )
