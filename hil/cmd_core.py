"""Core commands: `params`, `simulate`, `reproduce`."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from codegen import config as config_mod
from codegen.config import CONTROLLERS, TRAJECTORIES
from codegen.design import design
from codegen.errors import ParamError
from firmware_py import ARITHMETICS

from . import beyond, report, reproduce


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML) replacing the defaults; see `ddtrack params`")
    p.add_argument("--arith", choices=ARITHMETICS, default="float", help="firmware arithmetic (default float)")


def register(sub) -> None:
    p = sub.add_parser("params", help="print the default parameter file")
    p.set_defaults(func=cmd_params)

    p = sub.add_parser("simulate", help="run one case and print its metrics")
    _common(p)
    p.add_argument("--controller", required=True,
                   help=f"one of {', '.join(CONTROLLERS)} or the project's own: {', '.join(beyond.BEYOND_CONTROLLERS)}")
    p.add_argument("--trajectory", required=True, help=f"one of {', '.join(TRAJECTORIES)}")
    p.add_argument("--test", required=True, help="1 (no load torque) or 2 (the paper's load torques)")
    p.add_argument("--set", dest="param_set", default="calibrated", help="'calibrated' (default) or 'printed'")
    p.add_argument("--start", help="'path', 'origin' or 'x,y,theta' (default: the parameter file's)")
    p.add_argument("--out", metavar="DIR", help="also write the time series (CSV) and a figure here")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("reproduce", help="the paper's section VI: 18 cases per parameter set, tables, checks, figures")
    _common(p)
    p.add_argument("--out", metavar="DIR", default="out/reproduce", help="output folder (default out/reproduce)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-studies", action="store_true", help="skip the sensitivity studies")
    p.add_argument("--beyond", action="store_true",
                   help="also run the project's own controllers (LQI, pose-tracking outer loop) in their own table "
                        "against the issue-6 targets, with evidence runs and the odometry-drift measurement")
    p.set_defaults(func=cmd_reproduce)


def cmd_params(args) -> int:
    sys.stdout.write(config_mod.defaults_text())
    return 0


def _parse_start(text: str | None):
    if text is None:
        return None
    if text in ("path", "origin"):
        return text
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(np.isfinite(vals)):
        raise ParamError("--start", text, "must be 'path', 'origin' or 'x,y,theta'")
    return vals


def _check_choice(name: str, value: str, choices) -> None:
    if value not in choices:
        raise ParamError(name, value, f"must be one of {', '.join(map(str, choices))}")


def cmd_simulate(args) -> int:
    cfg = config_mod.load(args.params)
    _check_choice("--controller", args.controller, CONTROLLERS + beyond.BEYOND_CONTROLLERS)
    _check_choice("--trajectory", args.trajectory, TRAJECTORIES)
    _check_choice("--test", args.test, ("1", "2"))
    _check_choice("--set", args.param_set, reproduce.PARAM_SETS)
    task = reproduce.Task(args.param_set, args.trajectory, int(args.test), args.controller, args.arith,
                          start=_parse_start(args.start), keep_record=bool(args.out))
    t0 = time.perf_counter()
    row = reproduce.run_task((cfg, task))
    dt = time.perf_counter() - t0
    d = row.as_dict()
    print(f"{task.label} ({args.arith}): EM {row.em:.6g}  REM {row.rem:.6g}  LEM {row.lem:.6g}  "
          f"chatter {row.chatter:.4g}  final error {row.final_error:.4g} m"
          f"{'  DIVERGED' if row.diverged else ''}  ({dt:.2f} s)")
    if "paper_EM" in d:
        print(f"paper: EM {d['paper_EM']}  REM {d['paper_REM']}  LEM {d['paper_LEM']}")
    else:
        em_t, eff_t, _ = beyond.targets(args.trajectory, int(args.test))
        print(f"target (docs/beyond.md): EM <= {em_t:.4g}, REM + LEM <= {eff_t:.3g}")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        rec = row.record
        cols = np.column_stack([rec["t"], rec["zd"], rec["pose"], rec["wheel_ref"], rec["wheel"], rec["volt"],
                                rec["torque"]])
        header = "t,x_d,y_d,theta_d,x,y,theta,w_rd,w_ld,w_r,w_l,v_r,v_l,tau_r,tau_l"
        name = f"{args.controller}_{args.trajectory}_test{args.test}_{args.param_set}"
        np.savetxt(out / f"{name}.csv", cols, delimiter=",", header=header, comments="", fmt="%.9g")
        (out / f"{name}.json").write_text(json.dumps(d, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {out / (name + '.csv')} and {out / (name + '.json')}")
    return 0


def cmd_reproduce(args) -> int:
    cfg = config_mod.load(args.params)
    t0 = time.perf_counter()
    # Design facts first: they fail fast on a bad parameter file.
    designs = {ps: design(cfg.robot_set(ps)) for ps in reproduce.PARAM_SETS}
    tasks = reproduce.main_tasks(args.arith, keep_record=not args.no_figures)
    if not args.no_studies:
        tasks += reproduce.study_tasks(args.arith)
    if args.beyond:
        tasks += beyond.beyond_tasks(args.arith, keep_record=not args.no_figures)
        if not args.no_studies:
            tasks += beyond.evidence_tasks(args.arith)
    print(f"ddtrack reproduce: {len(tasks)} runs ({args.arith} firmware)", file=sys.stderr)
    all_rows = reproduce.run_tasks(cfg, tasks, args.jobs, reproduce.progress_printer())
    # The paper's tables and checks only ever see the paper's controllers.
    rows = [r for r in all_rows if not beyond.is_beyond(r.task)]
    brows = [r for r in all_rows if beyond.is_beyond(r.task)]
    out = Path(args.out)
    text = [design_text(designs)]
    text.append(report.main_table(rows, "calibrated",
                                  f"Calibrated set (La = {cfg.robot_set('calibrated').robot.La * 1e3:g} mH), "
                                  f"the one compared with the paper ({args.arith} firmware)"))
    text.append(report.main_table(rows, "printed", f"Printed set (Table II as printed, La = {cfg.robot.La * 1e3:g} mH)"))
    checks = reproduce.check_conclusions(rows, "calibrated")
    text.append(report.checks_text(checks))
    if not args.no_studies:
        text.append(report.study_table(rows))
    drift = None
    if args.beyond:
        if not args.no_studies:
            print("ddtrack reproduce: odometry drift over 16 noise seeds", file=sys.stderr)
            drift = beyond.odometry_drift(cfg, designs["calibrated"], jobs=args.jobs)
        text.append(beyond.design_text(designs["calibrated"], cfg.robot_set("calibrated")))
        text.append(beyond.targets_table(brows, rows, cfg))
        text.append(beyond.summary_text(brows))
        if drift:
            text.append(beyond.drift_text(drift))
    body = "\n\n".join(text)
    print(body)
    extra = {"arith": args.arith, "design": {ps: design_facts(d) for ps, d in designs.items()}}
    report.write_results(rows, checks, extra, out)
    (out / "report.txt").write_text(body + "\n", encoding="utf-8")
    written = [out / "results.json", out / "results.csv", out / "report.txt"]
    if args.beyond:
        (out / "beyond.json").write_text(json.dumps(beyond.as_dict(brows, drift), indent=2,
                                                    default=report._json_default) + "\n", encoding="utf-8")
        written.append(out / "beyond.json")
    if not args.no_figures:
        written += report.figures(rows, out / "figures")
        if args.beyond:
            written += report.figures(beyond.main_rows(brows), out / "figures")
            written += beyond.comparison_figures(rows, brows, out / "figures")
    print(f"\nwrote {len(written)} files under {out}/ in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


def design_facts(d) -> dict:
    return {"La": d.config.robot.La, "K": d.k.tolist(),
            "lqr_spectral_radius": float(np.max(np.abs(d.lqr_poles))),
            "pid_closed_loop_poles": [[float(p.real), float(p.imag)] for p in d.pid_poles],
            "pid_spectral_radius": float(np.max(np.abs(d.pid_poles))), "pid_stable": d.pid_stable}


def design_text(designs: dict) -> str:
    out = ["Design (discrete model by exact ZOH, Ts = "
           f"{designs['calibrated'].config.control.Ts * 1e3:g} ms; controllable on both sets):"]
    for ps, d in designs.items():
        k = np.array2string(d.k, precision=4, suppress_small=True).replace("\n", "")
        rho = np.max(np.abs(d.pid_poles))
        worst = d.pid_poles[np.argmax(np.abs(d.pid_poles))]
        verdict = "STABLE" if d.pid_stable else "UNSTABLE"
        out.append(f"  {ps:10s} La = {d.config.robot.La * 1e3:g} mH: LQR K = {k}, |eig(Ad - Bd K)| max "
                   f"{np.max(np.abs(d.lqr_poles)):.4f}; PID wheel loop {verdict}: pole "
                   f"{worst.real:.4f}{worst.imag:+.4f}j, |z| = {rho:.4f}")
    return "\n".join(out)
