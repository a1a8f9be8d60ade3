"""`ddtrack reproduce`: the paper's section VI, tables, checks, studies, figures."""
from __future__ import annotations

import json
import time
from pathlib import Path

from ddtrack.codegen import config as config_mod
from ddtrack.codegen.design import design
from ddtrack.hil.cli.common import common_options, note
from ddtrack.hil.studies import beyond, report, reproduce


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="the paper's section VI: 18 cases per parameter set, tables, checks, figures")
    common_options(p)
    p.add_argument("--out", metavar="DIR", default="out/reproduce", help="output folder (default out/reproduce)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-studies", action="store_true", help="skip the sensitivity studies")
    p.add_argument("--beyond", action="store_true",
                   help="also run the project's own controllers (LQI, pose-tracking outer loop) in their own table "
                        "against the targets of docs/beyond.md, with evidence runs and the odometry-drift measurement")
    p.set_defaults(func=cmd_reproduce)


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
    note(args, f"ddtrack reproduce: {len(tasks)} runs ({args.arith} firmware)")
    all_rows = reproduce.run_tasks(cfg, tasks, args.jobs, None if args.quiet else reproduce.progress_printer())
    # The paper's tables and checks only ever see the paper's controllers.
    rows = [r for r in all_rows if not beyond.is_beyond(r.task)]
    brows = [r for r in all_rows if beyond.is_beyond(r.task)]
    out = Path(args.out)
    text = [report.design_text(designs)]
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
            note(args, "ddtrack reproduce: odometry drift over 16 noise seeds")
            drift = beyond.odometry_drift(cfg, designs["calibrated"], jobs=args.jobs)
        text.append(beyond.design_text(designs["calibrated"], cfg.robot_set("calibrated")))
        text.append(beyond.targets_table(brows, rows, cfg))
        text.append(beyond.summary_text(brows))
        if drift:
            text.append(beyond.drift_text(drift))
    body = "\n\n".join(text)
    print(body)
    extra = {"arith": args.arith, "design": {ps: report.design_facts(d) for ps, d in designs.items()}}
    report.write_results(rows, checks, extra, out)
    (out / "report.txt").write_text(body + "\n", encoding="utf-8")
    written = [out / "results.json", out / "results.csv", out / "report.txt"]
    if args.beyond:
        (out / "beyond.json").write_text(json.dumps(beyond.as_dict(brows, drift), indent=2,
                                                    default=report._json_default) + "\n", encoding="utf-8")
        written.append(out / "beyond.json")
    if not args.no_figures:
        note(args, "ddtrack reproduce: figures")
        written += report.figures(rows, out / "figures")
        written += report.flc_figures(designs["calibrated"].firmware.flc, out / "figures")
        if args.beyond:
            written += report.figures(beyond.main_rows(brows), out / "figures")
            written += beyond.comparison_figures(rows, brows, out / "figures")
    note(args, f"\nwrote {len(written)} files under {out}/ in {time.perf_counter() - t0:.1f} s")
    return 0
