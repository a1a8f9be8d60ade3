"""The fixed-point design as facts and text, and the float vs fixed closed-loop comparison (`ddtrack fixed`)."""
from __future__ import annotations

import os

import numpy as np
from ddtrack.codegen import scaling
from ddtrack.codegen.config import CONTROLLERS, TESTS, TRAJECTORIES
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import run_case
from ddtrack.hil.studies import reproduce
from ddtrack.hil.studies.pool import pool_map


def facts(d, lut: bool = True) -> dict:
    rep = d.scaling
    fx = d.firmware.fixed
    out = {
        "ranges": {"speed": rep.ranges.speed, "current": rep.ranges.current, "volt": rep.ranges.volt,
                   "position": rep.ranges.position},
        "formats": [{"name": f.name, "q": f.q, "word": f.word, "frac": f.frac, "lsb": f.lsb, "max": f.max_real,
                     "rounding": f.rounding, "overflow": f.overflow} for f in rep.formats],
        "headroom": [{"name": h.name, "worst_bits": h.bits, "limit_bits": 63 if h.limit > 1 << 32 else 31,
                      "holds": h.holds} for h in rep.headroom],
        "lqr": {"K": rep.k.tolist(), "K_q": rep.k_q.tolist(), "max_abs_dK": float(np.max(np.abs(rep.k - rep.k_q))),
                "rho": rep.rho, "rho_q": rep.rho_q},
        "pid_gains_q": rep.pid_gains_q,
        "refgen": {"sine_table_intervals": 1 << fx.refgen.trig_bits, "trig_error": rep.trig_error},
        "flc": {"mu_frac": fx.flc.mu_frac, "out_scale": fx.flc.out_scale, "out_scale_frac": fx.flc.out_scale_frac,
                "lut_nodes": [fx.flc.lut_n_e, fx.flc.lut_n_de], "lut_bytes": fx.flc.lut_word // 8 * len(fx.flc.lut),
                "centroid_den_min": rep.flc_d_min},
        "lqi": None if rep.lqi is None else {
            "K": rep.lqi.k.tolist(), "K_q": rep.lqi.k_q.tolist(), "max_abs_dK": float(np.max(np.abs(rep.lqi.k - rep.lqi.k_q))),
            "rho": rep.lqi.rho, "rho_q": rep.lqi.rho_q, "ts_q": rep.lqi.ts_q, "s_max": rep.lqi.s_max,
            "integral_lsb": rep.lqi.s_lsb, "ts_times_speed_lsb": rep.lqi.speed_lsb_step},
        "bounds": {k: {"const": b.const, "per_step": b.per_step, "at_1": b.at(1), "at_1000": b.at(1000),
                       "unit": b.unit, "note": b.note} for k, b in rep.bounds.items()},
    }
    if lut:
        lb = scaling.lut_bound(d.firmware, fx)
        out["bounds"]["flc_lut"] = {"per_step": lb.per_step, "measured": lb.measured, "remainder": lb.remainder,
                                    "arith": lb.arith, "verify_per_cell": lb.verify, "unit": "V",
                                    "note": "LUT vs float exact FLC, per inference (sampled bound)"}
    return out


