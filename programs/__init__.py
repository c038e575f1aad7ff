"""The RIM family as programs: TRM (SimRIM-S), HRM (SimRIM-D), RIMA, RIMformer, TabRIM.

Each token-puzzle reasoner is a ``@rim.program`` taking (x, y, z) and returning the new (y, z);
what its sites compute is the handlers' business (``rimppl.models``), what they mean the
interpreter's. ``PROGRAMS`` names them, each with the facts a Reasoner needs to build it
(:class:`ReasonerProgram`); adding a program is one ``PROGRAMS.register`` call.

>>> PROGRAMS.names()
['hrm', 'rima', 'rimformer', 'trm']
>>> spec = PROGRAMS.build("hrm")
>>> spec.generator, spec.reweighter, spec.halting
('separate', 'identity', 'q_learning')
"""

from dataclasses import dataclass

from rimppl.program import Program
from rimppl.registry import Registry

from .rima import rima
from .rimformer import rimformer
from .simrim import latent_update, recursion, simrim_d, simrim_s, solution_update
from .tabrim import tabrim


@dataclass(frozen=True)
class ReasonerProgram:
    """A token-puzzle program and how the paper pairs it.

    program: the ``@rim.program`` (x, y, z, *, cycles, steps[, k]) -> (y, z).
    reweighter: the Reweighter used when none is named (``rimppl.models.reweighters``).
    generator: "shared" (one network f for Solver and Generator, TRM) or "separate"
        (f_L and f_H, HRM).
    halting: the default halting rule, "threshold" (TRM) or "q_learning" (HRM).
    history: whether the program keeps a history for its Reweighter (takes ``k=``).
    """

    program: Program
    reweighter: str = "identity"
    generator: str = "shared"
    halting: str = "threshold"
    history: bool = False


PROGRAMS = Registry("program")
PROGRAMS.register("trm", lambda: ReasonerProgram(simrim_s), help="TRM = SimRIM-S")
PROGRAMS.register(
    "hrm",
    lambda: ReasonerProgram(simrim_d, generator="separate", halting="q_learning"),
    help="HRM = SimRIM-D (f_L, f_H; 1-step gradient)",
)
PROGRAMS.register(
    "rima", lambda: ReasonerProgram(rima, reweighter="gated"), help="RIMA (EMA Reweighter)"
)
PROGRAMS.register(
    "rimformer",
    lambda: ReasonerProgram(rimformer, reweighter="lookback", history=True),
    help="RIMformer (k-lookback transformer Reweighter)",
)

__all__ = [
    "PROGRAMS",
    "ReasonerProgram",
    "latent_update",
    "recursion",
    "rima",
    "rimformer",
    "simrim_d",
    "simrim_s",
    "solution_update",
    "tabrim",
]
