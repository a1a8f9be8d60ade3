"""Tables, result files and figures of a reproduction."""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
from ddtrack.codegen.config import CONTROLLERS, TESTS, TRAJECTORIES
from ddtrack.hil.sim import metrics
from ddtrack.hil.sim.scenarios import TRAJECTORY_NAMES
from ddtrack.hil.studies.paper import CONTROLLER_NAMES, PAPER
from ddtrack.hil.studies.pool import pool_map
from ddtrack.hil.studies.reproduce import Check, Row


# Units of the metrics (SPEC: EM = sum sqrt(ex^2 + ey^2 + etheta^2) Ts adds the heading error in rad to
# the position error in m; REM, LEM = sum tau^2 Ts). ASCII: they go into CSV headers and text tables.
UNITS = {"EM": "m s", "REM": "N^2 m^2 s", "LEM": "N^2 m^2 s", "chatter": "N m/s", "final_error": "m",
         "paper_EM": "m s", "paper_REM": "N^2 m^2 s", "paper_LEM": "N^2 m^2 s"}
UNITS_NOTE = ("Units: EM = sum sqrt(ex^2 + ey^2 + etheta^2) Ts in m s (the heading error in rad counted as m);\n"
              "REM, LEM = sum tau^2 Ts in N^2 m^2 s; chatter = mean |tau(k+1) - tau(k)| / Ts over both wheels in N m/s")
# The same for figure labels (mathtext).
EM_LABEL = r"m$\cdot$s"
EFFORT_LABEL = r"N$^2$m$^2$s"


def num(x: float | None, spec: str = ".4g") -> str:
    """A table cell: '?' for missing, 'inf' for a non-finite value."""
    if x is None:
        return "?"
    if not np.isfinite(x):
        return "inf"
    return format(x, spec)


def text_table(head: list[list[str]], body: list[list[str] | None], align: str, bars: tuple[int, ...] = (),
               indent: str = "") -> list[str]:
    """Columns as wide as their widest cell (header or number), so a wide number cannot shift a column.

    `head`: header rows; `body`: rows (None: a blank line); `align`: '<' or '>' per column; `bars`: a ' | '
    after these column indices; cells beyond the last column are appended as they are (flags)."""
    n = len(align)
    width = [max(len(r[i]) for r in head + [b for b in body if b is not None]) for i in range(n)]

    def line(cells: list[str]) -> str:
        parts = []
        for i in range(n):
            parts.append(f"{cells[i]:{align[i]}{width[i]}}")
            parts.append(" | " if i in bars else " ")
        return (indent + "".join(parts[:-1]) + "".join(cells[n:])).rstrip()

    out = [line(h) for h in head]
    out.append(indent + "-" * (len(line(head[0])) - len(indent)))
    out += ["" if b is None else line(b) for b in body]
    return out


def _ratio(ours: float, paper: float | None) -> str:
    if paper is None or not np.isfinite(ours):
        return "-"
    return f"{ours / paper:.2f}"


