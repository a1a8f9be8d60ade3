"""`ddtrack` command line. Each command is a module of this package with `register(subparsers)`.

Expected failures (bad parameters, bad design input, a dead peer) print one
line `ddtrack: error: ...` and exit with status 2; never a traceback.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading

from ddtrack.codegen.errors import DdtrackError

# Modules with `register(subparsers)`; each sets `func(args) -> int` on its parser.
COMMAND_MODULES = tuple(f"ddtrack.hil.cli.{m}" for m in (
    "params", "simulate", "reproduce", "hil", "tune_flc", "codegen", "bench", "fixed", "sweep"))


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors: the same one line and status as ours
        print(f"ddtrack: error: {' '.join(message.split())} (see `{self.prog} --help`)", file=sys.stderr)
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ddtrack", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


class Terminated(BaseException):
    """SIGTERM, raised like KeyboardInterrupt so that every `finally` (staging folders, worker pools) runs."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated


@contextlib.contextmanager
def _sigterm_raises():
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_command(args) -> int:
    """`args.func(args)` with the exits every command shares: 2 on a DdtrackError, 130 on SIGINT, 143 on SIGTERM;
    each with one line on stderr and no traceback."""
    try:
        with _sigterm_raises():
            return int(args.func(args) or 0)
    except DdtrackError as exc:
        print(f"ddtrack: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ddtrack: interrupted (SIGINT)", file=sys.stderr)
        return 130
    except Terminated:
        print("ddtrack: terminated (SIGTERM)", file=sys.stderr)
        return 143


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return run_command(args)


if __name__ == "__main__":
    sys.exit(main())
