"""The table of docs/trajectories.md: docs/examples/lemniscate.csv through the float firmware, the
fixed-point firmware and the C firmware (c_export/, built with gcc and run through the ctypes
binding `hil run --arith c` uses), Test 1 and Test 2, every inner controller with and without the
outer pose loop. Float and fixed are what `ddtrack simulate --trajectory docs/examples/lemniscate.csv
--arith float|fixed` prints.

Run: python docs/examples/lemniscate_table.py [--no-c]
"""
import sys
from pathlib import Path

import numpy as np
from ddtrack.codegen import config
from ddtrack.codegen.design import design
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import firmware_for, run_case, split_controller

CSV = Path(__file__).with_name("lemniscate.csv")
CONTROLLERS = ("lqr", "pid", "flc", "lqi", "lqr+pose", "pid+pose", "flc+pose", "lqi+pose")


def c_tracker(d, controller):
    from ddtrack.codegen.cbuild import build as cbuild
    from ddtrack.codegen.cbuild.bindings import CTopTracker

    kind, outer, estimator = split_controller(controller)
    return CTopTracker(cbuild.load(d.firmware, sanitize=""), firmware_for(d.firmware, estimator), kind, outer=outer)


def main(with_c: bool) -> None:
    cfg = config.load().robot_set("calibrated")
    d = design(cfg)
    print("| test | controller | verdict | EM float | EM fixed | fixed / float - 1 | EM C | C = fixed, bit for bit |")
    print("|---|---|---|---|---|---|---|---|")
    for test in (1, 2):
        sc = scenarios.from_csv(cfg, CSV, test)
        for c in CONTROLLERS:
            with np.errstate(all="ignore"):
                fl = run_case(d, sc, c, "float")
                fx = run_case(d, sc, c, "fixed")
                cc = run_case(d, sc, c, "fixed", tracker=c_tracker(d, c)) if with_c else None
            rel = fx.metrics.em / fl.metrics.em - 1.0
            same = "-" if cc is None else ("yes" if cc.metrics == fx.metrics and np.array_equal(
                cc.record.volt, fx.record.volt) else "NO")
            cem = "-" if cc is None else f"{cc.metrics.em:.6g}"
            print(f"| {test} | {c} | {fl.verdict.verdict} / {fx.verdict.verdict} | {fl.metrics.em:.6g} | "
                  f"{fx.metrics.em:.6g} | {100 * rel:+.2f} % | {cem} | {same} |", flush=True)


if __name__ == "__main__":
    main("--no-c" not in sys.argv[1:])
