"""`ddtrack bench`: speed, step cost and footprint against peers, written to out/benchmarks.md
(docs/benchmarks.md, the committed copy, only with --update-docs)."""
from __future__ import annotations

import time
from pathlib import Path

from ddtrack.codegen.errors import ParamError
from ddtrack.codegen.output import check_file, write_file
from ddtrack.hil.cli.common import bounded_int, note

DEFAULT_OUT = "out/benchmarks.md"
DOCS = "docs/benchmarks.md"  # committed; relative to the repository root, where the command runs


def register(sub) -> None:
    p = sub.add_parser("bench", help=f"measure speed, cost and footprint; write {DEFAULT_OUT}")
    p.add_argument("--repeat", type=bounded_int("--repeat", 1, 100), default=3, metavar="N",
                   help="timing repeats, best kept, 1..100 (default 3)")
    p.add_argument("--out", metavar="FILE", help=f"markdown report (default {DEFAULT_OUT})")
    p.add_argument("--update-docs", action="store_true",
                   help=f"write the committed {DOCS} instead (run from the repository root; commit the result)")
    p.add_argument("--quick", action="store_true", help="fewer repeats and shorter HIL runs")
    p.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    if args.update_docs and args.out is not None:
        raise ParamError("--out", args.out, f"cannot be combined with --update-docs (which writes {DOCS})")
    out = check_file("--out", DOCS if args.update_docs else (DEFAULT_OUT if args.out is None else args.out))
    if args.quick and args.repeat != 3:
        raise ParamError("--repeat", args.repeat, "does not apply with --quick (which times once)")
    repeat = 1 if args.quick else args.repeat
    from ddtrack.hil.studies import bench  # python-control and the peers: only when benchmarking, after the checks

    t0 = time.perf_counter()
    steps = [("simulation speed", lambda: bench.sim_speed(repeat)), ("allocations per step", bench.alloc_per_step),
             ("sweep scaling", lambda: bench.sweep_scaling(args)), ("start-up", lambda: bench.startup(args)),
             ("peak memory of reproduce", bench.peak_rss_reproduce)]
    steps += [(name, lambda fn=fn: fn(args)) for name, fn in bench.EXTRA_SECTIONS.items()]
    sections = []
    for i, (name, fn) in enumerate(steps, 1):
        note(args, f"ddtrack bench: [{i}/{len(steps)}] {name} ({time.perf_counter() - t0:.0f} s so far)")
        sections.append(fn())
    cmd = "ddtrack bench" + (" --quick" if args.quick else f" --repeat {repeat}") + (
        " --update-docs" if args.update_docs else "")
    body = ["# Benchmarks", "", f"Written by `{cmd}` ({time.perf_counter() - t0:.0f} s); machine: {bench.machine()}.",
            "Timings are the best of the repeats; every ratio is between numbers of this one run.", ""]
    for s in sections:
        body += [f"## {s.title}", ""] + s.lines + [""]
    write_file(out, "\n".join(body))  # a temporary file beside it, then one rename
    note(args, f"wrote {out}")
    return 0
