"""`ddtrack` command line. Each command is a module of this package with `register(subparsers)`.

Expected failures (bad parameters, bad design input, a dead peer) print one
line `ddtrack: error: ...` and exit with status 2; never a traceback.
"""
from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import sys

from ddtrack.codegen.errors import DdtrackError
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
    def error(self, message: str) -> None:  # argparse's own errors, same format and status
        self.print_usage(sys.stderr)
        print(f"ddtrack: error: {message}", file=sys.stderr)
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


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The full parser; with `argv`, only the command it names is imported and registered in full (the
    others are listed by name and help), which keeps `ddtrack --help` and every command's start-up light."""
    parser = _Parser(prog="ddtrack", description=__doc__.splitlines()[0])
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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser(sys.argv[1:] if argv is None else argv)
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
