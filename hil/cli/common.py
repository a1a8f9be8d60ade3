"""Options and argument parsing shared by the commands."""
from __future__ import annotations

import argparse
import math

import numpy as np
from ddtrack.codegen.errors import ParamError
from ddtrack.firmware import ARITHMETICS


def common_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML) replacing the defaults; see `ddtrack params`")
    p.add_argument("--arith", choices=ARITHMETICS, default="float", help="firmware arithmetic (default float)")


def parse_start(text: str | None):
    if text is None:
        return None
    if text in ("path", "origin"):
        return text
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(np.isfinite(vals)):
        raise ParamError("--start", text, "must be 'path', 'origin' or 'x,y,theta'")
    return vals


def check_choice(name: str, value: str, choices) -> None:
    if value not in choices:
        raise ParamError(name, value, f"must be one of {', '.join(map(str, choices))}")


# Bounds of the counts every command takes (the help of each option states its bound).
MAX_RUNS = 100_000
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
