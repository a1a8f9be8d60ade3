"""Tables, result files and figures of a reproduction."""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
from ddtrack.codegen.config import CONTROLLERS, TESTS, TRAJECTORIES
from ddtrack.hil.sim.scenarios import TRAJECTORY_NAMES
from ddtrack.hil.studies.paper import CONTROLLER_NAMES, PAPER
from ddtrack.hil.studies.reproduce import Check, Row, fmt
from ddtrack.hil.studies.pool import pool_map


def _ratio(ours: float, paper: float | None) -> str:
    if paper is None or not np.isfinite(ours):
        return "    -"
    return f"{ours / paper:5.2f}"


def main_table(rows: list[Row], param_set: str, title: str) -> str:
    tab = {(r.task.test, r.task.trajectory, r.task.controller): r for r in rows
           if r.task.param_set == param_set and not r.task.study}
    out = [title, "",
           f"{'trajectory':10s} {'test':>4s} {'controller':10s} | {'EM':>8s} {'paper':>8s} {'ratio':>5s} | "
           f"{'REM':>8s} {'paper':>8s} {'ratio':>5s} | {'LEM':>8s} {'paper':>8s} {'ratio':>5s} | {'chatter':>8s}"]
    out.append("-" * len(out[-1]))
    for tr in TRAJECTORIES:
        for te in TESTS:
            for c in CONTROLLERS:
                r = tab.get((te, tr, c))
                if r is None:
                    continue
                p = PAPER[(te, tr)][c]
                flag = "  DIVERGED" if r.diverged else ""
                out.append(f"{TRAJECTORY_NAMES[tr]:10s} {te:4d} {c.upper():10s} | {fmt(r.em)} {fmt(p[0])} "
                           f"{_ratio(r.em, p[0])} | {fmt(r.rem)} {fmt(p[1])} {_ratio(r.rem, p[1])} | "
                           f"{fmt(r.lem)} {fmt(p[2])} {_ratio(r.lem, p[2])} | {fmt(r.chatter)}{flag}")
        out.append("")
    return "\n".join(out)


def study_table(rows: list[Row]) -> str:
    base = {(r.task.test, r.task.trajectory, r.task.controller): r for r in rows
            if r.task.param_set == "calibrated" and not r.task.study}
    studies = sorted({r.task.study for r in rows if r.task.study})
    out = ["Sensitivity to the open assumptions (calibrated set; EM, REM, LEM with the default beside)", ""]
    for st in studies:
        out.append(f"  {st}:")
        for r in rows:
            if r.task.study != st:
                continue
            b = base.get((r.task.test, r.task.trajectory, r.task.controller))
            p = PAPER[(r.task.test, r.task.trajectory)][r.task.controller]
            bem = fmt(b.em) if b else "       -"
            out.append(f"    {TRAJECTORY_NAMES[r.task.trajectory]:8s} T{r.task.test} {r.task.controller.upper():4s}"
                       f"  EM {fmt(r.em)} (default {bem}, paper {fmt(p[0])})  REM {fmt(r.rem)}  LEM {fmt(r.lem)}"
                       f"  chatter {fmt(r.chatter)}")
        out.append("")
    return "\n".join(out)


def checks_text(checks: list[Check]) -> str:
    out = ["The paper's conclusions, checked on the calibrated set:"]
    for c in checks:
        out.append(f"  [{'HOLDS' if c.holds else 'FAILS'}] {c.claim}: {c.detail}")
        out.append(f"          criterion: {c.criterion}")
    return "\n".join(out)


