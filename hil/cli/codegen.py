"""`ddtrack codegen`: C headers from the frozen design."""
from __future__ import annotations

from pathlib import Path

from ddtrack.c_export import ROOT as C_EXPORT
from ddtrack.codegen import config as config_mod
from ddtrack.codegen.errors import ParamError
from ddtrack.codegen.defaults import LUT_SUB, LUT_WORD
from ddtrack.codegen.output import check_dir
from ddtrack.hil.cli.common import bounded_int, note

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
    p.add_argument("--trig-bits", type=bounded_int("--trig-bits", 2, 16), default=None, metavar="B",
                   help="sine table of 2^B intervals per quarter wave, 2..16 (default: the smallest with error <= 2^-27, 6)")
    p.add_argument("--lut-sub", type=bounded_int("--lut-sub", 1, 64), default=LUT_SUB, metavar="N",
                   help=f"FLC LUT cells per membership-function interval, 1..64 (default {LUT_SUB}: 37 x 37 nodes)")
    p.add_argument("--lut-word", type=int, default=LUT_WORD, choices=(16, 32),
                   help=f"FLC LUT entry width in bits (default {LUT_WORD})")
    p.set_defaults(func=cmd_codegen)


def cmd_codegen(args) -> int:
    # The design tooling (python-control, scipy) loads here, not with the parser: `codegen --help` stays light.
    from ddtrack.codegen.cgen import generate, write_outputs
    from ddtrack.codegen.design import design
    from ddtrack.codegen.scaling import FixedOptions

    if args.update_committed and args.out is not None:
        raise ParamError("--out", args.out, "cannot be combined with --update-committed (which writes "
                                            "c_export/generated/)")
    out = COMMITTED if args.update_committed else (DEFAULT_OUT if args.out is None else args.out)
    check_dir("--out", out)  # before the design: a bad folder fails in a millisecond
    cfg = config_mod.load(args.params).robot_set(args.param_set)
    opt = FixedOptions(trig_bits=args.trig_bits, lut_sub=args.lut_sub, lut_word=args.lut_word)
    files = generate(design(cfg, opt).firmware)  # all text first: a failure leaves nothing behind
    for path in write_outputs(files, out):
        print(f"wrote {path}")
    if not args.update_committed:
        try:  # the sources' folder as the user can type it: c_export in a clone, site-packages otherwise
            src = C_EXPORT.resolve().relative_to(Path.cwd().resolve())
        except ValueError:
            src = C_EXPORT.resolve()
        note(args, f"build the C firmware with them: make -C {src} GEN={Path(out).resolve()}")
    return 0
