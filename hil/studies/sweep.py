"""Monte Carlo robustness sweep (docs/beyond.md): the plant's J, B, Ra, La, km, kb each drawn
uniformly within +-spread of nominal, and a fresh noise seed, per run; the controllers keep the
nominal design.

Run i draws its factors and noise seed from SeedSequence([seed, i]) only, so a run's result does
not depend on which controllers are swept, on the chunking, on the number of workers or on where
they run (a process pool here, or a Dask cluster). Every controller sees the same M plants and noise
(paired comparison).

Cost: each run is `loop.run_case` on its own perturbed plant (the compiled plant where it can be
had), so a sweep costs its runs; the runs are cut into chunks whose size and count follow the number
of runs and of workers (`plan`), and a sweep too small to repay starting workers runs in this process.
"""
from __future__ import annotations

import math
import os
import resource
import sys
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Callable

import numpy as np
from ddtrack.codegen.config import TRAJECTORIES, Config, RobotConfig
from ddtrack.codegen.errors import ParamError
from ddtrack.firmware import ARITHMETICS
from ddtrack.hil.can.design import NodeDesign, node_design
from ddtrack.hil.sim import cplant, loop, metrics, scenarios
from ddtrack.hil.sim.loop import split_controller
from ddtrack.hil.studies.limits import MAX_RUNS, MAX_SEED
from ddtrack.hil.studies.paper import PAPER
from ddtrack.hil.studies.pool import pool_map

SWEPT = ("J", "B", "Ra", "La", "km", "kb")
QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
MAX_CHUNK = 50  # runs per task at most: a lost worker loses little, progress stays live
GUIDED = 2  # with workers, a chunk is 1/(GUIDED workers) of the runs not yet planned: large first, 1 run last
MIN_RUNS_PER_WORKER = 4  # a worker is started only for at least this many runs (a run: ~10-30 ms)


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
        if not 1 <= self.runs <= MAX_RUNS:
            raise ParamError("--runs", self.runs, f"must be in [1, {MAX_RUNS}]")
        if not 0 <= self.seed <= MAX_SEED:
            raise ParamError("--seed", self.seed, f"must be in [0, {MAX_SEED}]")
        if not 0.0 <= self.spread < 1.0:
            raise ParamError("--spread", self.spread, "must be in [0, 1)")
        if not scenarios.is_builtin(self.trajectory) and not Path(self.trajectory).is_file():
            raise ParamError("--trajectory", self.trajectory, f"must be one of {', '.join(TRAJECTORIES)} or a CSV "
                                                              "path file")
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


def perturbed(nominal: RobotConfig, factors: np.ndarray) -> RobotConfig:
    """The nominal robot with the swept fields scaled by `factors` (SWEPT order)."""
    return replace(nominal, **{name: getattr(nominal, name) * float(factors[j]) for j, name in enumerate(SWEPT)})


def run_one(d: NodeDesign, spec: SweepSpec, controller: str, i: int) -> tuple[float, float, float, metrics.Verdict]:
    """(EM, REM, LEM, verdict) of run i of `controller`: run_case on run i's plant and noise."""
    factors, seed = draw(spec, i)
    c = d.config
    sc = scenarios.build(c, spec.trajectory, spec.test, seed=seed)
    with np.errstate(all="ignore"):
        res = loop.run_case(d, sc, controller, spec.arith, robot=perturbed(c.robot, factors))
    m = res.metrics
    return m.em, m.rem, m.lem, res.verdict


Chunk = list[tuple[str, int]]  # (controller, run index) pairs


def _chunk(args: tuple[NodeDesign, SweepSpec, Chunk]) -> list[tuple[str, int, float, float, float, metrics.Verdict]]:
    d, spec, pairs = args
    return [(c, i, *run_one(d, spec, c, i)) for c, i in pairs]


_SHARED: tuple[NodeDesign, SweepSpec] | None = None  # a pool worker's design and spec, set once per worker


def _init_pool_worker(d: NodeDesign, spec: SweepSpec) -> None:
    """A worker, once: the design and spec every chunk shares (a task then carries only its pairs) and
    the compiled plant loaded (the parent loaded it before forking; a spawned worker loads it here)."""
    global _SHARED
    _SHARED = (d, spec)
    cplant.lib()


def _pool_chunk(pairs: Chunk):
    assert _SHARED is not None, "_init_pool_worker has not run in this process"
    return _chunk((*_SHARED, pairs))


