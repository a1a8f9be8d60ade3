"""`ddtrack reproduce`: the paper's section VI, tables, checks, studies, figures."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ddtrack.codegen import config as config_mod
from ddtrack.codegen.errors import ParamError
from ddtrack.codegen.output import OutputDir, check_dir
from ddtrack.hil.cli.common import common_options, jobs_option, note

DOCS = "docs/reproduction.md"  # committed; relative to the repository root, where the command runs
# The blocks of DOCS this command writes (docblocks: `<!-- ddtrack: NAME -->` before each).
DOC_BLOCKS = ("reproduce:design", "reproduce:calibrated", "reproduce:printed", "reproduce:checks",
              "reproduce:studies")


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="the paper's section VI: 18 cases per parameter set, tables, checks, figures")
    common_options(p)
    p.add_argument("--out", metavar="DIR", default="out/reproduce", help="output folder (default out/reproduce)")
    jobs_option(p)
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-studies", action="store_true", help="skip the sensitivity studies")
    p.add_argument("--beyond", action="store_true",
                   help="also run the project's own controllers (LQI, pose-tracking outer loop) in their own table "
                        "against the targets of docs/beyond.md, with evidence runs and the odometry-drift measurement")
    p.add_argument("--no-noise", action="store_true", help="no measurement noise (= scenario.noise_power = 0)")
    p.add_argument("--strict", action="store_true", help="exit 3 if any run's verdict is not OK")
    p.add_argument("--update-docs", action="store_true",
                   help=f"also rewrite the tables of the committed {DOCS} with this run's (default options only; "
                        "run from the repository root and commit the result)")
    p.set_defaults(func=cmd_reproduce)


def _check_update_docs(args) -> None:
    """The committed doc shows the default run: refuse options that would change it."""
    for opt, bad in (("--params", args.params is not None), ("--arith", args.arith != "float"),
                     ("--no-studies", args.no_studies), ("--no-noise", args.no_noise), ("--beyond", args.beyond)):
        if bad:
            raise ParamError(opt, getattr(args, opt[2:].replace("-", "_")),
                             f"cannot be combined with --update-docs ({DOCS} shows the default run)")
    from ddtrack.hil.studies import docblocks
    docblocks.check_doc(DOCS, DOC_BLOCKS)


def cmd_reproduce(args) -> int:
    # The design tooling and matplotlib load here, not with the parser: `reproduce --help` stays light.
    from ddtrack.codegen.design import design
    from ddtrack.hil.cli.simulate import STRICT_EXIT, no_noise
    from ddtrack.hil.sim import metrics
    from ddtrack.hil.studies import beyond, docblocks, report, reproduce

    check_dir("--out", args.out)  # before the runs, not after them
    if args.update_docs:
        _check_update_docs(args)
    cfg = config_mod.load(args.params)
    if args.no_noise:
        cfg = no_noise(cfg)
    t0 = time.perf_counter()
    # Design facts first: they fail fast on a bad parameter file.
    designs = {ps: design(cfg.robot_set(ps)) for ps in reproduce.PARAM_SETS}
    tasks = reproduce.main_tasks(args.arith, keep_record=not args.no_figures)
    if not args.no_studies:
        tasks += reproduce.study_tasks(args.arith)
    if args.beyond:
        # Records kept with --no-figures too: a missed row's summary gives the EM of its first 2 s from them.
        tasks += beyond.beyond_tasks(args.arith, keep_record=True)
        if not args.no_studies:
            tasks += beyond.evidence_tasks(args.arith)
    note(args, f"ddtrack reproduce: {len(tasks)} runs ({args.arith} firmware)")
    all_rows = reproduce.run_tasks(cfg, tasks, args.jobs, None if args.quiet else reproduce.progress_printer())
    # The paper's tables and checks only ever see the paper's controllers.
    rows = [r for r in all_rows if not beyond.is_beyond(r.task)]
    brows = [r for r in all_rows if beyond.is_beyond(r.task)]
    checks = reproduce.check_conclusions(rows, "calibrated")
    blocks = {"reproduce:design": report.design_text(designs),
              "reproduce:calibrated": report.main_table(
                  rows, "calibrated", f"Calibrated set (La = {cfg.robot_set('calibrated').robot.La * 1e3:g} mH), "
                                      f"the one compared with the paper ({args.arith} firmware)"),
              "reproduce:printed": report.main_table(
                  rows, "printed", f"Printed set (Table II as printed, La = {cfg.robot.La * 1e3:g} mH)"),
              "reproduce:checks": report.checks_text(checks)}
    if not args.no_studies:
        blocks["reproduce:studies"] = report.study_table(rows)
    text = list(blocks.values())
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
    # The whole set goes to a staging folder beside --out and replaces it at the end (codegen.output).
    with OutputDir(args.out) as out:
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
    out = Path(args.out)
    note(args, f"\nwrote {len(written)} files under {out}/ in {time.perf_counter() - t0:.1f} s")
    if args.update_docs:
        note(args, f"wrote the tables of {docblocks.update_doc(DOCS, blocks)}")
    bad = [r for r in all_rows if r.verdict is not None and r.verdict.verdict != metrics.OK]
    if bad:
        print(f"{len(bad)} of {len(all_rows)} runs not OK: " + ", ".join(
            f"{r.task.label.split()[0]} {r.task.trajectory} T{r.task.test} {r.task.controller}"
            f"{' [' + r.task.study + ']' if r.task.study else ''} {r.verdict.verdict}" for r in bad[:12])
            + (" ..." if len(bad) > 12 else ""), file=sys.stderr)
    return STRICT_EXIT if args.strict and bad else 0
