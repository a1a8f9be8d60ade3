"""The eight rows of the outer-loop table in docs/fixed_point.md (|EM_fixed / EM_float - 1| of the
+pose controllers on the paper's 8) and the bias experiment on eight / Test 2 beside it.

Run: python docs/examples/fixed_outer_eight.py
"""
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from ddtrack.codegen import config
from ddtrack.codegen.design import design
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import run_case

OUTER = ("lqr+pose", "pid+pose", "lqr+pose+ext", "pid+pose+ext", "flc+pose", "flc+pose+ext")
BIASES = (1e-8, -1e-8, 1e-7, -1e-7, 1e-6, -1e-6)  # rad/s on the measured left wheel speed
D = design(config.load().robot_set("calibrated"))


def em(job):
    test, ctl, arith, bias = job
    sc = scenarios.build(D.config, "eight", test)

    def link(m):
        m.w_l += bias

    with np.errstate(all="ignore"):
        return job, run_case(D, sc, ctl, arith, meas_link=link if bias else None).metrics.em


def main() -> None:
    jobs = [(te, c, ar, 0.0) for te in (1, 2) for c in OUTER for ar in ("float", "fixed")]
    jobs += [(2, c, "float", b) for c in ("flc+pose", "lqr+pose") for b in BIASES]
    with ProcessPoolExecutor(2) as pool:
        res = dict(pool.map(em, jobs))
    for te in (1, 2):
        cells = []
        for c in OUTER:
            r = abs(res[(te, c, "fixed", 0.0)] / res[(te, c, "float", 0.0)] - 1)
            cells.append(f"{100 * r:.2f} %" if r > 1e-4 else f"{r:.1e}")
        print(f"| eight / {te} | " + " | ".join(cells) + " |")
    for c in ("flc+pose", "lqr+pose"):
        rel = [res[(2, c, "float", b)] / res[(2, c, "float", 0.0)] - 1 for b in BIASES]
        print(f"{c}, eight / Test 2, bias {BIASES}: EM moves by {min(rel):+.3g} ... {max(rel):+.3g}")


if __name__ == "__main__":
    main()
