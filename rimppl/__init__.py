"""rimppl: Recursive Inference Machines written as stochastic programs.

A RIM <x, y0, z0, G, S, R> is a program of ``solve`` (S), ``generate`` (G) and ``reweight`` (R)
effects, a Machine binding handlers (neural nets, conditional models, weight functions) to its
sites, and an interpreter chosen at run time: ``Unroll``, ``SMC`` or ``Gibbs``.

>>> import torch, rimppl as rim
>>> @rim.program
... def rim_loop(x, y, z, *, cycles=2, steps=2):
...     for _ in range(cycles):
...         for _ in range(steps):
...             z = rim.reweight("z", rim.solve("z", x, y, z), z)
...         y = rim.reweight("y", rim.generate("y", y, z), y)
...     return y
>>> net = torch.nn.Linear(4, 4)
>>> m = rim.Machine(rim_loop, solve=lambda x, y, z: torch.tanh(net(x + y + z)),
...                 generate=lambda y, z: torch.tanh(net(y + z)))
>>> m(torch.ones(2, 4), torch.zeros(2, 4), torch.zeros(2, 4)).shape
torch.Size([2, 4])
"""

from rimppl import _source_tree
from rimppl.errors import (
    InterpreterOptionError,
    InvalidWeightError,
    MissingHandlerError,
    RimError,
    SiteShapeError,
    UnknownInterpreterError,
    UnsupportedSiteError,
)
from rimppl.fold import fold
from rimppl.gaussian import Gaussian
from rimppl.interpreters import (
    SMC,
    Gibbs,
    GibbsResult,
    Interpreter,
    SMCResult,
    Unroll,
    WeightedResult,
    interpreter,
)
from rimppl.machine import Machine, UnusedHandlerWarning
from rimppl.primitives import generate, reweight, solve
from rimppl.program import Program, program
from rimppl.trace import Site, trace
from rimppl.weighted import Weighted

# From a source checkout's root, ./rimppl/ shadows an install and lacks models/ and programs/
# (they live at the top level): map them in from there, or say why they cannot be found.
_source_tree.install(__path__[0])

__version__ = "0.1.0"

__all__ = [
    "Gaussian",
    "Gibbs",
    "GibbsResult",
    "Interpreter",
    "InterpreterOptionError",
    "InvalidWeightError",
    "Machine",
    "MissingHandlerError",
    "Program",
    "RimError",
    "SMC",
    "SMCResult",
    "Site",
    "SiteShapeError",
    "UnknownInterpreterError",
    "Unroll",
    "UnsupportedSiteError",
    "UnusedHandlerWarning",
    "Weighted",
    "WeightedResult",
    "fold",
    "generate",
    "interpreter",
    "program",
    "reweight",
    "solve",
    "trace",
]
