"""`ddtrack` command line. Each command is a module of this package with `register(subparsers)`.

Expected failures (bad parameters, bad design input, a dead peer) print one
line `ddtrack: error: ...` and exit with status 2; never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from ddtrack.codegen.errors import DdtrackError
from ddtrack.hil.cli.common import add_quiet

# Modules with `register(subparsers)`; each sets `func(args) -> int` on its parser.
COMMAND_MODULES = tuple(f"ddtrack.hil.cli.{m}" for m in (
    "params", "simulate", "reproduce", "hil", "tune_flc", "codegen", "bench", "fixed", "sweep"))


def package_version() -> str:
    """The installed distribution's version (`ddtrack.__version__`)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ddtrack")
    except PackageNotFoundError:
        return "0+unknown"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors, same format and status
        self.print_usage(sys.stderr)
        print(f"ddtrack: error: {message}", file=sys.stderr)
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ddtrack", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"ddtrack {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    add_quiet(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except DdtrackError as exc:
        print(f"ddtrack: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ddtrack: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
