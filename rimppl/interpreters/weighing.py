"""The weighing of sites, one implementation for SMC and Gibbs (and any interpreter that
weighs rows): what a site's log-weight increment is, and the arithmetic that keeps it exact.

Weights. A reweight handler's :class:`~rimppl.Weighted` log-weight and an observed
``pyro.sample`` site's ``log_prob`` are a site's log-weight increment: one entry per batch row
(extra dims of an observed site are summed), masked by ``poutine.mask`` (a masked entry adds 0,
whatever its value) and multiplied by ``poutine.scale``. Increments are normalised per problem
by their maximum before they meet the running weights, so a constant added to every row of a
problem changes the log-evidence by that constant and nothing else, whatever its size.

Failure. A problem whose rows all have log-weight -inf is impossible: its log-evidence is -inf,
its estimate NaN and ``failed`` marks it; a NaN or +inf log-weight fails its problem the same
way (log-evidence NaN) or, with ``on_nan="raise"``, raises :class:`~rimppl.errors.
InvalidWeightError` naming the site and the problems. The other problems of a batch are
computed as if the failed one were not there.

>>> import torch
>>> inc, m = shift_by_max(torch.tensor([[1e6, 1e6 - 1.0], [-math.inf, -math.inf]]))
>>> inc.tolist(), m.tolist()     # the shift goes to the log-evidence, exactly
([[0.0, -1.0], [-inf, -inf]], [[1000000.0], [0.0]])
>>> failure_value(torch.tensor([-math.inf, math.nan]))
tensor([-inf, nan])
"""

from __future__ import annotations

import math
from typing import Any

import torch

from rimppl.errors import InvalidWeightError, SiteShapeError, UnsupportedSiteError
from rimppl.interpreters.containers import hidden_rows
from rimppl.interpreters.messenger import InterpreterMessenger

ON_NAN = ("fail", "raise")


class WeighingMessenger(InterpreterMessenger):
    """An interpreter that weighs rows: SMC (rows = particles) and Gibbs (rows = chains).

    Latent ``pyro.sample`` sites are sampled, observed ones scored; every weighted site's
    increment reaches :meth:`weigh` as one (rows,) tensor, checked, masked and scaled.
    Subclasses set ``who`` and ``row_kind`` (for error messages) and define ``problems`` (B,
    the batch of problems the rows belong to, problem-major) and ``weigh``.
    """

    who = "interpreter"
    row_kind = "row"

    def __init__(self, n_rows: int, on_nan: str) -> None:
        super().__init__()
        self.n_rows = n_rows
        self.on_nan = on_nan

    def _own(self, msg: dict, value: Any) -> Any:
        """Hook: what the interpreter does with a computed value (SMC tracks it)."""
        return value

    def _reachable(self, msg: dict, obj: Any) -> None:
        """Refuse rows that resampling could not move: tensors inside a plain object."""
        refuse_hidden_rows(
            f"{msg['type']} site {msg['name']!r}", obj, self.n_rows, self.who, self.row_kind
        )

    def _pyro_sample(self, msg: dict) -> None:
        if msg["is_observed"]:
            msg["log_weight"] = msg["fn"].log_prob(msg["value"])
        else:
            msg["value"] = self._own(msg, msg["fn"](*msg["args"], **msg["kwargs"]))
        msg["done"] = True

    # Post-step: every handler's scale and mask has been applied to the message by now.
    def _pyro_post_reweight(self, msg: dict) -> None:
        lw = msg["log_weight"] if "log_weight" in msg else None
        if lw is not None:
            lw = site_log_weight(msg, lw, self.n_rows, self.who, self.row_kind)
            if self.on_nan == "raise":
                raise_on_invalid(msg, lw, self.problems)
            self.weigh(msg, lw)

    _pyro_post_sample = _pyro_post_reweight

    @property
    def problems(self) -> int:
        raise NotImplementedError

    def weigh(self, msg: dict, lw: torch.Tensor) -> None:
        """Add one site's (rows,) log-weight increment to the interpreter's weights."""
        raise NotImplementedError


def refuse_hidden_rows(
    where: str,
    obj: Any,
    rows: int,
    who: str,
    row_kind: str,
    harm: str | None = None,
) -> None:
    """Raise :class:`~rimppl.errors.SiteShapeError` naming ``where`` when ``obj`` holds (rows,
    ...) tensors inside an object of a plain class (:func:`~rimppl.interpreters.containers.
    hidden_rows`): the interpreter cannot reach them, so ``harm`` (default: resampling would
    leave them on the old rows)."""
    hidden = hidden_rows(obj, rows)
    if hidden:
        harm = harm or f"resampling would leave them on the old {row_kind}s"
        raise SiteShapeError(
            f"{where}: {', '.join(hidden)} holds {row_kind} rows inside an object {who} cannot "
            f"look into, so {harm}; make the class a @dataclass or a NamedTuple (or pass a "
            "plain dict, list or tuple, or the tensors themselves)"
        )


def weight_outside_reweight(msg: dict) -> UnsupportedSiteError:
    """A solve/generate handler returned :class:`~rimppl.Weighted`: only reweight sites weigh,
    so its log-weight would be dropped without a word."""
    return UnsupportedSiteError(
        f"{msg['type']} site {msg['name']!r}: its handler returned rim.Weighted, whose "
        "log-weight only a reweight site adds; return the value here and weigh it at a "
        f"rim.reweight site (e.g. rim.reweight({msg['name']!r}, value, previous))"
    )


