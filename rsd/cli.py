"""The `rsd` command line. Each subcommand is a thin layer over a Python function.

    rsd smoke      a short end-to-end check of the installation (seconds)
    rsd version    print the package and core versions
"""

from __future__ import annotations

import argparse
import sys

from rsd import smoke as smoke_mod


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rsd", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("smoke", help="short end-to-end check of the installation")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sub.add_parser("version", help="print versions")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "smoke":
        return smoke_mod.run(seed=args.seed)
    if args.command == "version":
        import rsd
        from rsd import _core

        print(f"rsd {rsd.__version__} (core {_core.__version__})")
        return 0
    parser.print_help(sys.stderr)
    return 2
