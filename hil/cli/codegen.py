"""`ddtrack codegen`: C headers from the frozen design."""
from __future__ import annotations

from pathlib import Path

from ddtrack.c_export import ROOT as C_EXPORT
from ddtrack.codegen import config as config_mod
from ddtrack.codegen.cgen import generate, write_outputs
from ddtrack.codegen.design import design
from ddtrack.codegen.errors import ParamError
from ddtrack.hil.cli.common import note

DEFAULT_OUT = "out/codegen"
COMMITTED = C_EXPORT / "generated"  # the committed headers (default parameters): only with --update-committed


def register(sub) -> None:
    p = sub.add_parser("codegen", help="write the C headers of the frozen design")
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML) replacing the defaults")
    p.add_argument("--set", dest="param_set", default="calibrated", choices=("calibrated", "printed"),
                   help="parameter set: 'calibrated' (default) or 'printed' (Table II as printed)")
    p.add_argument("--out", metavar="DIR", help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--update-committed", action="store_true",
                   help="write into the committed c_export/generated/ instead (what `make -C c_export` builds "
                        "by default; commit the result)")
    p.set_defaults(func=cmd_codegen)


def cmd_codegen(args) -> int:
    if args.update_committed and args.out is not None:
        raise ParamError("--out", args.out, "cannot be combined with --update-committed (which writes "
                                            "c_export/generated/)")
    out = COMMITTED if args.update_committed else (args.out or DEFAULT_OUT)
    cfg = config_mod.load(args.params).robot_set(args.param_set)
    files = generate(design(cfg).firmware)  # all text first: a failure leaves nothing behind
    for path in write_outputs(files, out):
        print(f"wrote {path}")
    if not args.update_committed:
        note(args, f"build the C firmware with them: make -C c_export GEN={Path(out).resolve()}")
    return 0
