"""The dispatcher: builds the parser from ``SUBCOMMANDS`` and turns user mistakes into one line.

>>> main(["--help"])  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
SystemExit: 0
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from rimppl import __version__
from rimppl.cli.suggest import unknown_flags_message
from rimppl.errors import RimError
from rimppl.files import is_disk_full
from rimppl.registry import Registry

# name -> "module:add_parser"; each module also defines run(args).
SUBCOMMANDS = Registry("subcommand")
for _name in ("demo", "train", "presets", "eval", "plot", "tabular", "data", "pretrain"):
    SUBCOMMANDS.register(_name, f"rimppl.cli.{_name}:add_parser")


class UsageError(RimError):
    """A mistake in how the command was called: one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a bad flag is one line (with where to look), not the usage block."""

    def error(self, message: str):
        raise UsageError(f"{message} (see {self.prog} --help)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rimppl", description="Recursive Inference Machines")
    parser.add_argument("--version", action="version", version=f"rimppl {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of errors, not one line"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            add = SUBCOMMANDS.get(name)
        except ImportError as err:  # one broken subcommand must not take the others down
            p = sub.add_parser(name, help=f"(unavailable: {err})")
            p.set_defaults(_module=None, _import_error=f"{err}")
            continue
        p = add(sub)
        p.set_defaults(_module=f"rimppl.cli.{name}")
    return parser


# The exit status of a command whose reader stopped early (``rimppl presets | head``): what a
# process killed by SIGPIPE reports (``yes | head``), which Python (ignoring SIGPIPE) is not.
BROKEN_PIPE_STATUS = 128 + 13


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit status (0, 2: a user's mistake, 130: interrupted, 141: the
    reader of stdout closed it early: the command stops quietly, as ``head`` expects)."""
    try:
        try:
            code = _dispatch(argv)
        except SystemExit:  # --help, --version: their text may still be in the buffer
            sys.stdout.flush()
            raise
        sys.stdout.flush()  # a closed pipe raises here, not in the interpreter's flush at exit
        return code
    except BrokenPipeError:
        # the buffer still holds text: point stdout at devnull so the flush at exit succeeds
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return BROKEN_PIPE_STATUS


def _dispatch(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        parser = build_parser()
        args, extra = parser.parse_known_args(argv)
        if extra and args.command == "train":  # most settings are --set keys, not flags
            raise UsageError(unknown_flags_message(extra))
        if extra:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
    except UsageError as err:
        command = next((a for a in argv if a in SUBCOMMANDS), None)
        print(f"rimppl{' ' + command if command else ''}: error: {one_line(err)}", file=sys.stderr)
        return 2
    if args._module is None:
        print(
            f"rimppl {args.command}: error: cannot load this command ({args._import_error})",
            file=sys.stderr,
        )
        return 2
    module = importlib.import_module(args._module)
    try:
        module.run(args)
    except (
        RimError,
        FileNotFoundError,
        IsADirectoryError,
        NotADirectoryError,
        PermissionError,
    ) as err:
        if args.debug:
            raise
        print(f"rimppl {args.command}: error: {one_line(err)}", file=sys.stderr)
        return 2
    except OSError as err:  # a full disk is the user's to fix; other OS errors are bugs
        if args.debug or not is_disk_full(err):
            raise
        where = f" (writing {err.filename})" if err.filename else ""
        print(
            f"rimppl {args.command}: error: the disk is full{where}: free space, then run the "
            "same command again",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt as err:  # a command may say what was kept and how to go on
        detail = f": {one_line(err)}" if str(err) else ""
        print(f"rimppl {args.command}: interrupted{detail}", file=sys.stderr)
        return 130
    return 0


def one_line(err: BaseException) -> str:
    text = str(err) or type(err).__name__
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        text = f"{err.strerror}: {err.filename}"
    return " ".join(text.split())


def console() -> None:
    """The ``rimppl`` console script."""
    sys.exit(main())


if __name__ == "__main__":
    sys.exit(main())
