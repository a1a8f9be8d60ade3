"""`ddtrack sweep`: Monte Carlo robustness sweep over plant parameters and noise seeds."""
from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from ddtrack.codegen import config as config_mod
from ddtrack.codegen.config import TRAJECTORIES
from ddtrack.codegen.errors import ParamError
from ddtrack.firmware import ARITHMETICS
from ddtrack.hil.cli.common import CONTROLLER_HELP, check_controller, note
from ddtrack.hil.studies import report, sweep

DEFAULT_CONTROLLERS = "lqr,pid,flc,lqi,lqi+pose,lqi+pose+ext"


def register(sub) -> None:
    p = sub.add_parser("sweep", help="Monte Carlo over +-spread on J, B, Ra, La, km, kb and noise seeds: "
                                     "EM distribution per controller (table, box plot, JSON, CSV)")
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML) replacing the defaults")
    p.add_argument("--runs", type=int, default=100, help="Monte Carlo runs per controller (default 100)")
    p.add_argument("--seed", type=int, default=0, help="sweep seed: fixes every run's plant and noise (default 0)")
    p.add_argument("--controllers", default=DEFAULT_CONTROLLERS,
                   help=f"comma-separated names, each {CONTROLLER_HELP} (default {DEFAULT_CONTROLLERS})")
    p.add_argument("--trajectory", default="circle", help=f"one of {', '.join(TRAJECTORIES)} (default circle)")
    p.add_argument("--test", default="2", help="1 or 2 (default 2)")
    p.add_argument("--spread", type=float, default=0.2, help="relative half-width of the parameter draw (default 0.2)")
    p.add_argument("--set", dest="param_set", default="calibrated", help="nominal parameter set: 'calibrated' "
                                                                         "(default) or 'printed'")
    p.add_argument("--arith", choices=ARITHMETICS, default="float", help="firmware arithmetic (default float)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--out", metavar="DIR", default="out/sweep", help="output folder (default out/sweep)")
    p.add_argument("--no-figure", action="store_true", help="skip the box plot")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    cfg = config_mod.load(args.params)
    if args.test not in ("1", "2"):
        raise ParamError("--test", args.test, "must be 1 or 2")
    if args.jobs is not None and args.jobs < 1:
        raise ParamError("--jobs", args.jobs, "must be >= 1")
    spec = sweep.SweepSpec(runs=args.runs, seed=args.seed,
                           controllers=tuple(c.strip() for c in args.controllers.split(",") if c.strip()),
                           trajectory=args.trajectory, test=int(args.test), spread=args.spread,
                           param_set=args.param_set, arith=args.arith)
    for c in spec.controllers:
        check_controller("--controllers", c)
    spec.check()
    cfg.robot_set(args.param_set)
    note(args, f"ddtrack sweep: {spec.runs} runs x {len(spec.controllers)} controllers "
               f"({spec.trajectory} / Test {spec.test})")
    res = sweep.run_sweep(cfg, spec, args.jobs, None if args.quiet else sweep.progress_bar())
    text = sweep.table(res)
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.txt").write_text(text + "\n", encoding="utf-8")
    (out / "sweep.json").write_text(json.dumps(sweep.as_json(res), indent=1) + "\n", encoding="utf-8")
    rows = sweep.csv_rows(res)
    with open(out / "sweep.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writerow(report.csv_header(rows[0]))  # the names with their units
        w.writerows(rows)
    written = ["sweep.txt", "sweep.json", "sweep.csv"]
    if not args.no_figure:
        sweep.box_plot(res, out / "sweep_em.png")
        written.append("sweep_em.png")
    note(args, f"wrote {', '.join(written)} under {out}/")
    return 0
