"""The FLC LUT closed-loop experiments of docs/c_export.md ("The LUT path's closed loop"), on the six
paper cases, Python fixed point, calibrated set:

- where: |E| and |dE| the exact path sees, in MF intervals (percentiles);
- perturb: EM of the exact path with its output perturbed (constant bias, or zero-mean uniform noise), LSB of the volt format;
- grids: EM of bilinear tables with nodes from the exact fixed-point inference (no quantization), n x n uniform nodes.

Over noise realisations (paired with the exact path on the same seed; `seed_stats` of hil/studies/fixed.py):
- seeds CASES START N: the LUT path, seeds noise_seed + START .. + START + N - 1, CASES like circle:2,eight:1;
- perturb-seeds CASE START N: the exact path with its output perturbed per step: U(+-1000) LSB noise, N(0, 15700 LSB)
  noise (the LUT error's sd), a gain x 1.0016 (the LUT's), a constant bias of +120 / +149 LSB (right / left);
- decompose: LUT - exact on the exact path's visited (e, dE), seeds 1..4 of the six cases, in its parts
  (the LUT step's roundings, the int16 node quantization, the bilinear interpolation, the exact path's own error);
- visited CASES START N: the LUT path with a 37 x 37 int16 table fitted by least squares to the exact path's
  output on the states of `decompose` (seeds 1..4), evaluated on other seeds (a weak pull to the surface's node
  values where no state falls);
- lut-gain G: the LUT path with its output x G on the S-shape, seeds 1..20 (what tests/test_c_flc_lut.py's S-shape
  check sees for a LUT with a gain error).

Run: python docs/examples/flc_lut_closed_loop.py [where] [perturb] [grids]   (all three without arguments)
     python docs/examples/flc_lut_closed_loop.py seeds circle:2,eight:1 101 100 | perturb-seeds circle:2 1 100
     python docs/examples/flc_lut_closed_loop.py decompose | visited circle:2,eight:1 101 100 | lut-gain 0.97
The seed study over the six cases is a command: ddtrack fixed --no-lut-bound --lut-seeds 100 --jobs 2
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
from ddtrack.hil.studies.fixed import lut_seeds, lut_seeds_text, seed_stats
from ddtrack.hil.studies.pool import pool_map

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


def _cases(arg):
    return [(c.split(":")[0], int(c.split(":")[1])) for c in arg.split(",")]


def _seeds(start, n):
    return [config.load().scenario.noise_seed + int(start) + k for k in range(int(n))]


def seeds(cases, start, n):
    rows = lut_seeds(config.load(), "calibrated", int(n), 2, int(start), _cases(cases))
    print(f"seeds noise_seed + {start} .. + {int(start) + int(n) - 1}")
    print(lut_seeds_text(rows))


def _em(sc, path="exact"):
    with np.errstate(all="ignore"):
        return run_case(D, sc, "flc", "fixed", flc_path=path).metrics.em


def _perturbed(kind, seed):
    order = {}
    rng = np.random.default_rng(seed)

    def f(self, e, de):
        w = order.setdefault(id(self), len(order))  # 0: the right wheel (stepped first), 1: the left
        out = EXACT(self, e, de)
        if kind == "uniform 1000":
            return out + int(rng.integers(-1000, 1001))
        if kind == "gauss 15700":
            return out + int(round(rng.normal(0.0, 15700.0)))
        if kind == "gain 1.0016":
            return int(round(out * 1.0016))
        return out + (120, 149)[w]  # "bias 120/149"
    return f


def _perturb_case(task):
    tr, te, seed = task
    sc = scenarios.build(D.config, tr, te, seed=seed)
    row = [_em(sc)]
    for kind in PERTURB_KINDS:
        flc_fixed.FlcWheelQ.infer_exact = _perturbed(kind, seed)
        try:
            row.append(_em(sc))
        finally:
            flc_fixed.FlcWheelQ.infer_exact = EXACT
    return row


PERTURB_KINDS = ("uniform 1000", "gauss 15700", "gain 1.0016", "bias 120/149")


def perturb_seeds(case, start, n):
    (tr, te), = _cases(case)
    res = np.array(list(pool_map(_perturb_case, [(tr, te, s) for s in _seeds(start, n)], 2)))
    print(f"{tr} {te}, seeds noise_seed + {start} .. + {int(start) + int(n) - 1}: exact path perturbed vs exact")
    for k, kind in enumerate(PERTURB_KINDS):
        r = seed_stats(res[:, 0], res[:, k + 1])
        print(f"{kind:13s} median log ratio {r['log_median']:+.2%} {_ci(r['log_median_ci'])}, ratio of mean EMs "
              f"{r['mean_ratio']:+.2%} {_ci(r['mean_ratio_ci'])}, within 2 %: {r['within_2pct']}/{r['n']}")


def _ci(c):
    return f"[{c[0]:+.2%}, {c[1]:+.2%}]"


def _record(n_seeds=4):
    """(e, dE, exact out) per step and wheel, the exact path, seeds 1..n_seeds of the six cases."""
    rec, runs = {}, []

    def recording(self, e, de):
        out = EXACT(self, e, de)
        rec.setdefault(id(self), []).append((e, de, out, self.infer_lut(e, de)))
        return out

    flc_fixed.FlcWheelQ.infer_exact = recording
    try:
        for tr, te in CASES:
            for s in _seeds(1, n_seeds):
                rec.clear()
                _em(scenarios.build(D.config, tr, te, seed=s))
                runs.append(((tr, te), [np.array(v, float) for v in rec.values()]))
    finally:
        flc_fixed.FlcWheelQ.infer_exact = EXACT
    return runs


def _design_matrix(e, de):
    """Bilinear weights of the LUT cells at the (clamped) inputs: rows = inputs, columns = nodes."""
    import scipy.sparse as sp
    n = Q.lut_n_e
    x = np.clip(e + Q.e_off, 0, Q.lut_e_top) * (n - 1) / (2 * Q.e_off)
    y = np.clip(de + Q.de_off, 0, Q.lut_de_top) * (n - 1) / (2 * Q.de_off)
    i, j = np.minimum(np.floor(x).astype(int), n - 2), np.minimum(np.floor(y).astype(int), n - 2)
    t, s, r = x - i, y - j, np.arange(x.size)
    return sp.csr_matrix((np.concatenate([(1 - t) * (1 - s), t * (1 - s), (1 - t) * s, t * s]),
                          (np.tile(r, 4), np.concatenate([i * n + j, (i + 1) * n + j, i * n + j + 1, (i + 1) * n + j + 1]))),
                         shape=(x.size, n * n))


def decompose():
    from ddtrack.codegen.scaling import _lut_nodes, flc_surface, lut_axis
    p, n, v, w = D.firmware.flc, Q.lut_n_e, 2.0 ** Q.volt_frac, 2.0 ** -Q.speed_frac
    _, _, _, es = lut_axis(n, Q.e_off, Q.speed_frac, Q.lut_e_shift)
    nodes = np.array(_lut_nodes(p, es, es)) * v  # the float surface at the nodes, volt LSB
    table = np.array(Q.lut, float) * 2.0 ** Q.lut_lshift
    by_case = {}
    for case, wheels in _record():
        by_case.setdefault(case, []).extend(wheels)
    print("LUT - exact on the exact path's visited states, volt LSB (7.45e-9 V); gain: the least-squares slope of")
    print("the part along E over the exact path's, where |E|, |dE| <= the universe")
    for case, wheels in by_case.items():
        x = np.concatenate(wheels)
        e, de, ex, lu = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
        a = _design_matrix(e, de)
        surf = flc_surface(p, np.clip(e * w, -1, 1), np.clip(de * w, -1, 1)) * v
        parts = {"roundings": lu - a @ table, "int16 nodes": a @ table - a @ nodes, "interpolation": a @ nodes - surf,
                 "exact path": surf - ex, "total": lu - ex}
        inside = (np.abs(e * w) <= 1) & (np.abs(de * w) <= 1)
        m = np.column_stack([np.ones(inside.sum()), e[inside] * w, de[inside] * w])
        k_ex = np.linalg.lstsq(m, ex[inside], rcond=None)[0][1]
        r = [np.mean(x[:, 3] - x[:, 2]) for x in wheels]
        print(f"{case[0]:6s} {case[1]}  " + "  ".join(
            f"{k}: mean {d.mean():+.1f} sd {d.std():.0f} gain {np.linalg.lstsq(m, d[inside], rcond=None)[0][1] / k_ex:+.1e}"
            for k, d in parts.items()) + f"  (total mean right {np.mean(r[0::2]):+.0f}, left {np.mean(r[1::2]):+.0f})")


def _visited_table():
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl
    x = np.concatenate([w for _, wheels in _record() for w in wheels])
    a = _design_matrix(x[:, 0], x[:, 1])
    n2 = Q.lut_n_e * Q.lut_n_de
    lam = 1e-3 * len(x) / n2  # a weak pull to the surface's node values where no state falls
    from ddtrack.codegen.scaling import _lut_nodes, lut_axis
    _, _, _, es = lut_axis(Q.lut_n_e, Q.e_off, Q.speed_frac, Q.lut_e_shift)
    prior = np.array(_lut_nodes(D.firmware.flc, es, es)) * 2.0 ** Q.volt_frac
    sol = spl.lsqr(sp.vstack([a, sp.identity(n2) * np.sqrt(lam)]), np.concatenate([x[:, 2], np.sqrt(lam) * prior]),
                   atol=1e-15, btol=1e-15, iter_lim=50000)[0]
    return tuple(int(u) for u in np.round(sol * 2.0 ** -Q.lut_lshift))


_FIT = {}


def _visited_case(task):
    import dataclasses
    tr, te, seed, table = task
    helper = _FIT.get(table) or _FIT.setdefault(table, flc_fixed.FlcWheelQ(dataclasses.replace(Q, lut=table), True))
    orig = flc_fixed.FlcWheelQ.infer_lut
    flc_fixed.FlcWheelQ.infer_lut = lambda self, e, de: orig(helper, e, de)
    try:
        fit = _em(scenarios.build(D.config, tr, te, seed=seed), "lut")
    finally:
        flc_fixed.FlcWheelQ.infer_lut = orig
    sc = scenarios.build(D.config, tr, te, seed=seed)
    return _em(sc), _em(sc, "lut"), fit


def visited(cases, start, n):
    table = _visited_table()
    print(f"fitted table: max |node| {max(abs(u) for u in table)} (int16), largest change from the default "
          f"{max(abs(a - b) for a, b in zip(table, Q.lut))} LUT LSB")
    for tr, te in _cases(cases):
        res = np.array(list(pool_map(_visited_case, [(tr, te, s, table) for s in _seeds(start, n)], 2)))
        for lab, k in (("default table", 1), ("fitted table", 2)):
            r = seed_stats(res[:, 0], res[:, k])
            print(f"{tr} {te} {lab:13s} median log ratio {r['log_median']:+.2%} {_ci(r['log_median_ci'])}, ratio of "
                  f"mean EMs {r['mean_ratio']:+.2%} {_ci(r['mean_ratio_ci'])}, within 2 %: {r['within_2pct']}/{r['n']}")


def lut_gain(g):
    orig = flc_fixed.FlcWheelQ.infer_lut
    flc_fixed.FlcWheelQ.infer_lut = lambda self, e, de: int(round(orig(self, e, de) * float(g)))
    try:
        print(f"LUT output x {g}:")
        print(lut_seeds_text(lut_seeds(config.load(), "calibrated", 20, 1, cases=[("s", 1), ("s", 2)])))
    finally:
        flc_fixed.FlcWheelQ.infer_lut = orig


if __name__ == "__main__":
    args = sys.argv[1:] or ["where", "perturb", "grids"]
    print("cases: " + " ".join(f"{tr}/{te}" for tr, te in CASES))
    parts = {"where": where, "perturb": perturb, "grids": grids, "decompose": decompose}
    with_args = {"seeds": (seeds, 3), "perturb-seeds": (perturb_seeds, 3), "visited": (visited, 3),
                 "lut-gain": (lut_gain, 1)}
    while args:
        a = args.pop(0)
        if a in with_args:
            f, k = with_args[a]
            f(*args[:k])
            args = args[k:]
        else:
            parts[a]()
