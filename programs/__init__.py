"""The RIM family as programs: TRM (SimRIM-S), HRM (SimRIM-D), RIMA, RIMformer.

Each is a ``@rim.program`` taking (x, y, z) and returning the new (y, z); what its sites
compute is the handlers' business (``rimppl.models``), what they mean the interpreter's.
"""

from .rima import rima
from .rimformer import rimformer
from .simrim import latent_update, recursion, simrim_d, simrim_s, solution_update
from .tabrim import tabrim

PROGRAMS = {"trm": simrim_s, "hrm": simrim_d, "rima": rima, "rimformer": rimformer}

__all__ = [
    "PROGRAMS",
    "latent_update",
    "recursion",
    "rima",
    "rimformer",
    "simrim_d",
    "simrim_s",
    "solution_update",
    "tabrim",
]
