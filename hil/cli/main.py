"""`ddtrack` command line. Each command is a module of this package with `register(subparsers)`.

Expected failures (bad parameters, bad design input, a dead peer) print one
line `ddtrack: error: ...` and exit with status 2; never a traceback.
"""
from __future__ import annotations

import argparse
import ast
import contextlib
import importlib
import importlib.util
import io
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
    "params", "simulate", "reproduce", "hil", "tune_flc", "codegen", "bench", "fixed", "sweep", "trajectory"))


def package_version() -> str:
    """The installed distribution's version (`ddtrack.__version__`)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ddtrack")
    except PackageNotFoundError:
        return "0+unknown"


class _Version(argparse.Action):
    """--version, looked up only when asked for (importlib.metadata would cost every command its import)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(f"ddtrack {package_version()}")
        parser.exit()


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors: the same one line and status as ours
        print(f"ddtrack: error: {' '.join(message.split())} (see `{self.prog} --help`)", file=sys.stderr)
        sys.exit(2)


def _command_help(module: str) -> tuple[str, str] | None:
    """(command, help) from the module's `sub.add_parser("name", help=...)` read from its source, so
    `ddtrack --help` lists every command without importing any (nor what they import: python-control,
    matplotlib, scipy, python-can); None when the call is not literal (the module is imported then).
    Only the call is parsed (the first ')' at which it is a whole expression): a whole module costs ms."""
    try:
        spec = importlib.util.find_spec(module)
        with open(spec.origin, encoding="utf-8") as fh:  # type: ignore[union-attr,arg-type]
            text = fh.read()
    except (OSError, AttributeError, ImportError, ValueError):
        return None
    start = text.find(".add_parser(")
    if start < 0:
        return None
    end = start
    while (end := text.find(")", end + 1)) > 0 and end - start < 2000:
        try:
            call = ast.parse("_" + text[start:end + 1], mode="eval").body
        except SyntaxError:
            continue
        if isinstance(call, ast.Call) and call.args and isinstance(call.args[0], ast.Constant):
            try:
                return call.args[0].value, next(ast.literal_eval(k.value) for k in call.keywords if k.arg == "help")
            except (ValueError, StopIteration):
                return None
        return None
    return None


DESCRIPTION = ("Tracking control of a two-wheel differential-drive robot: design, simulation, the paper's "
               "reproduction, C firmware and CAN HIL. `ddtrack COMMAND --help` gives a command's options.")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The full parser; with `argv`, only the command it names is imported and registered in full (the
    others are listed by name and help), which keeps `ddtrack --help` and every command's start-up light."""
    parser = _Parser(prog="ddtrack", description=DESCRIPTION)
    parser.add_argument("--version", action=_Version, nargs=0, help="show the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    wanted = None
    if argv is not None:
        wanted = next((a for a in argv if not a.startswith("-")), "")
    for name in COMMAND_MODULES:
        short = _command_help(name) if wanted is not None else None
        if short is not None and short[0] != wanted:
            sub.add_parser(short[0], help=short[1], add_help=False)
        else:
            importlib.import_module(name).register(sub)
    add_quiet(parser)
    return parser


class _StdoutFailed(DdtrackError):
    """Standard output cannot take the result (a full disk, a closed pipe, a read-only file)."""


def _drop_stdout() -> None:
    """What is still buffered for a standard output that fails goes to /dev/null: the interpreter's exit must not
    fail on it again."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.__stdout__.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError):
        pass


class _Stdout(io.TextIOWrapper):
    """The real standard output, whose write errors (a full disk) are one line (ddtrack: error: ...), not a
    traceback; a closed pipe stays a BrokenPipeError (a quiet exit 141)."""

    def write(self, s):
        try:
            return super().write(s)
        except BrokenPipeError:
            raise  # the reader left (`| head`): run_command ends quietly with 141
        except OSError as exc:
            _drop_stdout()
            raise _StdoutFailed(f"standard output cannot be written ({exc.strerror or exc})") from None

    def flush(self):
        try:
            return super().flush()
        except BrokenPipeError:
            raise
        except OSError as exc:
            _drop_stdout()
            raise _StdoutFailed(f"standard output cannot be written ({exc.strerror or exc})") from None


def _guard_stdout() -> None:
    out = sys.stdout
    if type(out) is not io.TextIOWrapper or out is not sys.__stdout__:
        return  # a test's capture, or already wrapped
    try:
        out.flush()
        sys.stdout = sys.__stdout__ = _Stdout(out.detach(), encoding=out.encoding, errors=out.errors,
                                              line_buffering=out.line_buffering, write_through=out.write_through)
    except (OSError, ValueError):
        pass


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
                sys.stdout.flush()  # a full disk or a closed pipe shows here, not in the interpreter's exit
                raise_pending()  # a Ctrl-C some library swallowed still ends the command as one
                return rc
            except Exception as exc:
                # A signal raised inside class creation or a C callback can come out wrapped (a RuntimeError
                # from __set_name__, an error from an import): with a signal pending, it is that signal.
                raise_pending()
                if not isinstance(exc, DdtrackError):
                    raise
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
    except BrokenPipeError:
        # stdout's reader left (`ddtrack ... | head`): end quietly as a shell tool does on SIGPIPE, and keep
        # the interpreter's exit from failing again on flushing the dead pipe.
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        rc = 141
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
    if argv is None:
        _guard_stdout()
    return run_command(argv, parse=lambda a: build_parser(sys.argv[1:] if a is None else a).parse_args(a),
                       final=argv is None)


if __name__ == "__main__":
    sys.exit(main())