def main_table(rows: list[Row], param_set: str, title: str) -> str:
    tab = {(r.task.test, r.task.trajectory, r.task.controller): r for r in rows
           if r.task.param_set == param_set and not r.task.study}
    em, eff = UNITS["EM"], UNITS["REM"]
    head = [["trajectory", "test", "controller", "verdict", "sat", "EM", "paper", "ratio", "REM", "paper", "ratio",
             "LEM", "paper", "ratio", "chatter"],
            ["", "", "", "", "%", em, em, "", eff, eff, "", eff, eff, "", UNITS["chatter"]]]
    body: list[list[str] | None] = []
    for tr in TRAJECTORIES:
        if body and body[-1] is not None:
            body.append(None)
        for te in TESTS:
            for c in CONTROLLERS:
                r = tab.get((te, tr, c))
                if r is None:
                    continue
                p = PAPER[(te, tr)][c]
                body.append([TRAJECTORY_NAMES[tr], str(te), c.upper(), *verdict_cells(r), num(r.em), num(p[0]),
                             _ratio(r.em, p[0]), num(r.rem), num(p[1]), _ratio(r.rem, p[1]), num(r.lem), num(p[2]),
                             _ratio(r.lem, p[2]), num(r.chatter)])
    out = [title, ""] + text_table(head, body, "<><<>" + ">" * 10, bars=(2, 4, 7, 10, 13)) + ["", UNITS_NOTE]
    shown = [r for r in tab.values() if r.verdict is not None]
    if shown:
        worst = max(shown, key=lambda r: r.verdict.peak_ref / r.verdict.reachable)
        out.append(f"verdict: {verdict_legend()}; highest wheel-speed reference "
                   f"{worst.verdict.peak_ref:.4g} rad/s ({worst.task.trajectory} T{worst.task.test} "
                   f"{worst.task.controller}) of {worst.verdict.reachable:.4g} reachable")
    return "\n".join(out)


def verdict_cells(r: Row) -> list[str]:
    """The 'verdict' and 'sat %' cells: the verdict and the larger of the two wheels' saturated shares."""
    v = r.verdict
    if v is None:
        return ["-", "-"]
    return [v.verdict, f"{100 * max(v.sat_share_r, v.sat_share_l):.1f}"]


def verdict_legend() -> str:
    return (f"OK; SATURATED: a wheel's voltage at the limit on more than {100 * metrics.SATURATED_SHARE:g} % of the "
            "samples (sat % the larger wheel's share); CANNOT FOLLOW: wheel-speed reference beyond the motor's "
            "no-load speed at the supply limit; DIVERGED: the wheel loop does not follow its reference")


def study_table(rows: list[Row]) -> str:
    base = {(r.task.test, r.task.trajectory, r.task.controller): r for r in rows
            if r.task.param_set == "calibrated" and not r.task.study}
    studies = sorted({r.task.study for r in rows if r.task.study})
    out = ["Sensitivity to the open assumptions (calibrated set; EM, REM, LEM with the default beside)", ""]
    em, eff = UNITS["EM"], UNITS["REM"]
    head = [["trajectory", "test", "controller", "verdict", "EM", "default", "paper", "REM", "LEM", "chatter"],
            ["", "", "", "", em, em, em, eff, eff, UNITS["chatter"]]]
    for st in studies:
        out.append(f"  {st}:")
        body: list[list[str] | None] = []
        for r in rows:
            if r.task.study != st:
                continue
            b = base.get((r.task.test, r.task.trajectory, r.task.controller))
            p = PAPER[(r.task.test, r.task.trajectory)][r.task.controller]
            body.append([TRAJECTORY_NAMES[r.task.trajectory], str(r.task.test), r.task.controller.upper(),
                         r.verdict.verdict if r.verdict else "-",
                         num(r.em), num(b.em) if b else "-", num(p[0]), num(r.rem), num(r.lem), num(r.chatter)])
        out += text_table(head, body, "<><<" + ">" * 6, bars=(2, 3, 6), indent="    ")
        out.append("")
    out.append(UNITS_NOTE)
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
        w.writerow(csv_header(keys))
        for d in dicts:
            w.writerow(d)
    doc = {"results": dicts, "units": {k: UNITS[k] for k in keys if k in UNITS},
           "checks": [c.__dict__ for c in checks], **extra}
    (out_dir / "results.json").write_text(json.dumps(doc, indent=2, default=_json_default) + "\n", encoding="utf-8")


def csv_header(keys) -> dict[str, str]:
    """CSV column names with the unit where there is one: 'EM [m s]'."""
    return {k: f"{k} [{UNITS[k]}]" if k in UNITS else k for k in keys}


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, complex):
        return [o.real, o.imag]
    raise TypeError(type(o))


DPI = 150  # every PNG the studies write


