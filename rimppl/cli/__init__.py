"""The ``rimppl`` command line: one module per subcommand.

Each subcommand module defines ``add_parser(subparsers)`` and ``run(args)``; ``SUBCOMMANDS``
names them (imported lazily, so ``rimppl --help`` loads no torch-heavy code it does not need).
A user's mistake (:class:`~rimppl.errors.RimError`, :class:`UsageError`) ends in one line
naming the problem and the fix, with exit status 2; ``--debug`` shows the traceback instead.

rimppl demo                                  # train a small reasoner, run it under SMC
rimppl train --task sudoku --preset sudoku4-cpu --out runs/s4
rimppl eval --checkpoint runs/s4/checkpoint.safetensors --sup-steps 8
rimppl plot runs/s4
rimppl tabular --dataset cleveland --seeds 10
python -m rimppl --help
"""

from rimppl.cli.app import main

__all__ = ["main"]
