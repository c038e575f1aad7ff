"""The ``rimppl`` command line."""

from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="rimppl", description="Recursive Inference Machines")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("demo", help="SMC and Gibbs on problems with exact answers")
    args = parser.parse_args(argv)
    if args.command == "demo":
        from rimppl import demo

        demo.main()


if __name__ == "__main__":
    main()
