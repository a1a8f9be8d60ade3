"""The project's own controllers beside the reproduction (SPEC section 4, docs/beyond.md).

`ddtrack reproduce --beyond` runs these on the calibrated set, every (trajectory, test), and
reports them in their own table against the targets of issue 6: EM at most a tenth of the
paper's best EM for the row, with REM + LEM no higher than the paper's LQR. The paper's rows,
tables and conclusion checks never see them (`is_beyond` splits the rows first).

Evidence runs ("why a row is missed") vary one assumption each, and `odometry_drift` measures
what the wheel-speed noise does to dead reckoning.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from ddtrack.codegen.config import CONTROLLERS, TESTS, TRAJECTORIES, Config
from ddtrack.codegen.design import Design
from ddtrack.hil.sim import metrics, scenarios
from ddtrack.hil.sim.loop import ControllerSide, run_case
from ddtrack.hil.sim.scenarios import TRAJECTORY_NAMES
from ddtrack.hil.studies.paper import PAPER
from ddtrack.hil.studies.report import DPI, EM_LABEL, UNITS, UNITS_NOTE, num, text_table
from ddtrack.hil.studies.reproduce import Row, Task, _design

BEYOND_CONTROLLERS = ("lqi", "lqr+pose", "pid+pose", "flc+pose", "lqi+pose",
                      "lqr+pose+ext", "pid+pose+ext", "flc+pose+ext", "lqi+pose+ext")
EM_FACTOR = 0.1  # target: EM <= EM_FACTOR * the paper's best EM in the row


def _diag(*v: float) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(x if i == j else 0.0 for j in range(len(v))) for i, x in enumerate(v))


# A gain set tuned for the circle alone: stiff inner loop, fast start, fast outer loop.
STIFF = (("beyond", "lqi_Q", _diag(100.0, 100.0, 0.0, 0.0, 1e4, 1e4)), ("beyond", "wheel_accel_max", 40.0),
         ("beyond", "kx", 5.0), ("beyond", "ky", 25.0), ("beyond", "kth", 10.0))

# (study name, overrides, controllers, rows): one assumption changed per study (or one named set).
_ROWS_CIRCLE = tuple((("circle", te) for te in TESTS))
_ALL_ROWS = tuple((tr, te) for tr in TRAJECTORIES for te in TESTS)
EVIDENCE = (
    ("beyond:noise off", (("scenario", "noise_power", 0.0),), ("lqi+pose", "pid+pose"), _ALL_ROWS),
    ("beyond:perfect fix", (("beyond", "ext_sigma_xy", 1e-6), ("beyond", "ext_sigma_theta", 1e-6)),
     ("lqi+pose+ext",), _ROWS_CIRCLE),
    ("beyond:fix 0.2 mm / 1 mrad", (("beyond", "ext_sigma_xy", 2e-4), ("beyond", "ext_sigma_theta", 1e-3)),
     ("lqi+pose+ext",), _ROWS_CIRCLE),
    ("beyond:fix 5 mm / 20 mrad", (("beyond", "ext_sigma_xy", 5e-3), ("beyond", "ext_sigma_theta", 2e-2)),
     ("lqi+pose+ext",), _ALL_ROWS),
    ("beyond:noise=variance", (("scenario", "noise_convention", "variance"),), ("lqi+pose", "lqi+pose+ext"),
     _ALL_ROWS),
    ("beyond:stiff gains", STIFF, ("lqi+pose+ext",), _ALL_ROWS),
    ("beyond:stiff, variance, 1 mrad",
     STIFF + (("scenario", "noise_convention", "variance"), ("beyond", "ext_sigma_theta", 1e-3)),
     ("lqi+pose+ext",), _ALL_ROWS),
)


def is_beyond(task: Task) -> bool:
    return task.controller not in CONTROLLERS


def targets(trajectory: str, test: int) -> tuple[float, float, str]:
    """(EM target, REM + LEM target, name of the paper's best controller in the row)."""
    row = PAPER[(test, trajectory)]
    best = min(row, key=lambda c: row[c][0])
    lqr = row["lqr"]
    return EM_FACTOR * row[best][0], lqr[1] + lqr[2], best


def meets(r: Row) -> tuple[bool, bool]:
    em_t, eff_t, _ = targets(r.task.trajectory, r.task.test)
    return bool(r.em <= em_t and not r.diverged), bool(r.rem + r.lem <= eff_t)


def beyond_tasks(arith: str = "float", keep_record: bool = True) -> list[Task]:
    return [Task("calibrated", tr, te, c, arith, keep_record=keep_record)
            for tr in TRAJECTORIES for te in TESTS for c in BEYOND_CONTROLLERS]


def evidence_tasks(arith: str = "float") -> list[Task]:
    return [Task("calibrated", tr, te, c, arith, study=name, overrides=ov)
            for name, ov, ctls, rows in EVIDENCE for tr, te in rows for c in ctls]


# ---- odometry drift -----------------------------------------------------------------------------

def _drift_run(args: tuple[Config, str, int, int]) -> tuple[str, int, float, float, float]:
    cfg, trajectory, test, seed = args
    c = cfg.robot_set("calibrated")
    d = _design(c)
    sc = scenarios.build(c, trajectory, test, seed=seed)
    est = np.zeros((sc.n_steps, 3))

    def log(k: int, side: ControllerSide) -> None:
        p = side.tracker.estimator.pose
        est[k] = (p.x, p.y, p.theta)

    res = run_case(d, sc, "lqi+pose+odo", observer=log)
    err = est - res.record.pose
    final = err[-1]
    return (trajectory, seed, float(np.hypot(final[0], final[1])), float(metrics.wrap_angle(final[2])),
            float(np.sum(np.sqrt(err[:, 0] ** 2 + err[:, 1] ** 2 + metrics.wrap_angle(err[:, 2]) ** 2)) * sc.ts))


@dataclass(frozen=True)
class Drift:
    trajectory: str
    duration: float
    seeds: int
    rms_final_position: float  # [m]
    rms_final_heading: float  # [rad]
    predicted_heading: float  # [rad], random-walk rate from the design times sqrt(N)
    mean_em_of_estimate: float  # sum |estimate - true| Ts, mean over seeds


def odometry_drift(cfg: Config, d: Design, seeds: int = 16, jobs: int | None = None) -> list[Drift]:
    """Dead-reckoning error of the outer loop's odometry (lqi+pose, Test 1) over `seeds` noise seeds."""
    work = [(cfg, tr, 1, s) for tr in TRAJECTORIES for s in range(1, seeds + 1)]
    jobs = jobs or min(len(work), os.cpu_count() or 1)
    if jobs <= 1:
        res = list(map(_drift_run, work))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            res = list(pool.map(_drift_run, work))
    c = d.config
    q_th = d.beyond.odometry.q_th
    out = []
    for tr in TRAJECTORIES:
        rs = [r for r in res if r[0] == tr]
        n = int(round(scenarios.duration(c, tr) / c.control.Ts))
        out.append(Drift(trajectory=tr, duration=n * c.control.Ts, seeds=len(rs),
                         rms_final_position=float(np.sqrt(np.mean([r[2] ** 2 for r in rs]))),
                         rms_final_heading=float(np.sqrt(np.mean([r[3] ** 2 for r in rs]))),
                         predicted_heading=math.sqrt(q_th * n), mean_em_of_estimate=float(np.mean([r[4] for r in rs]))))
    return out


# ---- text ---------------------------------------------------------------------------------------

def design_text(d: Design, cfg: Config) -> str:
    b = d.beyond
    o = b.outer
    k = np.array2string(b.k_lqi[0], precision=4, suppress_small=True)
    lines = ["Beyond-the-paper design (calibrated set):",
             f"  LQI (augmented model controllable, rank 6): K row r = {k} on [e_wr, e_wl, e_ir, e_il, s_r, s_l], "
             f"|eig| max {np.max(np.abs(b.lqi_poles)):.4f}",
             *_wheel_facts_lines(d, cfg),
             f"  outer loop: kx {o.kx:g} 1/s, ky {o.ky:g} 1/m^2, kth {o.kth:g} 1/s, |dv| <= {o.dv_max:g} m/s, "
             f"|domega| <= {o.domega_max:g} rad/s, wheel reference slew {o.dw_max / o.ts:g} rad/s^2",
             f"  external-fix filter gains (steady-state Kalman, wheel noise {b.odometry.sigma_w:.4g} rad/s, fix "
             f"{cfg.beyond.ext_sigma_xy * 1e3:g} mm / {cfg.beyond.ext_sigma_theta * 1e3:g} mrad): l_xy {o.l_xy:.4f}, "
             f"l_th {o.l_th:.4f}"]
    for tr in TRAJECTORIES:
        sc = scenarios.build(d.config, tr, 1)
        dz = np.diff(sc.zd, axis=0)
        v = float(np.mean(np.hypot(dz[:, 0], dz[:, 1]))) / sc.ts
        om = float(np.mean(dz[:, 2])) / sc.ts
        poles = b.outer_poles(d.config, v, om)
        lines.append(f"  linearised outer-loop poles at the {TRAJECTORY_NAMES[tr]}'s mean v_d {v:.3f} m/s, "
                     f"omega_d {om:.3f} rad/s: " + ", ".join(f"{p.real:.3f}{p.imag:+.3f}j" for p in poles))
    return "\n".join(lines)


def _wheel_facts_lines(d: Design, cfg: Config) -> list[str]:
    from ddtrack.codegen.design_beyond import wheel_loop_facts

    k, kl = d.beyond.k_lqi, d.k
    lines = []
    for name, f in (("LQI", wheel_loop_facts(cfg, k[0, 0], k[0, 2], k[0, 4])),
                    ("LQR", wheel_loop_facts(cfg, kl[0, 0], kl[0, 2], None))):
        lines.append(f"  {name} wheel loop on the linear model: measurement noise costs {f.noise_effort_rate:.4f} "
                     f"(N m)^2 per second per wheel (REM or LEM per s); a 0.5 Hz load torque leaves "
                     f"{f.disturbance_gain:.3f} rad/s of speed error per N m")
    return lines


def effort_floor(cfg: Config, trajectory: str, test: int) -> float:
    """REM + LEM of following the feedforward wheel speeds exactly (B w + J dw/dt + tauL), the
    robot already moving at the start: the part of the effort no controller can avoid."""
    c = cfg.robot_set("calibrated")
    rb = c.robot
    sc = scenarios.build(c, trajectory, test)
    dz = np.diff(sc.zd, axis=0)
    th = sc.zd[:-1, 2]
    lin = (np.cos(th) * dz[:, 0] + np.sin(th) * dz[:, 1]) / (rb.r * sc.ts)
    rot = rb.d * dz[:, 2] / (2.0 * rb.r * sc.ts)
    load = np.array([sc.load(t) for t in sc.t])
    total = 0.0
    for j, w in enumerate((lin + rot, lin - rot)):
        tau = rb.B * w + rb.J * np.gradient(w, sc.ts) + load[:, j]
        total += float(np.sum(tau * tau) * sc.ts)
    return total


def _paper_best_reproduced(paper_rows: list[Row], tr: str, te: int) -> Row | None:
    rs = [r for r in paper_rows if r.task.param_set == "calibrated" and not r.task.study
          and r.task.trajectory == tr and r.task.test == te]
    return min(rs, key=lambda r: r.em) if rs else None


def main_rows(rows: list[Row]) -> list[Row]:
    return [r for r in rows if is_beyond(r.task) and not r.task.study]


def targets_table(rows: list[Row], paper_rows: list[Row], cfg: Config) -> str:
    tab = {(r.task.trajectory, r.task.test, r.task.controller): r for r in main_rows(rows)}
    out = ["Beyond the paper: the project's own controllers (calibrated set; the paper's rows above are untouched)",
           f"Target per row: EM <= {EM_FACTOR:g} x the paper's best EM, and REM + LEM <= the paper's LQR REM + LEM. "
           "'+pose': outer loop on odometry; '+pose+ext': on odometry fused with an external pose fix.", ""]
    for tr in TRAJECTORIES:
        for te in TESTS:
            em_t, eff_t, best = targets(tr, te)
            pb = _paper_best_reproduced(paper_rows, tr, te)
            rep = f"; best paper controller as reproduced: {pb.task.controller.upper()} EM {pb.em:.4g}" if pb else ""
            out.append(f"{TRAJECTORY_NAMES[tr]} / Test {te}: EM target {em_t:.4g} m s (paper best {best.upper()} "
                       f"{PAPER[(te, tr)][best][0]:g}), REM+LEM target {eff_t:.3g} N^2 m^2 s (following the path exactly "
                       f"from a moving start needs {effort_floor(cfg, tr, te):.3g}){rep}")
            body = []
            for c in BEYOND_CONTROLLERS:
                r = tab.get((tr, te, c))
                if r is None:
                    continue
                ok_em, ok_eff = meets(r)
                flag = "  MEETS TARGET" if ok_em and ok_eff else ""
                flag += "  DIVERGED" if r.diverged else ""
                body.append([c, num(r.em), num(r.rem), num(r.lem), num(r.rem + r.lem), "ok" if ok_em else "no",
                             "ok" if ok_eff else "no", num(r.chatter), flag])
            em, eff = UNITS["EM"], UNITS["REM"]
            out += text_table([["controller", "EM", "REM", "LEM", "REM+LEM", "EM", "effort", "chatter"],
                               ["", em, eff, eff, eff, "met", "met", UNITS["chatter"]]], body, "<>>>>>>>",
                              bars=(0, 4, 6), indent="  ")
            out.append("")
    out.append(UNITS_NOTE)
    return "\n".join(out)


def verdicts(rows: list[Row]) -> dict[tuple[str, int], list[str]]:
    """(trajectory, test) -> controllers meeting both targets."""
    res: dict[tuple[str, int], list[str]] = {(tr, te): [] for tr in TRAJECTORIES for te in TESTS}
    for r in main_rows(rows):
        if all(meets(r)):
            res[(r.task.trajectory, r.task.test)].append(r.task.controller)
    return res


def _find(rows: list[Row], study: str, tr: str, te: int, c: str) -> Row | None:
    for r in rows:
        t = r.task
        if t.study == study and t.trajectory == tr and t.test == te and t.controller == c:
            return r
    return None


def summary_text(rows: list[Row]) -> str:
    v = verdicts(rows)
    mr = main_rows(rows)
    out = ["Which rows make the target:"]
    for (tr, te), ctls in v.items():
        em_t, eff_t, _ = targets(tr, te)
        name = f"{TRAJECTORY_NAMES[tr]} / Test {te}"
        if ctls:
            out.append(f"  [MAKES IT] {name}: {', '.join(ctls)}")
            continue
        cand = [r for r in mr if r.task.trajectory == tr and r.task.test == te and not r.diverged]
        best_em = min(cand, key=lambda r: r.em)
        best_eff_ok = [r for r in cand if r.rem + r.lem <= eff_t]
        why = [f"lowest EM {best_em.em:.4g} ({best_em.task.controller}) vs target {em_t:.4g}"]
        if best_eff_ok:
            b = min(best_eff_ok, key=lambda r: r.em)
            why.append(f"lowest EM within the effort target {b.em:.4g} ({b.task.controller})")
        ok_em = [r for r in cand if r.em <= em_t]
        if ok_em:
            b = min(ok_em, key=lambda r: r.rem + r.lem)
            why.append(f"lowest effort within the EM target {b.rem + b.lem:.3g} ({b.task.controller}) vs {eff_t:.3g}")
        out.append(f"  [MISSED]   {name}: " + "; ".join(why))
    # Evidence: what limits the circle (and whatever else is missed).
    missed = [k for k, c in v.items() if not c]
    if missed:
        out.append("")
        out.append("Why (one assumption or one named set changed per run; EM / REM+LEM):")
        for name, _, ctls, rws in EVIDENCE:
            parts = []
            for tr, te in rws:
                for c in ctls:
                    r = _find(rows, name, tr, te, c)
                    if r is None:
                        continue
                    em_t, eff_t, _ = targets(tr, te)
                    mark = "*" if r.em <= em_t and r.rem + r.lem <= eff_t else ""
                    parts.append(f"{tr[:6]} T{te} {c} {r.em:.4g}/{r.rem + r.lem:.3g}{mark}")
            if parts:
                out.append(f"  {name.split(':', 1)[1]:22s}: " + "; ".join(parts))
        out.append("  (* = both targets met under that assumption)")
    return "\n".join(out)


def drift_text(drift: list[Drift]) -> str:
    out = ["What the wheel-speed noise does to odometry (lqi+pose, Test 1, estimate vs true pose):"]
    for dr in drift:
        out.append(f"  {TRAJECTORY_NAMES[dr.trajectory]:8s} {dr.duration:4.0f} s, {dr.seeds} seeds: final position "
                   f"error RMS {dr.rms_final_position:.4f} m, heading RMS {dr.rms_final_heading:.4f} rad "
                   f"(random walk predicts {dr.predicted_heading:.4f}); sum |error| Ts {dr.mean_em_of_estimate:.3f}")
    return "\n".join(out)


def as_dict(rows: list[Row], drift: list[Drift] | None) -> dict:
    res = []
    for r in rows:
        d = r.as_dict()
        em_t, eff_t, _ = targets(r.task.trajectory, r.task.test)
        d.update({"target_EM": em_t, "target_effort": eff_t})
        if not r.task.study:
            ok_em, ok_eff = meets(r)
            d.update({"meets_EM": ok_em, "meets_effort": ok_eff})
        res.append(d)
    v = verdicts(rows)
    return {"results": res, "rows_meeting_target": {f"{tr} T{te}": c for (tr, te), c in v.items()},
            "odometry_drift": [dr.__dict__ for dr in drift] if drift else None}


# ---- figures ------------------------------------------------------------------------------------

def comparison_figures(paper_rows: list[Row], rows: list[Row], out_dir: Path,
                       show: tuple[str, ...] = ("lqi", "lqi+pose", "lqi+pose+ext", "pid+pose+ext")) -> list[Path]:
    """Per trajectory: pose error over time, paper controllers (as reproduced) beside the project's own."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    recs = {(r.task.trajectory, r.task.test, r.task.controller): r for r in paper_rows + main_rows(rows)
            if r.record is not None and r.task.param_set == "calibrated" and not r.task.study}
    paths = []
    for tr in TRAJECTORIES:
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True, sharey=True)
        for ax, te in zip(axes, TESTS):
            em_t, _, _ = targets(tr, te)
            for c in CONTROLLERS + show:
                r = recs.get((tr, te, c))
                if r is None:
                    continue
                rec = r.record
                e = rec["zd"] - rec["pose"]
                err = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2 + metrics.wrap_angle(e[:, 2]) ** 2)
                style = "--" if c in CONTROLLERS else "-"
                ax.semilogy(rec["t"], np.maximum(err, 1e-6), style, lw=1, label=f"{c} (EM {r.em:.3g} {EM_LABEL})")
            duration = rec["t"][-1] + (rec["t"][1] - rec["t"][0])
            ax.axhline(em_t / duration, color="k", lw=0.8, ls=":", label="mean error at the EM target")
            ax.set_ylim(bottom=1e-4)
            ax.set_title(f"{TRAJECTORY_NAMES[tr]} / Test {te}")
            ax.set_xlabel("t [s]")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7, loc="lower right")
        axes[0].set_ylabel("|pose error| [m, with the heading error in rad counted as m]")
        fig.suptitle("Paper controllers (dashed, as reproduced) and the project's own (solid)")
        p = out_dir / f"beyond_{tr}.png"
        fig.savefig(p, dpi=DPI)
        plt.close(fig)
        paths.append(p)
    return paths