def _heading_arrows(ax, pose: np.ndarray, color: str, length: float, n: int = 12) -> None:
    idx = np.linspace(0, len(pose) - 1, n).astype(int)
    ax.quiver(pose[idx, 0], pose[idx, 1], np.cos(pose[idx, 2]), np.sin(pose[idx, 2]), color=color,
              angles="xy", scale_units="xy", scale=1.0 / length, width=0.004, zorder=4)


def heading_handle(color: str = "r"):
    """Legend entry for the heading arrows (a quiver has no legend handle of its own)."""
    from matplotlib.lines import Line2D

    return Line2D([], [], color=color, ls="none", marker=r"$\rightarrow$", markersize=12, label="heading (actual)")


def _limits(arrays, pad: float = 0.05) -> tuple[float, float]:
    lo = min(float(np.nanmin(a)) for a in arrays)
    hi = max(float(np.nanmax(a)) for a in arrays)
    span = hi - lo or 1.0
    return lo - pad * span, hi + pad * span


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
    c, tr, param_set, by_test, path = job
    name = CONTROLLER_NAMES.get(c, c.upper())
    return case_figure(by_test, f"{name}, {TRAJECTORY_NAMES[tr]} ({param_set} parameters)", path)


def case_figure(by_test: list[Row | None], title: str, path: Path) -> Path:
    """`case_fig` written to `path`."""
    import matplotlib.pyplot as plt

    fig = case_fig(by_test, title)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def case_fig(by_test: list[Row | None], title: str):
    """Path with heading arrows, wheel speeds, torques; one column per test, every row on one scale."""
    import sys

    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:  # headless for the commands; a script's own backend stays
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [(te, r) for te, r in zip(TESTS, by_test) if r is not None]
    fig, axes = plt.subplots(3, len(cols), figsize=(max(5.5 * len(cols), 8.0), 12), constrained_layout=True, squeeze=False)
    recs = [r.record for _, r in cols]
    # One scale per row across the tests: the panels compare at a glance.
    # Same limits in both path panels, the narrow side widened to at least half the other (equal aspect).
    path_lim = [_limits([rec[s][:, k] for rec in recs for s in ("zd", "pose")]) for k in (0, 1)]
    half = max(hi - lo for lo, hi in path_lim) / 4
    path_lim = [(min(lo, (lo + hi) / 2 - half), max(hi, (lo + hi) / 2 + half)) for lo, hi in path_lim]
    t_lim = _limits([rec["t"] for rec in recs], 0.0)
    w_lim = _limits([rec[k] for rec in recs for k in ("wheel", "wheel_ref")])
    tau_lim = _limits([rec["torque"] for rec in recs])
    for col, (te, r) in enumerate(cols):
        rec = r.record
        ax = axes[0, col]
        ax.plot(rec["zd"][:, 0], rec["zd"][:, 1], "b--", lw=1.2, label="desired")
        ax.plot(rec["pose"][:, 0], rec["pose"][:, 1], "k-", lw=1.0, label="actual")
        _heading_arrows(ax, rec["pose"], "r", 0.06 * 2 * half)  # arrows 6 % of the panel's width
        ax.set_xlim(*path_lim[0])
        ax.set_ylim(*path_lim[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"Test {te}: EM {r.em:.4g} {EM_LABEL}")
        handles, _ = ax.get_legend_handles_labels()
        ax.legend(handles=handles + [heading_handle("r")], loc="best", fontsize=8)
        ax = axes[1, col]
        # Right wheel wide and pale, left thin on top: where they coincide both stay visible.
        ax.plot(rec["t"], rec["wheel"][:, 0], color="tab:blue", lw=2.6, alpha=0.55, zorder=2, label="w_r")
        ax.plot(rec["t"], rec["wheel"][:, 1], color="tab:orange", lw=1.0, zorder=3, label="w_l")
        ax.plot(rec["t"], rec["wheel_ref"][:, 0], "k:", lw=1, zorder=4, label="w_rd")
        ax.plot(rec["t"], rec["wheel_ref"][:, 1], "k--", lw=0.8, zorder=4, label="w_ld")
        ax.set_xlim(*t_lim)
        ax.set_ylim(*w_lim)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("wheel speed [rad/s]")
        ax.legend(loc="best", fontsize=8)
        ax = axes[2, col]
        ax.plot(rec["t"], rec["torque"][:, 0], color="tab:blue", lw=2.6, alpha=0.55, zorder=2, label="tau_r")
        ax.plot(rec["t"], rec["torque"][:, 1], color="tab:orange", lw=0.7, alpha=0.8, zorder=3, label="tau_l")
        ax.set_xlim(*t_lim)
        ax.set_ylim(*tau_lim)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("motor torque [N m]")
        ax.set_title(f"REM {r.rem:.3g} {EFFORT_LABEL}  LEM {r.lem:.3g} {EFFORT_LABEL}")
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(title + f"\nEM in {EM_LABEL} (heading error in rad counted as m); REM, LEM in {EFFORT_LABEL}")
    return fig


def flc_figures(p, out_dir: Path, n: int = 61) -> list[Path]:
    """The FLC's membership functions and control surface (the paper's Figs. 6 and 7), from the firmware's
    own fuzzification and inference, for the FlcParams `p` of the design."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ddtrack.firmware.flc import N_TERMS, FlcWheel, fuzzify

    out_dir.mkdir(parents=True, exist_ok=True)
    terms = ("NB", "NM", "NS", "ZE", "PS", "PM", "PB")
    out_unit = "V/step" if p.incremental else "V"
    universes = (("E = w_d - w", p.e_max, "rad/s"), ("dE = E(k) - E(k-1)", p.de_max, "rad/s per step"),
                 ("output" + (" (increment of the voltage)" if p.incremental else " (voltage)"), p.out_max, out_unit))
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), constrained_layout=True)
    for ax, (label, a, unit) in zip(axes, universes):
        # Inputs saturate into the end terms beyond +-a (shoulders); the output universe ends at +-a.
        x = np.linspace(-a, a, 1201) if ax is axes[2] else np.linspace(-1.2 * a, 1.2 * a, 1201)
        mu = np.zeros((N_TERMS, x.size))
        for k, v in enumerate(x):
            i, hi = fuzzify(float(v), a)
            mu[i, k] += 1.0 - hi
            mu[i + 1, k] += hi
        for j in range(N_TERMS):
            ax.plot(x, mu[j], lw=1.4, label=terms[j])
        ax.set_xlim(x[0], x[-1])
        ax.set_ylim(0, 1.08)
        ax.set_xlabel(f"{label} [{unit}]")
        ax.set_ylabel("membership")
        if ax is axes[0]:
            ax.legend(ncol=7, fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
    fig.suptitle("FLC membership functions (paper Fig. 6)")
    p1 = out_dir / "flc_membership.png"
    fig.savefig(p1, dpi=DPI)
    plt.close(fig)

    w = FlcWheel(p)
    e = np.linspace(-p.e_max, p.e_max, n)
    de = np.linspace(-p.de_max, p.de_max, n)
    u = np.array([[w.infer(float(a), float(b)) for a in e] for b in de])
    fig = plt.figure(figsize=(8, 6.5), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    ee, dd = np.meshgrid(e, de)
    ax.plot_surface(ee, dd, u, cmap="viridis", linewidth=0, antialiased=True)
    ax.set_xlabel("E [rad/s]")
    ax.set_ylabel("dE [rad/s per step]")
    ax.set_zlabel(f"output [{out_unit}]", labelpad=12)
    ax.set_title("FLC control surface, Table I rules, centre of gravity (paper Fig. 7)")
    p2 = out_dir / "flc_surface.png"
    fig.savefig(p2, dpi=DPI)
    plt.close(fig)
    return [p1, p2]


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
