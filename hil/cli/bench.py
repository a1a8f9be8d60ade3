"""`ddtrack bench`: speed, step cost and footprint against peers, written to out/benchmarks.md
(docs/benchmarks.md, the committed copy, only with --update-docs)."""
from __future__ import annotations

import os
import time

from ddtrack.codegen.errors import ParamError
from ddtrack.codegen.output import check_file, write_file
from ddtrack.hil.cli.common import bounded_int, note

DEFAULT_OUT = "out/benchmarks.md"
DOCS = "docs/benchmarks.md"
SECTIONS = ("sim", "alloc", "sweep", "startup", "rss", "c", "hil")  # the --only names, in the report's order  # committed; relative to the repository root, where the command runs


def register(sub) -> None:
    p = sub.add_parser("bench", help=f"measure speed, cost and footprint; write {DEFAULT_OUT}")
    p.add_argument("--repeat", type=bounded_int("--repeat", 1, 100), default=3, metavar="N",
                   help="timing repeats, best kept, 1..100 (default 3)")
    p.add_argument("--out", metavar="FILE", help=f"markdown report (default {DEFAULT_OUT})")
    p.add_argument("--update-docs", action="store_true",
                   help=f"write the committed {DOCS} instead (run from the repository root; commit the result)")
    p.add_argument("--quick", action="store_true", help="fewer repeats and shorter HIL runs")
    p.add_argument("--only", metavar="SECTIONS",
                   help=f"comma-separated subset of the sections ({', '.join(SECTIONS)}); not with --update-docs")
    p.set_defaults(func=cmd_bench)


def _load() -> str:
    """The 1-minute load average: a figure taken on a busy machine says so."""
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "unknown"


def cmd_bench(args) -> int:
    if args.update_docs and args.out is not None:
        raise ParamError("--out", args.out, f"cannot be combined with --update-docs (which writes {DOCS})")
    only = None if args.only is None else args.only.split(",")
    if only is not None:
        bad = [n for n in only if n not in SECTIONS]
        if bad or not only:
            raise ParamError("--only", args.only, f"must be a comma-separated subset of {', '.join(SECTIONS)}")
        if args.update_docs:
            raise ParamError("--only", args.only, f"cannot be combined with --update-docs ({DOCS} has every section)")
    out = check_file("--out", DOCS if args.update_docs else (DEFAULT_OUT if args.out is None else args.out))
    if args.quick and args.repeat != 3:
        raise ParamError("--repeat", args.repeat, "does not apply with --quick (which times once)")
    repeat = 1 if args.quick else args.repeat
    from ddtrack.hil.studies import bench  # python-control and the peers: only when benchmarking, after the checks

    t0, load0 = time.perf_counter(), _load()
    steps = [("sim", "simulation speed", lambda: bench.sim_speed(repeat)),
             ("alloc", "allocations per step", bench.alloc_per_step),
             ("sweep", "sweep scaling", lambda: bench.sweep_scaling(args)), ("startup", "start-up", lambda: bench.startup(args)),
             ("rss", "peak memory of reproduce", bench.peak_rss_reproduce)]
    steps += [(name, name, lambda fn=fn: fn(args)) for name, fn in bench.EXTRA_SECTIONS.items()]
    steps = [(name, fn) for key, name, fn in steps if only is None or key in only]
    sections = []
    for i, (name, fn) in enumerate(steps, 1):
        note(args, f"ddtrack bench: [{i}/{len(steps)}] {name} ({time.perf_counter() - t0:.0f} s so far)")
        sections.append(fn())
    cmd = "ddtrack bench" + (" --quick" if args.quick else f" --repeat {repeat}") + (
        " --update-docs" if args.update_docs else "") + ("" if only is None else f" --only {args.only}")
    body = ["# Benchmarks", "", f"Written by `{cmd}` ({time.perf_counter() - t0:.0f} s); machine: {bench.machine()}; "
            f"load average (1 min) {load0} at the start, {_load()} at the end.",
            "Timings are the best of the repeats; every ratio is between numbers of this one run.", ""]
    for s in sections:
        body += [f"## {s.title}", ""] + s.lines + [""]
    write_file(out, "\n".join(body))  # a temporary file beside it, then one rename
    note(args, f"wrote {out}")
    return 0