@dataclass
class SweepResult:
    spec: SweepSpec
    factors: np.ndarray  # (runs, len(SWEPT))
    noise_seeds: list[int]
    em: dict[str, np.ndarray]  # controller -> (runs,)
    rem: dict[str, np.ndarray]
    lem: dict[str, np.ndarray]
    diverged: dict[str, np.ndarray]
    verdict: dict[str, list[metrics.Verdict | None]]
    wall_time: float
    jobs: int
    cpu_time: float = float("nan")  # this process and its worker processes (nan where not measurable: Dask)
    backend: str = "in-process"

    def quantiles(self, controller: str) -> np.ndarray:
        return np.quantile(self.em[controller], QUANTILES)


def plan(spec: SweepSpec, jobs: int) -> tuple[int, list[Chunk]]:
    """(workers, chunks): no more workers than the runs repay. In this process, about 20 equal chunks
    (they only pace the progress bar). With workers, guided chunks: each 1/(GUIDED workers) of the runs
    still unplanned (at most MAX_CHUNK), so they shrink to single runs at the end and the workers finish
    within about one run of each other, however unevenly a shared machine slows them."""
    pairs = [(c, i) for c in spec.controllers for i in range(spec.runs)]
    n = len(pairs)
    workers = max(1, min(jobs, n // MIN_RUNS_PER_WORKER))
    if workers == 1:
        size = max(1, min(MAX_CHUNK, math.ceil(n / 20)))
        return workers, [pairs[a:a + size] for a in range(0, n, size)]
    chunks, a = [], 0
    while a < n:
        size = max(1, min(MAX_CHUNK, math.ceil((n - a) / (GUIDED * workers))))
        chunks.append(pairs[a:a + size])
        a += size
    return workers, chunks


def _cpu_seconds() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run_sweep(cfg: Config, spec: SweepSpec, jobs: int | None = None,
              progress: Callable[[int, int, int, int], None] | None = None, dask: str | None = None) -> SweepResult:
    """All runs of all controllers; `progress(done_chunks, n_chunks, done_runs, n_runs)`.

    `dask`: None (a process pool of `jobs` workers here), 'local' / 'local:N' (a Dask LocalCluster of N
    worker processes on loopback) or a scheduler address ('tcp://host:8786'): see `dask_sweep`."""
    spec.check()
    c = cfg.robot_set(spec.param_set)
    d = node_design(c)  # python-control only when the frozen design is not cached
    n_runs = spec.runs * len(spec.controllers)
    t0, cpu0 = time.perf_counter(), _cpu_seconds()
    em = {k: np.full(spec.runs, np.nan) for k in spec.controllers}
    rem = {k: np.full(spec.runs, np.nan) for k in spec.controllers}
    lem = {k: np.full(spec.runs, np.nan) for k in spec.controllers}
    div = {k: np.zeros(spec.runs, dtype=bool) for k in spec.controllers}
    ver: dict[str, list[metrics.Verdict | None]] = {k: [None] * spec.runs for k in spec.controllers}
    seen: set[tuple[str, int]] = set()

    def take(i_chunk: int, n_chunks: int, rows) -> None:
        for k, i, e, r, l_, v in rows:
            if (k, i) in seen:  # a retried chunk whose first result also arrived: count it once
                continue
            seen.add((k, i))
            em[k][i], rem[k][i], lem[k][i], ver[k][i] = e, r, l_, v
            div[k][i] = v.verdict == metrics.DIVERGED
        if progress:
            progress(i_chunk, n_chunks, len(seen), n_runs)

    if dask is not None:
        from ddtrack.hil.studies import dask_sweep

        workers, backend = dask_sweep.run(dask, _chunk, lambda threads: [(d, spec, w) for w in plan(spec, threads)[1]],
                                          take)
    else:
        workers, work = plan(spec, max(1, jobs or os.cpu_count() or 1))
        backend = "in-process" if workers == 1 else f"process pool of {workers}"
        if workers == 1:
            for n, w in enumerate(work, 1):
                take(n, len(work), _chunk((d, spec, w)))
        else:
            cplant.lib()  # built and loaded once, here: forked workers inherit it
            # workers ignore SIGINT; an interrupted sweep stops the pool at once (studies/pool.py)
            for n, (_, result) in enumerate(pool_map(_pool_chunk, work, workers, ordered=False,
                                                     initializer=_init_pool_worker, initargs=(d, spec)), 1):
                take(n, len(work), result)
    if len(seen) != n_runs:
        raise RuntimeError(f"sweep: {n_runs - len(seen)} of {n_runs} runs have no result")
    draws = [draw(spec, i) for i in range(spec.runs)]
    cpu = _cpu_seconds() - cpu0 if dask is None else float("nan")
    return SweepResult(spec=spec, factors=np.array([f for f, _ in draws]), noise_seeds=[s for _, s in draws],
                       em=em, rem=rem, lem=lem, diverged=div, verdict=ver, wall_time=time.perf_counter() - t0, jobs=workers,
                       cpu_time=cpu, backend=backend)


def progress_bar(stream=None) -> Callable[[int, int, int, int], None]:
    stream = stream or sys.stderr  # looked up now: a test's capture replaces sys.stderr after import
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
           f"{'REM+LEM med':>11s} | " + " ".join(f"{v:>{max(4, len(v))}s}" for v in metrics.VERDICTS)]
    out.append("-" * len(out[-1]))
    for c in s.controllers:
        q = res.quantiles(c)
        eff = np.median(res.rem[c] + res.lem[c])
        out.append(f"{c:14s} | " + " ".join(f"{v:8.4g}" for v in q) + f" | {np.mean(res.em[c]):8.4g} | "
                   f"{eff:11.4g} | " + " ".join(f"{n:{max(4, len(v))}d}" for v, n in verdict_counts(res, c).items()))
    out.append("")
    out.append(f"EM distribution per controller (paired: every controller saw the same {s.runs} plants and noise); "
               f"wall time {res.wall_time:.1f} s, {res.backend}")
    out.append(f"verdict counts per controller: OK; SATURATED: a wheel at the voltage limit on more than "
               f"{100 * metrics.SATURATED_SHARE:g} % of the samples; CANNOT FOLLOW: wheel-speed reference beyond the "
               "run's motor at the supply limit; DIVERGED: the wheel loop does not follow its reference")
    return "\n".join(out)


def verdict_counts(res: SweepResult, controller: str) -> dict[str, int]:
    """How many runs of `controller` got each verdict (in metrics.VERDICTS order)."""
    got = [v.verdict for v in res.verdict[controller] if v is not None]
    return {v: got.count(v) for v in metrics.VERDICTS}


def as_json(res: SweepResult) -> dict:
    s = res.spec
    return {
        "spec": {f.name: getattr(s, f.name) for f in fields(s)},
        "swept": list(SWEPT),
        "quantile_levels": list(QUANTILES),
        "summary": {c: {"EM_quantiles": res.quantiles(c).tolist(), "EM_mean": float(np.mean(res.em[c])),
                        "effort_median": float(np.median(res.rem[c] + res.lem[c])),
                        "diverged": int(res.diverged[c].sum()), "verdicts": verdict_counts(res, c)}
                    for c in s.controllers},
        "saturated_share": metrics.SATURATED_SHARE,
        "runs": [{"run": i, "noise_seed": res.noise_seeds[i],
                  "factors": dict(zip(SWEPT, res.factors[i].tolist())),
                  "results": {c: {"EM": float(res.em[c][i]), "REM": float(res.rem[c][i]), "LEM": float(res.lem[c][i]),
                                  "diverged": bool(res.diverged[c][i]), **_verdict_dict(res, c, i)}
                              for c in s.controllers}}
                 for i in range(s.runs)],
        "wall_time_s": res.wall_time, "cpu_time_s": None if res.cpu_time != res.cpu_time else res.cpu_time,
        "jobs": res.jobs, "backend": res.backend,
    }


def _verdict_dict(res: SweepResult, c: str, i: int) -> dict:
    v = res.verdict[c][i]
    return {} if v is None else v.as_dict()


def csv_rows(res: SweepResult) -> list[dict]:
    rows = []
    for c in res.spec.controllers:
        for i in range(res.spec.runs):
            d = {"controller": c, "run": i, "noise_seed": res.noise_seeds[i]}
            d.update({f"f_{n}": float(res.factors[i, j]) for j, n in enumerate(SWEPT)})
            d.update({"EM": float(res.em[c][i]), "REM": float(res.rem[c][i]), "LEM": float(res.lem[c][i]),
                      "diverged": bool(res.diverged[c][i]), **_verdict_dict(res, c, i)})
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
    if (s.test, s.trajectory) in PAPER:  # a user path has no paper row
        paper_best = min(v[0] for v in PAPER[(s.test, s.trajectory)].values())
        ax.axhline(paper_best, color="tab:red", ls="--", lw=1, label=f"paper's best EM ({paper_best:g} m s)")
        ax.axhline(0.1 * paper_best, color="tab:green", ls=":", lw=1,
                   label=f"target, a tenth of it ({0.1 * paper_best:.4g} m s)")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_ylabel("EM [m s, heading error in rad counted as m] (log scale)")
    ax.set_title(f"EM over {s.runs} runs: {s.trajectory} / Test {s.test}\nplant +-{s.spread * 100:g} % and noise "
                 f"seeds (seed {s.seed}); whiskers 5-95 %", fontsize=10)
    ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.savefig(path, dpi=150)
    plt.close(fig)
