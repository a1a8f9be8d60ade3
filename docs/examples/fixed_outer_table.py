"""The outer-loop table in docs/fixed_point.md (|EM_fixed / EM_float - 1| of the +pose controllers
on the six rows) and the bias experiments on circle / Test 2 and eight / Test 2 beside it.

Run: python docs/examples/fixed_outer_table.py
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


TRAJ = ("circle", "s", "eight")
BIAS_ROWS = (("eight", 2), ("circle", 2))


def em(job):
    traj, test, ctl, arith, bias = job
    sc = scenarios.build(D.config, traj, test)

    def link(m):
        m.w_l += bias

    with np.errstate(all="ignore"):
        return job, run_case(D, sc, ctl, arith, meas_link=link if bias else None).metrics.em


def main() -> None:
    jobs = [(tr, te, c, ar, 0.0) for tr in TRAJ for te in (1, 2) for c in OUTER for ar in ("float", "fixed")]
    jobs += [(tr, te, c, "float", b) for tr, te in BIAS_ROWS for c in ("flc+pose", "lqr+pose") for b in BIASES]
    with ProcessPoolExecutor(2) as pool:
        res = dict(pool.map(em, jobs))
    print("| trajectory / test | " + " | ".join(OUTER) + " |")
    print("|---" * (len(OUTER) + 1) + "|")
    for tr in TRAJ:
        for te in (1, 2):
            cells = []
            for c in OUTER:
                r = abs(res[(tr, te, c, "fixed", 0.0)] / res[(tr, te, c, "float", 0.0)] - 1)
                cells.append(f"**{100 * r:.2f} %**" if r > 0.02 else f"{100 * r:.2f} %" if r > 1e-4 else f"{r:.1e}")
            print(f"| {tr} / {te} | " + " | ".join(cells) + " |")
    for tr, te in BIAS_ROWS:
        for c in ("flc+pose", "lqr+pose"):
            rel = [res[(tr, te, c, "float", b)] / res[(tr, te, c, "float", 0.0)] - 1 for b in BIASES]
            print(f"{c}, {tr} / Test {te}, bias {BIASES}: EM moves by {min(rel):+.3g} ... {max(rel):+.3g}")


if __name__ == "__main__":
    main()
