"""`ddtrack bench`: speed, step cost and footprint against peers, written to docs/benchmarks.md."""
from __future__ import annotations

import sys
import time

from ddtrack.codegen.errors import ParamError
from ddtrack.codegen.output import check_file, write_file
from ddtrack.hil.cli.common import bounded_int
from ddtrack.hil.studies import bench


def register(sub) -> None:
    p = sub.add_parser("bench", help="measure speed, cost and footprint; write docs/benchmarks.md")
    p.add_argument("--repeat", type=bounded_int("--repeat", 1, 100), default=3, metavar="N",
                   help="timing repeats, best kept, 1..100 (default 3)")
    p.add_argument("--out", default="docs/benchmarks.md", help="markdown report (default docs/benchmarks.md)")
    p.add_argument("--quick", action="store_true", help="fewer repeats and shorter HIL runs")
    p.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    check_file("--out", args.out)  # before minutes of measuring
    if args.quick and args.repeat != 3:
        raise ParamError("--repeat", args.repeat, "does not apply with --quick (which times once)")
    repeat = 1 if args.quick else args.repeat
    t0 = time.perf_counter()
    sections = [bench.sim_speed(repeat), bench.alloc_per_step(), bench.peak_rss_reproduce()]
    for fn in bench.EXTRA_SECTIONS.values():
        sections.append(fn(args))
    cmd = "ddtrack bench" + (" --quick" if args.quick else f" --repeat {repeat}")
    body = ["# Benchmarks", "", f"Written by `{cmd}` ({time.perf_counter() - t0:.0f} s); bench.machine: {bench.machine()}.",
            "Timings are the best of the repeats; every ratio is between numbers of this one run.", ""]
    for s in sections:
        body += [f"## {s.title}", ""] + s.lines + [""]
    write_file(args.out, "\n".join(body))  # a temporary file beside it, then one rename
    print(f"wrote {args.out}", file=sys.stderr)
    return 0
