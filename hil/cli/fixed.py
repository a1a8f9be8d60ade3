"""`ddtrack fixed`: the fixed-point design (Q formats, headroom, quantized gains, bounds)."""
from __future__ import annotations

import json

from ddtrack.codegen import config as config_mod
from ddtrack.codegen.errors import ParamError
from ddtrack.hil.cli.common import counter, jobs_option, note

DOCS = "docs/fixed_point.md"  # committed; relative to the repository root, where the command runs
DOC_BLOCK = "fixed:compare"  # docblocks: `<!-- ddtrack: fixed:compare -->` before its fenced block


def register(sub) -> None:
    p = sub.add_parser("fixed", help="print the fixed-point scaling: Q formats, headroom proofs, gains, error bounds")
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML) replacing the defaults")
    p.add_argument("--set", dest="param_set", default="calibrated", help="'calibrated' (default) or 'printed'")
    p.add_argument("--no-lut-bound", action="store_true", help="skip the LUT bound (its verification takes seconds)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--compare", action="store_true",
                   help="also run the 18 cases, and the LQI and the outer-loop controllers on the 6 rows, in float, "
                        "fixed and fixed with the FLC LUT, and print the EM differences")
    p.add_argument("--update-docs", action="store_true",
                   help=f"with --compare: also rewrite the closed-loop table of the committed {DOCS} "
                        "(calibrated set, default parameters; run from the repository root and commit the result)")
    p.add_argument("--lut-seeds", type=int, metavar="N", default=0,
                   help="also run the FLC LUT and exact paths on the six paper cases over N noise seeds, and "
                        "print the spread of EM and the paired LUT/exact ratio")
    jobs_option(p, "worker processes for --compare and --lut-seeds")
    p.set_defaults(func=cmd_fixed)


def cmd_fixed(args) -> int:
    # The design tooling (python-control, scipy) loads here, not with the parser: `fixed --help` stays light.
    from ddtrack.codegen.design import design
    from ddtrack.hil.studies import docblocks
    from ddtrack.hil.studies.fixed import compare, compare_text, facts, lut_seeds, lut_seeds_text, text
    from ddtrack.hil.studies.reproduce import PARAM_SETS

    if args.jobs is not None and not (args.compare or args.lut_seeds):
        raise ParamError("--jobs", args.jobs, "applies only with --compare or --lut-seeds (nothing else runs in workers)")
    if not 0 <= args.lut_seeds <= 1000:
        raise ParamError("--lut-seeds", args.lut_seeds, "must lie in 0..1000")
    cfg = config_mod.load(args.params)
    if args.param_set not in PARAM_SETS:
        raise ParamError("--set", args.param_set, f"must be one of {', '.join(PARAM_SETS)}")
    if args.update_docs:
        for opt, val, bad in (("--compare", False, not args.compare), ("--params", args.params, args.params is not None),
                              ("--set", args.param_set, args.param_set != "calibrated"), ("--json", True, args.json)):
            if bad:
                raise ParamError(opt, val, f"--update-docs needs --compare on the calibrated defaults, as {DOCS} shows")
        docblocks.check_doc(DOCS, (DOC_BLOCK,))
    d = design(cfg.robot_set(args.param_set))
    if not args.no_lut_bound:
        note(args, "ddtrack fixed: verifying the FLC LUT error bound")
    f = facts(d, lut=not args.no_lut_bound)
    if args.compare:
        f["em"] = compare(cfg, args.param_set, args.jobs, counter(args, "ddtrack fixed --compare:"))
    if args.lut_seeds:
        f["lut_seeds"] = lut_seeds(cfg, args.param_set, args.lut_seeds, args.jobs)
    print(json.dumps(f, indent=2) if args.json else text(d, f) + ("\n\n" + compare_text(f["em"]) if args.compare else "")
          + ("\n\n" + lut_seeds_text(f["lut_seeds"]) if args.lut_seeds else ""))
    if args.update_docs:
        note(args, f"wrote the closed-loop table of {docblocks.update_doc(DOCS, {DOC_BLOCK: compare_text(f['em'])})}")
    return 0
