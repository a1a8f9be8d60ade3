"""The fixed-point design as facts and text, and the float vs fixed closed-loop comparison (`ddtrack fixed`)."""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from ddtrack.codegen import scaling
from ddtrack.codegen.config import CONTROLLERS, TESTS, TRAJECTORIES
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import run_case
from ddtrack.hil.studies import reproduce


def facts(d, lut: bool = True) -> dict:
    rep = d.scaling
    fx = d.firmware.fixed
    out = {
        "ranges": {"speed": rep.ranges.speed, "current": rep.ranges.current, "volt": rep.ranges.volt,
                   "position": rep.ranges.position},
        "formats": [{"name": f.name, "q": f.q, "word": f.word, "frac": f.frac, "lsb": f.lsb, "max": f.max_real,
                     "rounding": f.rounding, "overflow": f.overflow} for f in rep.formats],
        "headroom": [{"name": h.name, "worst_bits": h.bits, "holds": h.holds} for h in rep.headroom],
        "lqr": {"K": rep.k.tolist(), "K_q": rep.k_q.tolist(), "max_abs_dK": float(np.max(np.abs(rep.k - rep.k_q))),
                "rho": rep.rho, "rho_q": rep.rho_q},
        "pid_gains_q": rep.pid_gains_q,
        "refgen": {"sine_table_intervals": 1 << fx.refgen.trig_bits, "trig_error": rep.trig_error},
        "flc": {"mu_frac": fx.flc.mu_frac, "out_scale": fx.flc.out_scale, "out_scale_frac": fx.flc.out_scale_frac,
                "lut_nodes": [fx.flc.lut_n_e, fx.flc.lut_n_de], "lut_bytes": 4 * len(fx.flc.lut),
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
    lines += ["", "int64 headroom (worst |value| over all int32 inputs):"]
    for h in f["headroom"]:
        lines.append(f"  {h['name']:44s} 2^{h['worst_bits']:.2f} <= 2^63 - 1  {'holds' if h['holds'] else 'FAILS'}")
    q = f["lqr"]
    lines += ["", f"LQR gain quantized: max |K - K_q| = {q['max_abs_dK']:.3g}; spectral radius of Ad - Bd K "
                  f"{q['rho']:.9f}, of Ad - Bd K_q {q['rho_q']:.9f} (< 1: stable)",
              *([] if f["lqi"] is None else [
                  f"LQI gain quantized: max |K - K_q| = {f['lqi']['max_abs_dK']:.3g}; spectral radius of the augmented "
                  f"loop {f['lqi']['rho']:.9f}, quantized (with Ts_q) {f['lqi']['rho_q']:.9f}; integral limit "
                  f"s_max = {f['lqi']['s_max']:.6g} rad, LSB {f['lqi']['integral_lsb']:.3g} rad "
                  f"(Ts x one speed LSB = {f['lqi']['ts_times_speed_lsb']:.3g} rad)"]),
              "PID gains as quantized: " + ", ".join(f"{k} = {v:.9g}" for k, v in f["pid_gains_q"].items()),
              f"Reference: sine table of {f['refgen']['sine_table_intervals']} intervals per quarter wave, "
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
BEYOND = ("lqi", "lqr+pose", "pid+pose", "lqi+pose", "flc+pose", "lqi+pose+ext")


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
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            res = collect(pool.map(_em_case, tasks, chunksize=1))
    table: dict = {}
    for tr, te, c, a, em in res:
        table.setdefault((tr, te, c), {})[a] = em
    return [{"trajectory": tr, "test": te, "controller": c, **v} for (tr, te, c), v in table.items()]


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
    outer = [abs(r["fixed"] / r["float"] - 1) for r in rows if "+pose" in r["controller"]
             and not r["controller"].startswith("flc")]
    flc_outer = [abs(r["fixed"] / r["float"] - 1) for r in rows if r["controller"].startswith("flc+pose")]
    if outer:
        out.append(f"Outer loop around LQR / PID / LQI: largest |EM_fixed / EM_float - 1| = {max(outer):.2e}"
                   + (f"; around the FLC {max(flc_outer):.2e} (its float loop is chaotic: docs/fixed_point.md)"
                      if flc_outer else "") + ".")
    return "\n".join(out)