def text(d, f: dict) -> str:
    lines = [f"Fixed-point design, {d.config.robot.La * 1e3:g} mH set. Every format: signed, rounding Nearest "
             "(ties toward +inf), overflow Saturate.", "",
             "Admissible ranges: |w| <= {speed:.4g} rad/s, |I| <= {current:.4g} A, |u| <= {volt:.4g} V, "
             "|x|,|y| <= {position:.4g} m".format(**f["ranges"]), "",
             f"{'quantity':40s} {'format':8s} {'word':>4s} {'frac':>4s} {'LSB':>10s} {'max':>12s}"]
    for x in f["formats"]:
        lines.append(f"{x['name']:40s} {x['q']:8s} {x['word']:4d} {x['frac']:4d} {x['lsb']:10.3g} {x['max']:12.6g}")
    lines += ["", "int64 / int32 headroom (worst |value| over all int32 inputs):"]
    for h in f["headroom"]:
        lines.append(f"  {h['name']:44s} 2^{h['worst_bits']:.2f} <= 2^{h['limit_bits']} - 1  "
                     f"{'holds' if h['holds'] else 'FAILS'}")
    q = f["lqr"]
    lines += ["", f"LQR gain quantized: max |K - K_q| = {q['max_abs_dK']:.3g}; spectral radius of Ad - Bd K "
                  f"{q['rho']:.9f}, of Ad - Bd K_q {q['rho_q']:.9f} (< 1: stable)",
              *([] if f["lqi"] is None else [
                  f"LQI gain quantized: max |K - K_q| = {f['lqi']['max_abs_dK']:.3g}; spectral radius of the augmented "
                  f"loop {f['lqi']['rho']:.9f}, quantized (with Ts_q) {f['lqi']['rho_q']:.9f}; integral limit "
                  f"s_max = {f['lqi']['s_max']:.6g} rad, LSB {f['lqi']['integral_lsb']:.3g} rad "
                  f"(Ts x one speed LSB = {f['lqi']['ts_times_speed_lsb']:.3g} rad)"]),
              "PID gains as quantized: " + ", ".join(f"{k} = {v:.9g}" for k, v in f["pid_gains_q"].items()),
              f"Reference: sine table of {f['refgen']['sine_table_intervals']} intervals per quarter wave (nearest node, "
              "third-order Taylor step), "
              f"error <= {f['refgen']['trig_error']:.3g}",
              f"FLC: memberships Q1.{f['flc']['mu_frac']}, centroid denominator >= {f['flc']['centroid_den_min']:.4g} "
              f"(units of one sample), LUT {f['flc']['lut_nodes'][0]}x{f['flc']['lut_nodes'][1]} nodes "
              f"({f['flc']['lut_bytes']} bytes)", "",
              "Worst-case |fixed - float| for admissible inputs (bound after n steps = const + per_step n):"]
    for k, b in f["bounds"].items():
        if k == "flc_lut":
            lines.append(f"  {'flc (LUT)':10s} {b['per_step']:.3g} {b['unit']} per inference: measured "
                         f"{b['measured']:.3g} on {b['verify_per_cell']}x{b['verify_per_cell']} points a cell, "
                         f"remainder {b['remainder']:.3g}, arithmetic {b['arith']:.3g}")
        else:
            lines.append(f"  {k:10s} n=1: {b['at_1']:.3g} {b['unit']}, n=1000: {b['at_1000']:.3g} {b['unit']}  "
                         f"({b['note']})")
    return "\n".join(lines)


def _em_case(task: tuple) -> tuple:
    cfg, param_set, traj, test, ctl, arith, path = task
    d = reproduce._design(cfg.robot_set(param_set))
    sc = scenarios.build(d.config, traj, test)
    with np.errstate(all="ignore"):
        em = run_case(d, sc, ctl, arith, flc_path=path).metrics.em
    return traj, test, ctl, arith if path == "exact" else "lut", em


# The project's own controllers compared too: the LQI and the outer loop (odometry, external fix).
BEYOND = ("lqi", "lqr+pose", "pid+pose", "lqi+pose", "flc+pose", "lqi+pose+ext", "lqg", "lqgi", "lqg+pose+ext",
          "lqgi+pose+ext")


