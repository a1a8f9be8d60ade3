"""The FLC LUT closed-loop experiments of docs/c_export.md ("The LUT path's closed loop"), on the six
paper cases, Python fixed point, calibrated set:

- where: |E| and |dE| the exact path sees, in MF intervals (percentiles);
- perturb: EM of the exact path with its output perturbed (constant bias, or zero-mean uniform noise), LSB of the volt format;
- grids: EM of bilinear tables with nodes from the exact fixed-point inference (no quantization), n x n uniform nodes.

Run: python docs/examples/flc_lut_closed_loop.py [where] [perturb] [grids]   (all three without arguments)
The seed study is a command: ddtrack fixed --no-lut-bound --lut-seeds 20 --jobs 2
"""
import bisect
import sys

import numpy as np
from ddtrack.codegen import config
from ddtrack.codegen.config import TESTS, TRAJECTORIES
from ddtrack.codegen.design import design
from ddtrack.firmware import flc_fixed
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import run_case

D = design(config.load().robot_set("calibrated"))
Q = D.firmware.fixed.flc
CASES = [(tr, te) for tr in TRAJECTORIES for te in TESTS]
EXACT = flc_fixed.FlcWheelQ.infer_exact


def em_all(path="exact"):
    out = []
    for tr, te in CASES:
        with np.errstate(all="ignore"):
            out.append(run_case(D, scenarios.build(D.config, tr, te), "flc", "fixed", flc_path=path).metrics.em)
    return np.array(out)


def where():
    rec = []

    def recording(self, e, de):
        rec.append((e, de))
        return EXACT(self, e, de)

    flc_fixed.FlcWheelQ.infer_exact = recording
    try:
        for tr, te in CASES:
            rec.clear()
            with np.errstate(all="ignore"):
                run_case(D, scenarios.build(D.config, tr, te), "flc", "fixed", flc_path="exact")
            a = np.abs(np.array(rec, float)) * 2.0 ** -Q.speed_frac
            e, de = a[:, 0] * 3 / D.firmware.flc.e_max, a[:, 1] * 3 / D.firmware.flc.de_max
            print(f"{tr:7s} {te}  |E| p50/p90/p99 {np.percentile(e, [50, 90, 99]).round(2)}  "
                  f"|dE| {np.percentile(de, [50, 90, 99]).round(2)}  (MF intervals)")
    finally:
        flc_fixed.FlcWheelQ.infer_exact = EXACT


def perturb():
    base = em_all()
    for mode, k, seed in (("bias", 1, 0), ("bias", 10, 0), ("noise", 1, 1), ("noise", 1000, 1), ("noise", 1000, 2),
                          ("noise", 100000, 3)):
        rng = np.random.default_rng(seed)

        def perturbed(self, e, de, mode=mode, k=k, rng=rng):
            out = EXACT(self, e, de)
            return out + (k if mode == "bias" else int(rng.integers(-k, k + 1)))

        flc_fixed.FlcWheelQ.infer_exact = perturbed
        try:
            r = em_all() / base - 1
        finally:
            flc_fixed.FlcWheelQ.infer_exact = EXACT
        print(f"{mode:5s} {k:6d} (seed {seed}): " + " ".join(f"{x:+.2%}" for x in r))


def grids():
    base = em_all()
    w = flc_fixed.FlcWheelQ(Q)
    top_e, top_d = Q.e_off, Q.de_off  # the universe edges, speed format
    for n in (37, 73, 145):
        ge = [round(-top_e + 2 * top_e * k / (n - 1)) for k in range(n)]
        gd = [round(-top_d + 2 * top_d * k / (n - 1)) for k in range(n)]
        t_ = np.array([[w.infer_exact(a, b) for b in gd] for a in ge], dtype=np.int64)

        def table(self, e, de, ge=ge, gd=gd, t_=t_):
            e, de = min(max(e, ge[0]), ge[-1]), min(max(de, gd[0]), gd[-1])
            i = min(bisect.bisect_right(ge, e) - 1, len(ge) - 2)
            j = min(bisect.bisect_right(gd, de) - 1, len(gd) - 2)
            t, s = (e - ge[i]) / (ge[i + 1] - ge[i]), (de - gd[j]) / (gd[j + 1] - gd[j])
            a0 = t_[i, j] + (t_[i + 1, j] - t_[i, j]) * t
            a1 = t_[i, j + 1] + (t_[i + 1, j + 1] - t_[i, j + 1]) * t
            return int(round(a0 + (a1 - a0) * s))

        orig = flc_fixed.FlcWheelQ.infer_lut
        flc_fixed.FlcWheelQ.infer_lut = table
        try:
            r = em_all("lut") / base - 1
        finally:
            flc_fixed.FlcWheelQ.infer_lut = orig
        print(f"{n:3d} x {n:3d} exact nodes: " + " ".join(f"{x:+.2%}" for x in r))


if __name__ == "__main__":
    parts = sys.argv[1:] or ["where", "perturb", "grids"]
    print("cases: " + " ".join(f"{tr}/{te}" for tr, te in CASES))
    for p in parts:
        {"where": where, "perturb": perturb, "grids": grids}[p]()
