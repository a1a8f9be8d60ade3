"""Monte Carlo robustness sweep (docs/beyond.md): the plant's J, B, Ra, La, km, kb each drawn
uniformly within +-spread of nominal, and a fresh noise seed, per run; the controllers keep the
nominal design.

Run i draws its factors and noise seed from SeedSequence([seed, i]) only, so a run's result does
not depend on which controllers are swept, on the chunking or on the number of workers. Every
controller sees the same M plants and noise (paired comparison).

Speed: the runs of one chunk share one `Plant` in batch mode (the one plant model, with array
state and per-run parameters), and one firmware `Tracker` per run, as an MCU would run it. Chunks
go to a process pool.
"""
from __future__ import annotations

import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, fields, replace
from typing import Callable

import numpy as np
from ddtrack.codegen.config import TRAJECTORIES, Config, RobotConfig
from ddtrack.codegen.design import Design, design
from ddtrack.codegen.errors import ParamError
from ddtrack.firmware import ARITHMETICS, Measurement
from ddtrack.hil.sim import metrics, scenarios
from ddtrack.hil.sim.loop import ControllerSide, fill_measurement, split_controller
from ddtrack.hil.sim.plant import Plant
from ddtrack.hil.sim.scenarios import Scenario
from ddtrack.hil.studies.paper import PAPER

SWEPT = ("J", "B", "Ra", "La", "km", "kb")
QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
MAX_CHUNK = 250  # runs per batch: large enough that numpy's per-call cost is amortized


@dataclass(frozen=True)
class SweepSpec:
    runs: int
    seed: int
    controllers: tuple[str, ...]
    trajectory: str
    test: int
    spread: float = 0.2
    param_set: str = "calibrated"
    arith: str = "float"  # the firmware's arithmetic: how the fixed-point loops hold up off-nominal

    def check(self) -> None:
        if self.runs < 1:
            raise ParamError("--runs", self.runs, "must be >= 1")
        if self.seed < 0:
            raise ParamError("--seed", self.seed, "must be >= 0")
        if not 0.0 <= self.spread < 1.0:
            raise ParamError("--spread", self.spread, "must be in [0, 1)")
        if self.trajectory not in TRAJECTORIES:
            raise ParamError("--trajectory", self.trajectory, f"must be one of {', '.join(TRAJECTORIES)}")
        if self.test not in (1, 2):
            raise ParamError("--test", self.test, "must be 1 or 2")
        if not self.controllers:
            raise ParamError("--controllers", "", "must name at least one controller")
        for c in self.controllers:
            split_controller(c)
        if self.arith not in ARITHMETICS:
            raise ParamError("--arith", self.arith, f"must be one of {', '.join(ARITHMETICS)}")
        if len(set(self.controllers)) != len(self.controllers):
            raise ParamError("--controllers", ",".join(self.controllers), "names a controller twice")


def draw(spec: SweepSpec, i: int) -> tuple[np.ndarray, int]:
    """Run i's parameter factors (in SWEPT order) and noise seed."""
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, i]))
    factors = rng.uniform(1.0 - spec.spread, 1.0 + spec.spread, size=len(SWEPT))
    return factors, int(rng.integers(0, 2**31 - 1))


def batch_robot(nominal: RobotConfig, factors: np.ndarray) -> RobotConfig:
    """A RobotConfig whose swept fields are arrays of shape (M,) (factors: (M, len(SWEPT)))."""
    return replace(nominal, **{name: getattr(nominal, name) * factors[:, j] for j, name in enumerate(SWEPT)})


class BatchPlantSide:
    """M simulators stepped together: one batch `Plant`, per-run noise, the logs the metrics need."""

    def __init__(self, scs: list[Scenario], robot: RobotConfig) -> None:
        sc = scs[0]
        self.m = len(scs)
        self.scenario = sc
        self.plant = Plant(robot, sc.ts, sc.substeps, sc.load, batch=True)
        self.plant.reset(*(np.full(self.m, v) for v in sc.start), *(np.zeros(self.m) for _ in range(4)))
        self.noise = np.stack([s.noise for s in scs], axis=1)  # (n, M, 4)
        self.pose_noise = None if sc.pose_noise is None else np.stack([s.pose_noise for s in scs], axis=1)
        self.meas = [Measurement() for _ in range(self.m)]
        n = sc.n_steps
        self.pose = np.zeros((n, self.m, 3))
        self.torque = np.zeros((n, self.m, 2))
        self.wheel = np.zeros((n, self.m, 2))  # true w_r, w_l
        self.wheel_ref = np.zeros((n, self.m, 2))  # the firmware's reference (filled by run_batch)
        self.k = 0

    def measure(self) -> list[Measurement]:
        p, k = self.plant, self.k
        pose = np.stack([p.x, p.y, p.theta], axis=1)
        self.pose[k] = pose
        self.torque[k] = np.stack(p.torques(), axis=1)
        self.wheel[k] = np.stack([p.w_r, p.w_l], axis=1)
        true_wi = np.stack([p.w_r, p.w_l, p.i_r, p.i_l], axis=1).tolist()
        noise = self.noise[k].tolist()
        poses = pose.tolist()
        pn = None if self.pose_noise is None else self.pose_noise[k].tolist()
        for j, m in enumerate(self.meas):
            fill_measurement(m, true_wi[j], noise[j], poses[j], None if pn is None else pn[j])
        return self.meas

    def apply(self, v_r: np.ndarray, v_l: np.ndarray) -> None:
        self.plant.step(v_r, v_l)
        self.k += 1

    def results(self) -> list[tuple[float, float, float, bool]]:
        """(EM, REM, LEM, diverged) per run, by the same metric code as every other run."""
        zd = self.scenario.zd[: self.k]
        out = []
        for j in range(self.m):
            pose = self.pose[:, j, :]
            m = metrics.compute(pose, zd, self.torque[:, j, :], self.scenario.ts)
            out.append((m.em, m.rem, m.lem, metrics.diverged(pose, self.wheel[:, j, :], self.wheel_ref[:, j, :])))
        return out


