"""`ddtrack trajectory export NAME`: a built-in path as a CSV path file (docs/trajectories.md)."""
from __future__ import annotations

import sys

from ddtrack.codegen import config as config_mod
from ddtrack.codegen.config import TRAJECTORIES
from ddtrack.hil.cli.common import check_choice


def register(sub) -> None:
    top = sub.add_parser("trajectory", help="path files: export a built-in path as CSV (t,x,y,theta)")
    ts = top.add_subparsers(dest="trajectory_command", required=True, parser_class=type(top))
    p = ts.add_parser("export", help="print a built-in path at the controller's period as CSV: "
                                     "`ddtrack trajectory export eight > eight.csv`")
    p.add_argument("name", metavar="NAME", help=f"one of {', '.join(TRAJECTORIES)}")
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML): its path sizes and Ts")
    p.set_defaults(func=cmd_export)


def cmd_export(args) -> int:
    # numpy: here, not with the parser (`trajectory export --help` stays light)
    from ddtrack.hil.sim import scenarios

    check_choice("NAME", args.name, TRAJECTORIES)
    sys.stdout.write(scenarios.export_csv(config_mod.load(args.params), args.name))
    return 0