def write_results(rows: list[Row], checks: list[Check], extra: dict, out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    dicts = [r.as_dict() for r in rows]
    keys = list(dict.fromkeys(k for d in dicts for k in d))
    with open(out_dir / "results.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for d in dicts:
            w.writerow(d)
    doc = {"results": dicts, "checks": [c.__dict__ for c in checks], **extra}
    (out_dir / "results.json").write_text(json.dumps(doc, indent=2, default=_json_default) + "\n", encoding="utf-8")


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, complex):
        return [o.real, o.imag]
    raise TypeError(type(o))


def _heading_arrows(ax, pose: np.ndarray, color: str, n: int = 12) -> None:
    idx = np.linspace(0, len(pose) - 1, n).astype(int)
    ax.quiver(pose[idx, 0], pose[idx, 1], np.cos(pose[idx, 2]), np.sin(pose[idx, 2]), color=color,
              angles="xy", scale_units="xy", scale=4.0, width=0.004)


def figures(rows: list[Row], out_dir: Path, param_set: str = "calibrated", jobs: int | None = None) -> list[Path]:
    """Per (controller, trajectory): path / wheel speeds / torques, Test 1 beside Test 2."""
    out_dir.mkdir(parents=True, exist_ok=True)
    recs = {(r.task.test, r.task.trajectory, r.task.controller): r for r in rows
            if r.task.param_set == param_set and r.record is not None and not r.task.study}
    ctls = sorted({k[2] for k in recs}, key=lambda c: (c not in CONTROLLERS, c))
    work = [(c, tr, param_set, [recs.get((te, tr, c)) for te in TESTS], out_dir / f"{c}_{tr}.png")
            for c in ctls for tr in TRAJECTORIES if (1, tr, c) in recs]
    jobs = jobs or min(len(work), os.cpu_count() or 1)
    if jobs <= 1:
        return list(map(_figure, work))
    return list(pool_map(_figure, work, jobs))


def _figure(job) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c, tr, param_set, by_test, path = job
    fig, axes = plt.subplots(3, 2, figsize=(11, 12), constrained_layout=True)
    for col, (te, r) in enumerate(zip(TESTS, by_test)):
        if r is None:
            continue
        rec = r.record
        ax = axes[0, col]
        ax.plot(rec["zd"][:, 0], rec["zd"][:, 1], "b--", label="desired")
        ax.plot(rec["pose"][:, 0], rec["pose"][:, 1], "k-", label="actual")
        _heading_arrows(ax, rec["pose"], "r")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"Test {te}: EM {r.em:.4g}")
        ax.legend(loc="best", fontsize=8)
        ax = axes[1, col]
        ax.plot(rec["t"], rec["wheel"][:, 0], label="w_r")
        ax.plot(rec["t"], rec["wheel"][:, 1], label="w_l")
        ax.plot(rec["t"], rec["wheel_ref"][:, 0], "k:", lw=1, label="w_rd")
        ax.plot(rec["t"], rec["wheel_ref"][:, 1], "k--", lw=1, label="w_ld")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("wheel speed [rad/s]")
        ax.legend(loc="best", fontsize=8)
        ax = axes[2, col]
        ax.plot(rec["t"], rec["torque"][:, 0], label="tau_r")
        ax.plot(rec["t"], rec["torque"][:, 1], label="tau_l")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("motor torque [N m]")
        ax.set_title(f"REM {r.rem:.3g}  LEM {r.lem:.3g}")
        ax.legend(loc="best", fontsize=8)
    name = CONTROLLER_NAMES.get(c, c.upper())
    fig.suptitle(f"{name}, {TRAJECTORY_NAMES[tr]} ({param_set} parameters)")
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def design_facts(d) -> dict:
    return {"La": d.config.robot.La, "K": d.k.tolist(),
            "lqr_spectral_radius": float(np.max(np.abs(d.lqr_poles))),
            "pid_closed_loop_poles": [[float(p.real), float(p.imag)] for p in d.pid_poles],
            "pid_spectral_radius": float(np.max(np.abs(d.pid_poles))), "pid_stable": d.pid_stable}


def design_text(designs: dict) -> str:
    out = ["Design (discrete model by exact ZOH, Ts = "
           f"{designs['calibrated'].config.control.Ts * 1e3:g} ms; controllable on both sets):"]
    for ps, d in designs.items():
        k = np.array2string(d.k, precision=4, suppress_small=True).replace("\n", "")
        rho = np.max(np.abs(d.pid_poles))
        worst = d.pid_poles[np.argmax(np.abs(d.pid_poles))]
        verdict = "STABLE" if d.pid_stable else "UNSTABLE"
        out.append(f"  {ps:10s} La = {d.config.robot.La * 1e3:g} mH: LQR K = {k}, |eig(Ad - Bd K)| max "
                   f"{np.max(np.abs(d.lqr_poles)):.4f}; PID wheel loop {verdict}: pole "
                   f"{worst.real:.4f}{worst.imag:+.4f}j, |z| = {rho:.4f}")
    return "\n".join(out)