def run_batch(d: Design, scs: list[Scenario], robot: RobotConfig, controller: str,
              arith: str = "float") -> list[tuple[float, float, float, bool]]:
    """M closed-loop runs of `controller` (nominal design `d`) on M plants `robot` at once."""
    sides = [ControllerSide(d, sc, controller, arith) for sc in scs]
    sim = BatchPlantSide(scs, robot)
    v_r = np.zeros(len(scs))
    v_l = np.zeros(len(scs))
    refs = [side.tracker.ref for side in sides]
    for k in range(scs[0].n_steps):
        ref_k = sim.wheel_ref[k]
        for j, (side, m) in enumerate(zip(sides, sim.measure())):
            out = side.step(k, m)
            v_r[j] = out.v_r
            v_l[j] = out.v_l
            ref_k[j, 0] = refs[j].w_r
            ref_k[j, 1] = refs[j].w_l
        sim.apply(v_r, v_l)
    return sim.results()


_DESIGNS: dict[Config, Design] = {}


def _chunk(args: tuple[Config, SweepSpec, str, list[int]]) -> tuple[str, list[int], list[tuple]]:
    cfg, spec, controller, idx = args
    c = cfg.robot_set(spec.param_set)
    if c not in _DESIGNS:
        _DESIGNS[c] = design(c)
    d = _DESIGNS[c]
    draws = [draw(spec, i) for i in idx]
    factors = np.array([f for f, _ in draws])
    scs = [scenarios.build(c, spec.trajectory, spec.test, seed=s) for _, s in draws]
    with np.errstate(all="ignore"):
        res = run_batch(d, scs, batch_robot(c.robot, factors), controller, spec.arith)
    return controller, idx, res


@dataclass
class SweepResult:
    spec: SweepSpec
    factors: np.ndarray  # (runs, len(SWEPT))
    noise_seeds: list[int]
    em: dict[str, np.ndarray]  # controller -> (runs,)
    rem: dict[str, np.ndarray]
    lem: dict[str, np.ndarray]
    diverged: dict[str, np.ndarray]
    wall_time: float
    jobs: int

    def quantiles(self, controller: str) -> np.ndarray:
        return np.quantile(self.em[controller], QUANTILES)


def chunks(spec: SweepSpec, jobs: int) -> list[list[int]]:
    size = max(1, min(MAX_CHUNK, math.ceil(spec.runs / max(1, 2 * jobs))))
    return [list(range(a, min(spec.runs, a + size))) for a in range(0, spec.runs, size)]


def run_sweep(cfg: Config, spec: SweepSpec, jobs: int | None = None,
              progress: Callable[[int, int, int, int], None] | None = None) -> SweepResult:
    """All runs of all controllers; `progress(done_chunks, n_chunks, done_runs, n_runs)`."""
    spec.check()
    cfg.robot_set(spec.param_set)
    jobs = max(1, jobs or os.cpu_count() or 1)
    work = [(cfg, spec, c, idx) for c in spec.controllers for idx in chunks(spec, jobs)]
    n_runs = spec.runs * len(spec.controllers)
    t0 = time.perf_counter()
    em = {c: np.full(spec.runs, np.nan) for c in spec.controllers}
    rem = {c: np.full(spec.runs, np.nan) for c in spec.controllers}
    lem = {c: np.full(spec.runs, np.nan) for c in spec.controllers}
    div = {c: np.zeros(spec.runs, dtype=bool) for c in spec.controllers}
    done = 0

    def take(i_chunk: int, result) -> None:
        nonlocal done
        c, idx, res = result
        for i, (e, r, l, dv) in zip(idx, res):
            em[c][i], rem[c][i], lem[c][i], div[c][i] = e, r, l, dv
        done += len(idx)
        if progress:
            progress(i_chunk, len(work), done, n_runs)

    if jobs == 1:
        for n, w in enumerate(work, 1):
            take(n, _chunk(w))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(_chunk, w) for w in work]
            for n, fut in enumerate(as_completed(futures), 1):
                take(n, fut.result())
    draws = [draw(spec, i) for i in range(spec.runs)]
    return SweepResult(spec=spec, factors=np.array([f for f, _ in draws]), noise_seeds=[s for _, s in draws],
                       em=em, rem=rem, lem=lem, diverged=div, wall_time=time.perf_counter() - t0, jobs=jobs)


