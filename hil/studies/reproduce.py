"""The paper's section VI recomputed: 18 cases per parameter set, studies, checks.

Runs are independent, so they go to a process pool; every run is seeded, so
the result does not depend on the number of workers.
"""
from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Callable, Iterable

import numpy as np
from ddtrack.codegen.config import CONTROLLERS, TESTS, TRAJECTORIES, Config
from ddtrack.hil.sim import metrics, scenarios
from ddtrack.hil.sim.loop import CaseResult, run_case
from ddtrack.hil.studies.paper import PAPER
from ddtrack.hil.studies.pool import pool_map

if TYPE_CHECKING:  # python-control comes with the design tooling: imported only where a design is made
    from ddtrack.codegen.design import Design

PARAM_SETS = ("calibrated", "printed")


@dataclass(frozen=True)
class Task:
    """One closed-loop run. `study` names what it varies ('' for the main table)."""

    param_set: str
    trajectory: str
    test: int
    controller: str
    arith: str = "float"
    start: str | tuple[float, float, float] | None = None
    study: str = ""
    overrides: tuple[tuple[str, str, object], ...] = ()  # (section, field, value) on the config
    keep_record: bool = False

    @property
    def label(self) -> str:
        extra = f" [{self.study}]" if self.study else ""
        return f"{self.param_set:10s} {self.trajectory:6s} T{self.test} {self.controller}{extra}"


@dataclass
class Row:
    task: Task
    em: float
    rem: float
    lem: float
    chatter: float
    final_error: float  # pose error at the end [m]
    duration: float  # [s]
    diverged: bool
    verdict: metrics.Verdict | None = None  # OK / SATURATED / CANNOT FOLLOW / DIVERGED and its figures
    record: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def as_dict(self) -> dict:
        t = self.task
        d = {"param_set": t.param_set, "study": t.study, "trajectory": t.trajectory, "test": t.test,
             "controller": t.controller, "arith": t.arith, "EM": self.em, "REM": self.rem, "LEM": self.lem,
             "chatter": self.chatter, "final_error": self.final_error, "diverged": self.diverged}
        if self.verdict is not None:
            d.update(self.verdict.as_dict())
        # None for the project's own controllers and for a user path
        paper = PAPER.get((t.test, t.trajectory), {}).get(t.controller)
        if not t.study and paper is not None:
            d.update({"paper_EM": paper[0], "paper_REM": paper[1], "paper_LEM": paper[2]})
        return d


def config_for(cfg: Config, task: Task) -> Config:
    c = cfg.robot_set(task.param_set)
    for section, name, value in task.overrides:
        c = replace(c, **{section: replace(getattr(c, section), **{name: value})})
    return c


_DESIGNS: dict[Config, Design] = {}


def _design(c: Config) -> Design:
    if c not in _DESIGNS:
        from ddtrack.codegen.design import design

        _DESIGNS[c] = design(c)
    return _DESIGNS[c]


_FROZEN: dict[Config, object] = {}


def _frozen(c: Config):
    """What a run needs of the design (config and firmware parameters): this process's design if it made
    one, else the HIL design cache (hil/can/design.py), which imports python-control only on a miss."""
    if c in _DESIGNS:
        return _DESIGNS[c]
    if c not in _FROZEN:
        from ddtrack.hil.can.design import node_design

        _FROZEN[c] = node_design(c)
    return _FROZEN[c]


def row_from_result(task: Task, res: CaseResult) -> Row:
    rec = res.record
    m = res.metrics
    ts = res.scenario.ts
    err = rec.pose[-1, :2] - res.scenario.zd[rec.pose.shape[0] - 1, :2]
    row = Row(task=task, em=m.em, rem=m.rem, lem=m.lem, chatter=metrics.chatter(rec.torque, ts),
              final_error=float(np.hypot(*err)), duration=res.scenario.n_steps * ts,
              diverged=res.verdict.verdict == metrics.DIVERGED, verdict=res.verdict)
    if task.keep_record:
        row.record = {"t": res.scenario.t, "pose": rec.pose, "zd": res.scenario.zd[: rec.pose.shape[0]],
                      "wheel": rec.wheel, "wheel_ref": rec.wheel_ref, "torque": rec.torque, "volt": rec.volt}
    return row


def run_task(args: tuple[Config, Task]) -> Row:
    cfg, task = args
    c = config_for(cfg, task)
    d = _frozen(c)
    sc = scenarios.build(d.config, task.trajectory, task.test, start=task.start)
    with np.errstate(all="ignore"):
        res = run_case(d, sc, task.controller, task.arith)
    return row_from_result(task, res)


def main_tasks(arith: str = "float", param_sets: Iterable[str] = PARAM_SETS, keep_record: bool = True) -> list[Task]:
    return [Task(ps, traj, test, ctl, arith, keep_record=keep_record and ps == "calibrated")
            for ps in param_sets for traj in TRAJECTORIES for test in TESTS for ctl in CONTROLLERS]


def study_tasks(arith: str = "float") -> list[Task]:
    """Sensitivity of the comparison to the assumptions the paper leaves open."""
    tasks = []
    # Start pose: the paper's S and 8 errors suggest a robot started off the path.
    for traj in TRAJECTORIES:
        for ctl in CONTROLLERS:
            tasks.append(Task("calibrated", traj, 1, ctl, arith, start="origin", study="start=origin"))
    # Noise convention: variance = power instead of power / Ts.
    for traj in TRAJECTORIES:
        for test in TESTS:
            for ctl in CONTROLLERS:
                tasks.append(Task("calibrated", traj, test, ctl, arith, study="noise=variance",
                                  overrides=(("scenario", "noise_convention", "variance"),)))
    # FLC output form: absolute instead of incremental, with the universes that
    # `ddtrack tune-flc --mode absolute` chooses (the best robust point; docs/reproduction.md).
    absolute = (("flc", "mode", "absolute"), ("flc", "e_max", 0.5), ("flc", "de_max", 1.0), ("flc", "out_max", 4.0))
    for traj in TRAJECTORIES:
        for test in TESTS:
            tasks.append(Task("calibrated", traj, test, "flc", arith, study="flc=absolute", overrides=absolute))
    return tasks


