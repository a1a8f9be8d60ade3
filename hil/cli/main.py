"""`ddtrack` command line. Each command is a module of this package with `register(subparsers)`.

Expected failures (bad parameters, bad design input, a dead peer) print one
line `ddtrack: error: ...` and exit with status 2; never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading

from ddtrack.codegen.errors import DdtrackError
from ddtrack.codegen.output import (
    Terminated,
    clear_pending,
    interruptible,
    raise_pending,
)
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
    def error(self, message: str) -> None:  # argparse's own errors: the same one line and status as ours
        print(f"ddtrack: error: {' '.join(message.split())} (see `{self.prog} --help`)", file=sys.stderr)
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ddtrack", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"ddtrack {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    add_quiet(parser)
    return parser


def run_command(args, parse=None, final: bool = False) -> int:
    """`args.func(args)` with the exits every command shares: 2 on a DdtrackError, 130 on SIGINT, 143 on SIGTERM;
    each with one line on stderr and no traceback. With `parse`, `args` are first parsed by it (inside the same
    handling: a Ctrl-C while the commands' modules are imported ends the same way). `final` (the real command
    line, not a test calling main(argv)): once the result is known, later signals are ignored, so one arriving
    while the interpreter exits cannot turn a finished command into a silent death by signal."""
    rc = None
    try:
        with interruptible():
            try:
                if parse is not None:
                    args = parse(args)  # argparse's --help, --version and errors exit (SystemExit) from here
                rc = int(args.func(args) or 0)
                raise_pending()  # a Ctrl-C some library swallowed still ends the command as one
                return rc
            except DdtrackError as exc:
                print(f"ddtrack: error: {exc}", file=sys.stderr)
                rc = 2
                return rc
    except KeyboardInterrupt:
        clear_pending()
        print("ddtrack: interrupted (SIGINT)", file=sys.stderr)
        rc = 130
        return rc
    except Terminated:
        clear_pending()
        print("ddtrack: terminated (SIGTERM)", file=sys.stderr)
        rc = 143
        return rc
    finally:
        if final and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            if rc in (130, 143):
                # Not through the interpreter's exit: a KeyboardInterrupt that a library swallowed during an
                # import leaves CPython set to kill itself with SIGINT at exit, and the executors' atexit joins
                # have nothing left to join. The outputs are cleaned up by now.
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(rc)


def main(argv: list[str] | None = None) -> int:
    return run_command(argv, parse=lambda a: build_parser().parse_args(a), final=argv is None)


if __name__ == "__main__":
    sys.exit(main())