def progress_bar(stream=sys.stderr) -> Callable[[int, int, int, int], None]:
    t0 = time.perf_counter()
    tty = stream.isatty()

    def show(chunk: int, n_chunks: int, done: int, total: int) -> None:
        el = time.perf_counter() - t0
        eta = el / done * (total - done) if done else float("nan")
        bar = "#" * (30 * done // total)
        msg = f"[{bar:30s}] {done:6d}/{total} runs  {el:6.1f} s  eta {eta:5.0f} s"
        if tty:
            print("\r" + msg, end="" if done < total else "\n", file=stream, flush=True)
        else:
            print(msg, file=stream, flush=True)

    return show


# ---- report -------------------------------------------------------------------------------------

def table(res: SweepResult) -> str:
    s = res.spec
    head = (f"Robustness sweep: {s.trajectory} / Test {s.test}, {s.runs} runs per controller, "
            f"J, B, Ra, La, km, kb each uniform in +-{s.spread * 100:g} % ({s.param_set} nominal), "
            f"new noise seed per run; seed {s.seed}; {s.arith} firmware")
    cols = ["min", "p5", "p25", "median", "p75", "p95", "max"]
    out = [head, "",
           f"{'controller':14s} | " + " ".join(f"{c:>8s}" for c in cols) + f" | {'mean':>8s} | "
           f"{'REM+LEM med':>11s} | {'diverged':>8s}"]
    out.append("-" * len(out[-1]))
    for c in s.controllers:
        q = res.quantiles(c)
        eff = np.median(res.rem[c] + res.lem[c])
        out.append(f"{c:14s} | " + " ".join(f"{v:8.4g}" for v in q) + f" | {np.mean(res.em[c]):8.4g} | "
                   f"{eff:11.4g} | {int(res.diverged[c].sum()):8d}")
    out.append("")
    out.append(f"EM distribution per controller (paired: every controller saw the same {s.runs} plants and noise); "
               f"wall time {res.wall_time:.1f} s on {res.jobs} worker(s)")
    return "\n".join(out)


def as_json(res: SweepResult) -> dict:
    s = res.spec
    return {
        "spec": {f.name: getattr(s, f.name) for f in fields(s)},
        "swept": list(SWEPT),
        "quantile_levels": list(QUANTILES),
        "summary": {c: {"EM_quantiles": res.quantiles(c).tolist(), "EM_mean": float(np.mean(res.em[c])),
                        "effort_median": float(np.median(res.rem[c] + res.lem[c])),
                        "diverged": int(res.diverged[c].sum())} for c in s.controllers},
        "runs": [{"run": i, "noise_seed": res.noise_seeds[i],
                  "factors": dict(zip(SWEPT, res.factors[i].tolist())),
                  "results": {c: {"EM": float(res.em[c][i]), "REM": float(res.rem[c][i]), "LEM": float(res.lem[c][i]),
                                  "diverged": bool(res.diverged[c][i])} for c in s.controllers}}
                 for i in range(s.runs)],
        "wall_time_s": res.wall_time, "jobs": res.jobs,
    }


def csv_rows(res: SweepResult) -> list[dict]:
    rows = []
    for c in res.spec.controllers:
        for i in range(res.spec.runs):
            d = {"controller": c, "run": i, "noise_seed": res.noise_seeds[i]}
            d.update({f"f_{n}": float(res.factors[i, j]) for j, n in enumerate(SWEPT)})
            d.update({"EM": float(res.em[c][i]), "REM": float(res.rem[c][i]), "LEM": float(res.lem[c][i]),
                      "diverged": bool(res.diverged[c][i])})
            rows.append(d)
    return rows


def box_plot(res: SweepResult, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = res.spec
    fig, ax = plt.subplots(figsize=(max(7.0, 1.6 * len(s.controllers) + 3), 5), constrained_layout=True)
    data = [res.em[c] for c in s.controllers]
    ax.boxplot(data, whis=(5, 95), showfliers=True, flierprops={"markersize": 2})
    ax.set_xticks(range(1, len(s.controllers) + 1), s.controllers, rotation=20)
    ax.set_yscale("log")
    paper_best = min(v[0] for v in PAPER[(s.test, s.trajectory)].values())
    ax.axhline(paper_best, color="tab:red", ls="--", lw=1, label=f"paper's best EM ({paper_best:g} m s)")
    ax.axhline(0.1 * paper_best, color="tab:green", ls=":", lw=1, label=f"target, a tenth of it ({0.1 * paper_best:.4g} m s)")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_ylabel("EM [m s, heading error in rad counted as m] (log scale)")
    ax.set_title(f"EM over {s.runs} runs: {s.trajectory} / Test {s.test}\nplant +-{s.spread * 100:g} % and noise "
                 f"seeds (seed {s.seed}); whiskers 5-95 %", fontsize=10)
    ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.savefig(path, dpi=150)
    plt.close(fig)
