"""`ddtrack sweep`: Monte Carlo robustness sweep over plant parameters and noise seeds."""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from ddtrack.codegen import config as config_mod
from ddtrack.codegen.config import TRAJECTORIES
from ddtrack.codegen.errors import ParamError
from ddtrack.codegen.output import OutputDir, check_dir
from ddtrack.firmware import ARITHMETICS
from ddtrack.hil.cli.common import CONTROLLER_HELP, bounded_int, check_controller, finite_float, jobs_option, note
from ddtrack.hil.studies.limits import MAX_RUNS, MAX_SEED

DEFAULT_CONTROLLERS = "lqr,pid,flc,lqi,lqi+pose,lqi+pose+ext,lqg+pose+ext,lqgi+pose+ext"


def register(sub) -> None:
    p = sub.add_parser("sweep", help="Monte Carlo over +-spread on J, B, Ra, La, km, kb and noise seeds: "
                                     "EM distribution per controller (table, box plot, JSON, CSV)")
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML) replacing the defaults")
    p.add_argument("--runs", type=bounded_int("--runs", 1, MAX_RUNS), default=100, metavar="N",
                   help=f"Monte Carlo runs per controller, 1..{MAX_RUNS} (default 100)")
    p.add_argument("--seed", type=bounded_int("--seed", 0, MAX_SEED), default=0, metavar="N",
                   help="sweep seed: fixes every run's plant and noise (default 0)")
    p.add_argument("--controllers", default=DEFAULT_CONTROLLERS,
                   help=f"comma-separated names, each {CONTROLLER_HELP} (default {DEFAULT_CONTROLLERS})")
    p.add_argument("--trajectory", help=f"one of {', '.join(TRAJECTORIES)} or a CSV path file (header t,x,y[,theta], "
                                        "docs/trajectories.md); default: the parameter file's [trajectory] file, "
                                        "else circle")
    p.add_argument("--test", default="2", help="1 or 2 (default 2)")
    p.add_argument("--spread", type=finite_float("--spread", 0.0, 0.99, lo_open=False), default=0.2, metavar="X",
                   help="relative half-width of the parameter draw, 0..0.99 (default 0.2)")
    p.add_argument("--set", dest="param_set", default="calibrated", help="nominal parameter set: 'calibrated' "
                                                                         "(default) or 'printed'")
    p.add_argument("--arith", choices=ARITHMETICS, default="float", help="firmware arithmetic (default float)")
    jobs_option(p)
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run on Dask instead of local processes: a scheduler address (tcp://host:8786) or "
                        "'local[:N]' for a cluster of N worker processes on this machine (docs/beyond.md)")
    p.add_argument("--out", metavar="DIR", default="out/sweep", help="output folder (default out/sweep)")
    p.add_argument("--no-figure", action="store_true", help="skip the box plot")
    p.add_argument("--strict", action="store_true", help="a path beyond the motor is an error (exit 2), any run whose "
                                                         "verdict is not OK exit 3")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    # numpy, the loop and the study load here, not with the parser: `sweep --help` stays light.
    from ddtrack.hil.sim import metrics, scenarios
    from ddtrack.hil.studies import report, sweep

    check_dir("--out", args.out)
    cfg = config_mod.load(args.params)
    if args.test not in ("1", "2"):
        raise ParamError("--test", args.test, "must be 1 or 2")
    traj = args.trajectory or (cfg.trajectory.file if cfg.trajectory is not None else "circle")
    if args.dask is not None:
        if args.jobs is not None:
            raise ParamError("--jobs", args.jobs, "does not apply with --dask (the cluster has its workers)")
        from ddtrack.hil.studies import dask_sweep

        dask_sweep.parse(args.dask)
    spec = sweep.SweepSpec(runs=args.runs, seed=args.seed,
                           controllers=tuple(c.strip() for c in args.controllers.split(",") if c.strip()),
                           trajectory=traj, test=int(args.test), spread=args.spread,
                           param_set=args.param_set, arith=args.arith)
    for c in spec.controllers:
        check_controller("--controllers", c)
    spec.check()
    nominal = cfg.robot_set(args.param_set)
    # The path is read and checked before any run (a bad file: one-line error, exit 2).
    scenarios.check_reachable(nominal, scenarios.build(nominal, traj, spec.test), args.strict,
                              lambda m: print(m, file=sys.stderr))
    note(args, f"ddtrack sweep: {spec.runs} runs x {len(spec.controllers)} controllers "
               f"({spec.trajectory} / Test {spec.test})")
    res = sweep.run_sweep(cfg, spec, args.jobs, None if args.quiet else sweep.progress_bar(), dask=args.dask)
    text = sweep.table(res)
    print(text)
    with OutputDir(args.out) as out:  # staged beside --out, moved into place at the end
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
    out = Path(args.out)
    note(args, f"wrote {', '.join(written)} under {out}/")
    if args.strict and any(n for c in spec.controllers for v, n in sweep.verdict_counts(res, c).items()
                           if v != metrics.OK):
        return 3
    return 0
