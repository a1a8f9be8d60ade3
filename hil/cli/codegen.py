"""`ddtrack codegen`: C headers from the frozen design."""
from __future__ import annotations

from ddtrack.codegen import config as config_mod
from ddtrack.codegen.cgen import generate, write_outputs
from ddtrack.codegen.design import design
from ddtrack.codegen.output import check_dir

DEFAULT_OUT = "c_export/generated"


def register(sub) -> None:
    p = sub.add_parser("codegen", help="write the C headers of the frozen design")
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML) replacing the defaults")
    p.add_argument("--set", dest="param_set", default="calibrated", choices=("calibrated", "printed"))
    p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    p.set_defaults(func=cmd_codegen)


def cmd_codegen(args) -> int:
    check_dir("--out", args.out)  # before the design: a bad folder fails in a millisecond
    cfg = config_mod.load(args.params).robot_set(args.param_set)
    files = generate(design(cfg).firmware)  # all text first: a failure leaves nothing behind
    for path in write_outputs(files, args.out):
        print(f"wrote {path}")
    return 0