def compare(cfg, param_set: str, jobs: int | None, progress=None) -> list[dict]:
    """EM of every case in float, fixed (exact FLC) and, for the FLC, fixed with the LUT.

    `progress(i, n, label)` after each run."""
    tasks = [(cfg, param_set, tr, te, c, a, p) for tr in TRAJECTORIES for te in TESTS for c in CONTROLLERS + BEYOND
             for a, p in (("float", "exact"), ("fixed", "exact"), ("fixed", "lut")) if p == "exact" or c == "flc"]
    jobs = jobs or os.cpu_count() or 1
    def collect(results) -> list:
        out = []
        for r in results:
            out.append(r)
            if progress:
                progress(len(out), len(tasks), f"{r[0]} T{r[1]} {r[2]} {r[3]}")
        return out

    if jobs <= 1:
        res = collect(map(_em_case, tasks))
    else:
        res = collect(pool_map(_em_case, tasks, jobs))
    table: dict = {}
    for tr, te, c, a, em in res:
        table.setdefault((tr, te, c), {})[a] = em
    return [{"trajectory": tr, "test": te, "controller": c, **v} for (tr, te, c), v in table.items()]


def _lut_seed_case(task: tuple) -> tuple:
    cfg, param_set, traj, test, seed = task
    d = reproduce._design(cfg.robot_set(param_set))
    sc = scenarios.build(d.config, traj, test, seed=seed)
    with np.errstate(all="ignore"):
        ex = run_case(d, sc, "flc", "fixed", flc_path="exact").metrics.em
        lu = run_case(d, sc, "flc", "fixed", flc_path="lut").metrics.em
    return traj, test, seed, ex, lu


BOOT = 10_000  # bootstrap resamples for the seed study's confidence intervals