def site_log_weight(msg: dict, lw: Any, n_rows: int, who: str, row_kind: str) -> torch.Tensor:
    """A site's log-weight increment as one (n_rows,) tensor: checked, masked, scaled, summed."""
    if not isinstance(lw, torch.Tensor) or lw.dim() == 0 or lw.shape[0] != n_rows:
        got = tuple(lw.shape) if isinstance(lw, torch.Tensor) else type(lw).__name__
        raise SiteShapeError(
            f"{msg['type']} site {msg['name']!r}: {who} needs one log-weight per {row_kind} "
            f"row, shape ({n_rows},); got {got}"
        )
    _check_trailing(msg, lw, n_rows)
    if lw.dtype == torch.bool:  # True / False would read as log-weights 1 / 0
        raise SiteShapeError(
            f"{msg['type']} site {msg['name']!r}: a bool log-weight is ambiguous (True would "
            "weigh e^1, False e^0); for an indicator weight pass "
            "torch.where(ok, 0.0, -math.inf), -inf marking impossible rows"
        )
    if not lw.is_floating_point():
        lw = lw.to(torch.get_default_dtype())
    mask = msg["mask"]
    if mask is not None:
        lw = torch.where(_align(mask, lw, msg, "mask"), lw, 0.0)
    scale = msg["scale"]
    if not (type(scale) is float and scale == 1.0):
        lw = lw * _align(scale, lw, msg, "scale")
    if lw.dim() > 1:
        lw = lw.reshape(n_rows, -1).sum(-1)  # event dims of an observed sample site
    return lw


def _check_trailing(msg: dict, lw: torch.Tensor, n_rows: int) -> None:
    """Dims after the rows: a reweight handler's log-weight has none (size-1 dims aside); an
    observed sample site's log-probability has its distribution's batch shape or the value's
    leading dims (the extra dims are summed as event dims), never more. A (rows, rows)
    log-weight is the broadcasting slip of a (rows, 1) against a (rows,) tensor; summed, it
    would weigh every row by every other row's data."""
    if lw.dim() == 1:
        return
    if msg["type"] == "sample":
        value, batch = msg["value"], tuple(getattr(msg["fn"], "batch_shape", ()))
        shape = tuple(value.shape) if isinstance(value, torch.Tensor) else ()
        if tuple(lw.shape) in (batch, shape[: lw.dim()]):
            return
        expected = f"the distribution's batch shape {batch}"
    else:
        if all(d == 1 for d in lw.shape[1:]):
            return
        expected = f"({n_rows},)"
    raise SiteShapeError(
        f"{msg['type']} site {msg['name']!r}: a log-weight of shape {tuple(lw.shape)} where "
        f"{expected} was expected: was a ({n_rows}, 1) tensor broadcast against a ({n_rows},) "
        "one? Give one log-weight per row (sum the other dims yourself)"
    )


def _align(factor: Any, lw: torch.Tensor, msg: dict, what: str) -> Any:
    """A mask or scale against a (rows, ...) log-weight: scalars as they are, tensors whose
    dim 0 is the rows aligned on the left, anything else broadcast from the right."""
    if not isinstance(factor, torch.Tensor):
        return factor
    factor = factor.to(lw.device)
    if factor.dim() > 0 and factor.shape[0] == lw.shape[0] and factor.dim() <= lw.dim():
        factor = factor.reshape(factor.shape + (1,) * (lw.dim() - factor.dim()))
    try:
        ok = torch.broadcast_shapes(factor.shape, lw.shape) == lw.shape
    except RuntimeError:
        ok = False
    if not ok:
        raise SiteShapeError(
            f"{msg['type']} site {msg['name']!r}: a poutine.{what} of shape "
            f"{tuple(factor.shape)} does not fit the log-weight of shape {tuple(lw.shape)}; "
            "give one entry per row (or a scalar)"
        )
    return factor


def raise_on_invalid(msg: dict, lw: torch.Tensor, problems: int) -> None:
    """on_nan="raise": name the site and the problems with a NaN or +inf log-weight."""
    bad = lw.isnan() | (lw == math.inf)
    if bool(bad.any()):
        which = bad.view(problems, -1).any(-1).nonzero().flatten().tolist()
        raise InvalidWeightError(
            f"{msg['type']} site {msg['name']!r}: NaN or +inf log-weight in problem(s) "
            f"{which}; a log-weight must be a number or -inf (an impossible row). Fix the "
            "weight function, or run with on_nan='fail' to mark such problems failed"
        )


# -- per-problem normalisation ---------------------------------------------------------------
def shift_by_max(inc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(inc - m, m) with m (B, 1) the per-problem maximum, 0 where it is not finite.

    Adding the shifted increments to normalised log-weights keeps their precision whatever
    the increments' size; m goes to the log-evidence.
    """
    m = torch.nan_to_num(inc.amax(-1, keepdim=True), nan=0.0, posinf=0.0, neginf=0.0)
    return inc - m, m


def failure_value(lse: torch.Tensor) -> torch.Tensor:
    """The log-evidence of a failed problem: -inf when every row was -inf, NaN otherwise."""
    return torch.where(lse == -math.inf, -math.inf, math.nan)