def run_tasks(cfg: Config, tasks: list[Task], jobs: int | None = None,
              progress: Callable[[int, int, Row], None] | None = None) -> list[Row]:
    jobs = jobs or min(len(tasks), os.cpu_count() or 1)
    rows: list[Row] = []
    work = [(cfg, t) for t in tasks]
    if jobs <= 1:
        results: Iterable[Row] = map(run_task, work)
        for i, row in enumerate(results, 1):
            rows.append(row)
            if progress:
                progress(i, len(tasks), row)
        return rows
    for i, row in enumerate(pool_map(run_task, work, jobs), 1):
        rows.append(row)
        if progress:
            progress(i, len(tasks), row)
    return rows


def progress_printer(stream=sys.stderr) -> Callable[[int, int, Row], None]:
    t0 = time.perf_counter()
    tty = stream.isatty()

    def show(i: int, n: int, row: Row) -> None:
        bar = "#" * (20 * i // n)
        msg = f"[{bar:20s}] {i:3d}/{n} {time.perf_counter() - t0:5.1f}s  {row.task.label}  EM={row.em:.4g}"
        if tty:
            print("\r" + msg.ljust(100), end="" if i < n else "\n", file=stream, flush=True)
        else:
            print(msg, file=stream, flush=True)

    return show


# ---- the paper's qualitative conclusions, as checks -------------------------------------------

@dataclass(frozen=True)
class Check:
    claim: str
    criterion: str
    holds: bool
    detail: str


def _table(rows: list[Row], param_set: str) -> dict[tuple[int, str, str], Row]:
    return {(r.task.test, r.task.trajectory, r.task.controller): r for r in rows
            if r.task.param_set == param_set and not r.task.study}


def check_conclusions(rows: list[Row], param_set: str = "calibrated") -> list[Check]:
    tab = _table(rows, param_set)
    checks = []
    # 1. All three track well in Test 1.
    worst = max(((tab[(1, tr, c)].em / tab[(1, tr, c)].duration, tr, c)
                 for tr in TRAJECTORIES for c in CONTROLLERS))
    checks.append(Check("All three controllers track well in Test 1",
                        "mean pose error EM/T below 0.1 (m + rad) for every controller and trajectory",
                        worst[0] < 0.1, f"worst EM/T = {worst[0]:.3f} ({worst[2]}, {worst[1]})"))
    # 2. Under Test 2 the PID loses the circle.
    pid2 = tab[(2, "circle", "pid")].em
    pid1 = tab[(1, "circle", "pid")].em
    others = max(tab[(2, "circle", c)].em for c in ("lqr", "flc"))
    checks.append(Check("Under Test 2 the PID loses the circle",
                        "PID circle Test 2 EM is the highest of the three and more than twice its Test 1 EM",
                        pid2 > others and pid2 > 2 * pid1,
                        f"PID T2 {pid2:.3f}, best other T2 max {others:.3f}, PID T1 {pid1:.3f}"))
    # 3. On S and 8 the LQR has the lowest EM.
    bad = [f"{tr} T{te}" for tr in ("s", "eight") for te in TESTS
           if tab[(te, tr, "lqr")].em > min(tab[(te, tr, c)].em for c in ("pid", "flc"))]
    checks.append(Check("On S and 8 the LQR has the lowest EM", "LQR EM <= PID and FLC EM on S and 8, both tests",
                        not bad, "holds in all four rows" if not bad else "fails on " + ", ".join(bad)))
    # 4. The FLC chatters most.
    bad = [f"{tr} T{te}" for tr in TRAJECTORIES for te in TESTS
           if tab[(te, tr, "flc")].chatter < max(tab[(te, tr, c)].chatter for c in ("lqr", "pid"))]
    checks.append(Check("The FLC chatters most", "FLC torque chatter (mean |d tau|/Ts) highest in every row",
                        not bad, "holds in all six rows" if not bad else "fails on " + ", ".join(bad)))
    # 5. Table IV's effort pattern: PID lowest REM and LEM.
    bad = [f"{tr} T{te}" for tr in TRAJECTORIES for te in TESTS
           if tab[(te, tr, "pid")].rem > min(tab[(te, tr, c)].rem for c in ("lqr", "flc"))
           or tab[(te, tr, "pid")].lem > min(tab[(te, tr, c)].lem for c in ("lqr", "flc"))]
    checks.append(Check("The PID spends the least effort (Table IV)", "PID REM and LEM lowest in every row",
                        not bad, "holds in all six rows" if not bad else "fails on " + ", ".join(bad)))
    # 6. Test 2 costs more left-wheel effort (tauL_l is the larger torque).
    bad = [f"{tr} {c}" for tr in TRAJECTORIES for c in CONTROLLERS
           if tab[(2, tr, c)].lem <= tab[(1, tr, c)].lem]
    checks.append(Check("Test 2 raises the left wheel's effort", "LEM(Test 2) > LEM(Test 1) for every controller",
                        not bad, "holds everywhere" if not bad else "fails on " + ", ".join(bad)))
    return checks


def fmt(x: float | None, width: int = 8) -> str:
    if x is None:
        return "?".rjust(width)
    if not math.isfinite(x):
        return "inf".rjust(width)
    return f"{x:{width}.4g}"
