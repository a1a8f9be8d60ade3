"""`ddtrack params`: print the default parameter file."""
from __future__ import annotations

import sys

from ddtrack.codegen import config as config_mod


def register(sub) -> None:
    p = sub.add_parser("params", help="print the default parameter file")
    p.set_defaults(func=cmd_params)


def cmd_params(args) -> int:
    sys.stdout.write(config_mod.defaults_text())
    return 0
