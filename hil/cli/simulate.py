"""`ddtrack simulate`: one case, its metrics and verdict, optionally its time series."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ddtrack.codegen import config as config_mod
from ddtrack.codegen.config import TRAJECTORIES
from ddtrack.codegen.output import OutputDir, check_dir
from ddtrack.hil.cli.common import CONTROLLER_HELP, check_choice, check_controller, common_options, parse_start

STRICT_EXIT = 3  # --strict: a run whose verdict is not OK


def no_noise(cfg: config_mod.Config) -> config_mod.Config:
    """--no-noise: the parameter file with scenario.noise_power = 0 (the same thing)."""
    from dataclasses import replace

    return replace(cfg, scenario=replace(cfg.scenario, noise_power=0.0))


def register(sub) -> None:
    p = sub.add_parser("simulate", help="run one case and print its metrics and verdict")
    common_options(p)
    p.add_argument("--controller", required=True,
                   help=CONTROLLER_HELP)
    p.add_argument("--trajectory", help=f"one of {', '.join(TRAJECTORIES)}, or a CSV path file with header "
                                        "t,x,y[,theta] (docs/trajectories.md); default: the parameter file's "
                                        "[trajectory] file")
    p.add_argument("--test", required=True, help="1 (no load torque) or 2 (the paper's load torques)")
    p.add_argument("--set", dest="param_set", default="calibrated", help="'calibrated' (default) or 'printed'")
    p.add_argument("--start", help="'path', 'origin' or 'x,y,theta' (default: the parameter file's)")
    p.add_argument("--no-noise", action="store_true", help="no measurement noise (= scenario.noise_power = 0)")
    p.add_argument("--strict", action="store_true",
                   help=f"a path beyond the motor is an error (exit 2), a verdict other than OK exit {STRICT_EXIT}")
    p.add_argument("--out", metavar="DIR", help="also write the time series (CSV), the metrics (JSON) and the figure (PNG: path, wheel speeds, "
                        "torques) into DIR")
    p.set_defaults(func=cmd_simulate)


def cmd_simulate(args) -> int:
    # numpy, the loop and the studies load here, not with the parser: `simulate --help` stays light.
    import numpy as np
    from ddtrack.hil.sim import metrics, scenarios
    from ddtrack.hil.studies import beyond, report, reproduce

    if args.out is not None:
        check_dir("--out", args.out)
    cfg = config_mod.load(args.params)
    if args.no_noise:
        cfg = no_noise(cfg)
    check_controller("--controller", args.controller)
    traj = scenarios.resolve(cfg, args.trajectory)
    check_choice("--test", args.test, ("1", "2"))
    check_choice("--set", args.param_set, reproduce.PARAM_SETS)
    start = parse_start(args.start)
    # The path is read and checked here, before any run (a bad file is a one-line error, exit 2).
    c = cfg.robot_set(args.param_set)
    scenarios.check_reachable(c, scenarios.build(c, traj, int(args.test), start=start), args.strict,
                              lambda m: print(m, file=sys.stderr))
    task = reproduce.Task(args.param_set, traj, int(args.test), args.controller, args.arith,
                          start=start, keep_record=args.out is not None)
    t0 = time.perf_counter()
    row = reproduce.run_task((cfg, task))
    dt = time.perf_counter() - t0
    d = row.as_dict()
    print(f"{task.label} ({args.arith}): {row.verdict.verdict}  EM {row.em:.6g} m s  REM {row.rem:.6g}  "
          f"LEM {row.lem:.6g} N^2 m^2 s  chatter {row.chatter:.4g} N m/s  final error {row.final_error:.4g} m  "
          f"({dt:.2f} s)")
    print(f"verdict: {row.verdict.text()}")
    if "paper_EM" in d:
        print(f"paper: EM {d['paper_EM']} m s  REM {d['paper_REM']}  LEM {d['paper_LEM']} N^2 m^2 s")
    elif scenarios.is_builtin(traj):
        em_t, eff_t, _ = beyond.targets(traj, int(args.test))
        print(f"target (docs/beyond.md): EM <= {em_t:.4g} m s, REM + LEM <= {eff_t:.3g} N^2 m^2 s")
    if args.out is not None:
        with OutputDir(args.out, manifest=False) as out:  # a folder that collects cases: no manifest
            rec = row.record
            cols = np.column_stack([rec["t"], rec["zd"], rec["pose"], rec["wheel_ref"], rec["wheel"], rec["volt"],
                                    rec["torque"]])
            header = ("t [s],x_d [m],y_d [m],theta_d [rad],x [m],y [m],theta [rad],w_rd [rad/s],w_ld [rad/s],"
                      "w_r [rad/s],w_l [rad/s],v_r [V],v_l [V],tau_r [N m],tau_l [N m]")
            tname = traj if scenarios.is_builtin(traj) else Path(traj).stem
            name = f"{args.controller}_{tname}_test{args.test}_{args.param_set}"
            np.savetxt(out / f"{name}.csv", cols, delimiter=",", header=header, comments="", fmt="%.9g")
            (out / f"{name}.json").write_text(json.dumps({**d, "units": {k: report.UNITS[k] for k in d if k in report.UNITS}},
                                                         indent=2) + "\n", encoding="utf-8")
            by_test = [row if te == task.test else None for te in (1, 2)]
            report.case_figure(by_test, f"{' '.join(task.label.split())} ({args.arith} firmware)", out / f"{name}.png")
        out = Path(args.out)
        print(f"wrote {out / (name + '.csv')}, {out / (name + '.json')} and {out / (name + '.png')}")
    if args.strict and row.verdict.verdict != metrics.OK:
        return STRICT_EXIT
    return 0

