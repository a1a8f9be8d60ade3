"""Options and argument parsing shared by the commands."""
from __future__ import annotations

import argparse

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
