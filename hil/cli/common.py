"""Options and argument parsing shared by the commands."""
from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
from collections.abc import Callable

from ddtrack.codegen.cbuild import SIM_ARITHMETICS
from ddtrack.codegen.errors import ParamError
from ddtrack.firmware import CONTROLLER_KINDS

CONTROLLER_HELP = (f"{', '.join(CONTROLLER_KINDS[:3])} (the paper's) or {', '.join(CONTROLLER_KINDS[3:])}, each alone or "
                   "with the outer pose loop: +pose (the parameter file's pose estimate), +pose+ext (odometry fused "
                   "with an external pose fix) or +pose+odo (odometry only)")


def check_controller(option: str, name: str) -> None:
    """The one list of controller names (ddtrack.hil.sim.loop.CONTROLLER_CHOICES), for every command."""
    from ddtrack.hil.sim.loop import (
        CONTROLLER_CHOICES,  # here, not at the top: `--help` does not need the loop
    )

    if name not in CONTROLLER_CHOICES:
        raise ParamError(option, name, f"must be one of {', '.join(CONTROLLER_CHOICES)}")


def common_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML) replacing the defaults; see `ddtrack params`")
    p.add_argument("--arith", choices=SIM_ARITHMETICS, default="float",
                   help="firmware: Python float (default) or fixed point, the C firmware in process (c) or its "
                        "Cortex-M4F / M0 build on the unicorn emulator (pil-m4, pil-m0)")


def parse_start(text: str | None):
    if text is None:
        return None
    if text in ("path", "origin"):
        return text
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ParamError("--start", text, "must be 'path', 'origin' or 'x,y,theta'")
    return vals


def check_choice(name: str, value: str, choices) -> None:
    if value not in choices:
        raise ParamError(name, value, f"must be one of {', '.join(map(str, choices))}")


# Bounds of the counts every command takes (the help of each option states its bound).
MAX_STEPS = 1_000_000
MAX_JOBS = 256


def bounded_int(option: str, lo: int, hi: int):
    """An argparse `type` for an integer in [lo, hi]; the error names `option` as the user typed it."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi}], got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi}], got {text!r}")
        return v
    parse.__name__ = option
    return parse


def finite_float(option: str, lo: float = 0.0, hi: float = float("inf"), lo_open: bool = True):
    """An argparse `type` for a finite float in (lo, hi] (or [lo, hi]); the error names `option`."""
    rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = float("nan")
        ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
        if not ok:
            raise argparse.ArgumentTypeError(f"must be a finite number in {rng}, got {text!r}")
        return v
    parse.__name__ = option
    return parse


def jobs_option(p: argparse.ArgumentParser, what: str = "worker processes") -> None:
    p.add_argument("--jobs", type=bounded_int("--jobs", 1, MAX_JOBS), default=None, metavar="N",
                   help=f"{what}, 1..{MAX_JOBS} (default: one per core)")


# -- quiet and progress: all on stderr, none with -q -----------------------------------------------------------

def add_quiet(parser: argparse.ArgumentParser) -> None:
    """`-q/--quiet` on this parser and on every (sub)command under it."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        own = parser._option_string_actions.get("--quiet")
        if own is not None and "-q" not in parser._option_string_actions:  # a command's own --quiet gets -q too
            own.option_strings.insert(0, "-q")
            parser._option_string_actions["-q"] = own
        elif own is None:
            parser.add_argument("-q", "--quiet", action="store_true",
                                help="no progress or status lines on stderr (results and errors still print)")
        return
    for sp in subs:
        for child in set(sp.choices.values()):
            add_quiet(child)


def note(args, msg: str) -> None:
    """A status line on stderr, unless -q."""
    if not getattr(args, "quiet", False):
        print(msg, file=sys.stderr, flush=True)


def counter(args, what: str) -> Callable[[int, int, str], None] | None:
    """progress(i, n, text): a bar rewritten in place on a terminal, a line per step otherwise; None with -q."""
    if getattr(args, "quiet", False):
        return None
    t0 = time.perf_counter()
    tty = sys.stderr.isatty()

    def show(i: int, n: int, text: str = "") -> None:
        msg = f"{what} [{'#' * (20 * i // n):20s}] {i}/{n} {time.perf_counter() - t0:5.1f} s  {text}"
        if tty:
            print("\r" + msg[:110].ljust(110), end="" if i < n else "\n", file=sys.stderr, flush=True)
        else:
            print(msg, file=sys.stderr, flush=True)

    return show


def live_line(text: Callable[[], str], fd: int, period: float = 0.5, log_period: float = 5.0) -> Callable[[], None]:
    """Show text() on file descriptor `fd` from a daemon thread until the returned stop() is called: rewritten
    every `period` s on a terminal, a new line every `log_period` s otherwise; the last state once more at stop."""
    tty = os.isatty(fd)
    done = threading.Event()

    def write(s: str) -> None:
        try:
            os.write(fd, s.encode("utf-8", "replace"))
        except OSError:
            done.set()

    def loop() -> None:
        while not done.wait(period if tty else log_period):
            write("\r" + text()[:110].ljust(110) if tty else text() + "\n")

    th = threading.Thread(target=loop, name="ddtrack-live-line", daemon=True)
    th.start()

    def stop() -> None:
        done.set()
        th.join(1.0)
        write(("\r" + text()[:110].ljust(110) + "\n") if tty else text() + "\n")

    return stop
