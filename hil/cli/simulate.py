"""`ddtrack simulate`: one case, its metrics, optionally its time series."""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from ddtrack.codegen import config as config_mod
from ddtrack.codegen.config import TRAJECTORIES
from ddtrack.hil.cli.common import CONTROLLER_HELP, check_choice, check_controller, common_options, parse_start
from ddtrack.hil.studies import beyond, report, reproduce


def register(sub) -> None:
    p = sub.add_parser("simulate", help="run one case and print its metrics")
    common_options(p)
    p.add_argument("--controller", required=True,
                   help=CONTROLLER_HELP)
    p.add_argument("--trajectory", required=True, help=f"one of {', '.join(TRAJECTORIES)}")
    p.add_argument("--test", required=True, help="1 (no load torque) or 2 (the paper's load torques)")
    p.add_argument("--set", dest="param_set", default="calibrated", help="'calibrated' (default) or 'printed'")
    p.add_argument("--start", help="'path', 'origin' or 'x,y,theta' (default: the parameter file's)")
    p.add_argument("--out", metavar="DIR", help="also write the time series (CSV), the metrics (JSON) and the figure (PNG: path, wheel speeds, "
                        "torques) into DIR")
    p.set_defaults(func=cmd_simulate)


def cmd_simulate(args) -> int:
    cfg = config_mod.load(args.params)
    check_controller("--controller", args.controller)
    check_choice("--trajectory", args.trajectory, TRAJECTORIES)
    check_choice("--test", args.test, ("1", "2"))
    check_choice("--set", args.param_set, reproduce.PARAM_SETS)
    task = reproduce.Task(args.param_set, args.trajectory, int(args.test), args.controller, args.arith,
                          start=parse_start(args.start), keep_record=bool(args.out))
    t0 = time.perf_counter()
    row = reproduce.run_task((cfg, task))
    dt = time.perf_counter() - t0
    d = row.as_dict()
    print(f"{task.label} ({args.arith}): EM {row.em:.6g} m s  REM {row.rem:.6g}  LEM {row.lem:.6g} N^2 m^2 s  "
          f"chatter {row.chatter:.4g} N m/s  final error {row.final_error:.4g} m"
          f"{'  DIVERGED' if row.diverged else ''}  ({dt:.2f} s)")
    if "paper_EM" in d:
        print(f"paper: EM {d['paper_EM']} m s  REM {d['paper_REM']}  LEM {d['paper_LEM']} N^2 m^2 s")
    else:
        em_t, eff_t, _ = beyond.targets(args.trajectory, int(args.test))
        print(f"target (docs/beyond.md): EM <= {em_t:.4g} m s, REM + LEM <= {eff_t:.3g} N^2 m^2 s")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        rec = row.record
        cols = np.column_stack([rec["t"], rec["zd"], rec["pose"], rec["wheel_ref"], rec["wheel"], rec["volt"],
                                rec["torque"]])
        header = ("t [s],x_d [m],y_d [m],theta_d [rad],x [m],y [m],theta [rad],w_rd [rad/s],w_ld [rad/s],"
                  "w_r [rad/s],w_l [rad/s],v_r [V],v_l [V],tau_r [N m],tau_l [N m]")
        name = f"{args.controller}_{args.trajectory}_test{args.test}_{args.param_set}"
        np.savetxt(out / f"{name}.csv", cols, delimiter=",", header=header, comments="", fmt="%.9g")
        (out / f"{name}.json").write_text(json.dumps({**d, "units": {k: report.UNITS[k] for k in d if k in report.UNITS}},
                                                     indent=2) + "\n", encoding="utf-8")
        by_test = [row if te == task.test else None for te in (1, 2)]
        report.case_figure(by_test, f"{' '.join(task.label.split())} ({args.arith} firmware)", out / f"{name}.png")
        print(f"wrote {out / (name + '.csv')}, {out / (name + '.json')} and {out / (name + '.png')}")
    return 0
