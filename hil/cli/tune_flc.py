"""`ddtrack tune-flc`: the grid search behind the default FLC universes."""
from __future__ import annotations

import sys

from ddtrack.codegen import config as config_mod
from ddtrack.hil.cli.common import jobs_option


def register(sub) -> None:
    p = sub.add_parser("tune-flc", help="grid search of the FLC universes on the calibrated set")
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML) replacing the defaults")
    p.add_argument("--mode", default="incremental", choices=("incremental", "absolute"),
                   help="FLC output form: incremental (fuzzy-PI, V(k) = V(k-1) + out; default) or absolute")
    jobs_option(p)
    p.set_defaults(func=cmd_tune)


def cmd_tune(args) -> int:
    # The runs' modules (numpy, the loop) load here, not with the parser: `tune-flc --help` stays light.
    from ddtrack.hil.studies.reproduce import progress_printer
    from ddtrack.hil.studies.tune import ROBUST_TOL, fixed_deviation, tune

    cfg = config_mod.load(args.params)
    ranked = tune(cfg, args.mode, args.jobs, None if args.quiet else progress_printer())
    print(f"FLC ({args.mode}) universes ranked by the sum of EM over the six rows (calibrated set):")
    for score, pt in ranked[:10]:
        print(f"  sum EM {score:9.4f}  " + "  ".join(f"{k} = {v:g}" for k, v in pt.items()))
    print(f"Robustness, best first: largest |EM_fixed / EM_float - 1| over the six rows (limit {ROBUST_TOL:.1%}):")
    for score, pt in ranked:
        dev = fixed_deviation(cfg, args.mode, pt, args.jobs)
        label = ", ".join(f"{k} = {v:g}" for k, v in pt.items())
        print(f"  {label}: {dev:.3%}{'' if dev <= ROBUST_TOL else '  (chaotic: rejected)'}")
        if dev <= ROBUST_TOL:
            print(f"chosen: {label} (sum EM {score:.4f})")
            return 0
    print("no robust point in the grid", file=sys.stderr)
    return 1