def seed_stats(ex, lu, boot: int = BOOT, rng_seed: int = 0) -> dict:
    """Paired LUT/exact statistics over noise realisations: mean +- standard error of the ratio, and the
    heavy-tail-safe ones: the median of the paired log ratios and the ratio of the mean EMs, each with a
    95 % percentile-bootstrap interval (seeds resampled in pairs, a fixed generator: reproducible)."""
    ex, lu = np.asarray(ex, float), np.asarray(lu, float)
    ratio = lu / ex - 1
    lr = np.log(lu / ex)
    n = ex.size
    b = np.random.default_rng(rng_seed).integers(0, n, (boot, n))
    med = np.expm1(np.percentile(np.median(lr[b], axis=1), [2.5, 97.5]))
    rom = np.percentile(lu[b].mean(axis=1) / ex[b].mean(axis=1) - 1, [2.5, 97.5])
    return {"n": int(n), "exact_mean": float(ex.mean()),
            "exact_rel_sd": float(ex.std(ddof=1) / ex.mean()) if n > 1 else 0.0,
            "ratio_mean": float(ratio.mean()),
            "ratio_se": float(ratio.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0,
            "ratio_median": float(np.median(ratio)),
            "log_median": float(np.expm1(np.median(lr))), "log_median_ci": [float(med[0]), float(med[1])],
            "mean_ratio": float(lu.mean() / ex.mean() - 1), "mean_ratio_ci": [float(rom[0]), float(rom[1])],
            "ratio_min": float(ratio.min()), "ratio_max": float(ratio.max()),
            "within_2pct": int(np.sum(np.abs(ratio) <= 0.02))}


def lut_seeds(cfg, param_set: str, n: int, jobs: int | None, start: int = 1, cases=None) -> list[dict]:
    """The FLC LUT path against the exact path on the six paper cases (or `cases`, (trajectory, test)
    pairs) over n noise realisations (seeds noise_seed + start .. noise_seed + start + n - 1): the spread
    of the exact path's EM itself, and the paired LUT/exact statistics of `seed_stats`."""
    base = cfg.scenario.noise_seed
    cases = list(cases) if cases is not None else [(tr, te) for tr in TRAJECTORIES for te in TESTS]
    tasks = [(cfg, param_set, tr, te, base + start + k) for tr, te in cases for k in range(n)]
    jobs = jobs or os.cpu_count() or 1
    res = list(map(_lut_seed_case, tasks)) if jobs <= 1 else list(pool_map(_lut_seed_case, tasks, jobs))
    rows = []
    for tr, te in cases:
        ex = [r[3] for r in res if r[:2] == (tr, te)]
        lu = [r[4] for r in res if r[:2] == (tr, te)]
        rows.append({"trajectory": tr, "test": te, **seed_stats(ex, lu)})
    return rows


def lut_seeds_text(rows: list[dict]) -> str:
    out = ["FLC LUT vs exact path (fixed point), closed-loop EM over noise realisations (paired per seed;",
           "[a, b]: 95 % bootstrap intervals):", "",
           f"{'trajectory':10s} {'test':>4s} {'seeds':>5s} {'EM exact':>9s} {'sd/mean':>8s} "
           f"{'LUT/exact-1':>12s} {'+-se':>7s} {'median':>8s} {'median log ratio':>24s} "
           f"{'ratio of mean EMs':>25s} {'min':>8s} {'max':>8s} {'|.|<=2%':>8s}"]
    for r in rows:
        lo, hi = r["log_median_ci"]
        mlo, mhi = r["mean_ratio_ci"]
        out.append(f"{r['trajectory']:10s} {r['test']:4d} {r['n']:5d} {r['exact_mean']:9.4g} {r['exact_rel_sd']:8.1%} "
                   f"{r['ratio_mean']:+12.2%} {r['ratio_se']:7.2%} {r['ratio_median']:+8.2%} "
                   f"{r['log_median']:+7.2%} [{lo:+6.2%}, {hi:+6.2%}] {r['mean_ratio']:+7.2%} [{mlo:+6.2%}, {mhi:+6.2%}] "
                   f"{r['ratio_min']:+8.1%} {r['ratio_max']:+8.1%} {r['within_2pct']:5d}/{r['n']}")
    return "\n".join(out)


def compare_text(rows: list[dict]) -> str:
    out = ["Closed-loop EM, float vs fixed (same scenarios and noise):", "",
           f"{'trajectory':10s} {'test':>4s} {'ctl':12s} {'float':>9s} {'fixed':>9s} {'diff':>8s} {'LUT':>9s} {'diff':>8s}"]
    for r in rows:
        f, q = r["float"], r["fixed"]
        line = f"{r['trajectory']:10s} {r['test']:4d} {r['controller']:12s} {f:9.5g} {q:9.5g} {q / f - 1:+8.3%}"
        if "lut" in r:
            line += f" {r['lut']:9.5g} {r['lut'] / f - 1:+8.3%}"
        out.append(line)
    worst = max(abs(r["fixed"] / r["float"] - 1) for r in rows if r["controller"] in ("lqr", "pid"))
    worst_flc = max(abs(r["fixed"] / r["float"] - 1) for r in rows if r["controller"] == "flc")
    out += ["", f"LQR and PID: largest |EM_fixed / EM_float - 1| = {worst:.2e}; FLC (exact path): {worst_flc:.2e}."]
    lqi = [abs(r["fixed"] / r["float"] - 1) for r in rows if r["controller"] == "lqi"]
    if lqi:
        out.append(f"LQI: largest |EM_fixed / EM_float - 1| = {max(lqi):.2e}.")
    lqg = [abs(r["fixed"] / r["float"] - 1) for r in rows if r["controller"].startswith("lqg")]
    if lqg:
        out.append(f"LQG (lqg, lqgi, with and without the outer loop): largest |EM_fixed / EM_float - 1| = {max(lqg):.2e}.")
    outer = [abs(r["fixed"] / r["float"] - 1) for r in rows if "+pose" in r["controller"]
             and not r["controller"].startswith("flc")]
    flc_outer = [abs(r["fixed"] / r["float"] - 1) for r in rows if r["controller"].startswith("flc+pose")]
    if outer:
        out.append(f"Outer loop around LQR / PID / LQI: largest |EM_fixed / EM_float - 1| = {max(outer):.2e}"
                   + (f"; around the FLC {max(flc_outer):.2e} (its float loop is chaotic: docs/fixed_point.md)"
                      if flc_outer else "") + ".")
    return "\n".join(out)
