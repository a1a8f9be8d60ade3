"""Grid search of the FLC universes (the paper's Fig. 6 ranges are not in its text).

`ddtrack tune-flc` ranks the grid by the sum of EM over the six rows, then walks down
the ranking to the first point whose loop is *robust*: the fixed-point firmware's EM is
within `ROBUST_TOL` of the float firmware's on every row. A universe so narrow that the
noise drives the FLC from shoulder to shoulder makes the loop chaotic (a 1e-6 rad/s
perturbation changes the EM by per cent); such a tuning cannot be carried to an MCU.
The defaults in `codegen/defaults.toml` came from this command.
"""
from __future__ import annotations

import itertools

from ddtrack.codegen.config import TESTS, TRAJECTORIES
from ddtrack.hil.studies.reproduce import Task, run_tasks

GRID = {
    "e_max": (0.25, 0.5, 1.0, 2.0),
    "de_max": (0.25, 0.5, 1.0, 2.0),
}
# The output universe is V per step (incremental) or V (absolute).
OUT_GRID = {"incremental": (0.02, 0.05, 0.1), "absolute": (0.5, 1.0, 2.0, 4.0)}
ROBUST_TOL = 0.005


def tune(cfg, mode: str = "incremental", jobs: int | None = None, progress=None) -> list[tuple[float, dict]]:
    """Score = sum over the six rows of EM (calibrated set): lower is better."""
    grid = {**GRID, "out_max": OUT_GRID[mode]}
    points = [dict(zip(grid, vals)) for vals in itertools.product(*grid.values())]
    tasks = []
    for pt in points:
        ov = (("flc", "mode", mode),) + tuple(("flc", k, v) for k, v in pt.items())
        tasks += [Task("calibrated", tr, te, "flc", study=repr(pt), overrides=ov) for tr in TRAJECTORIES for te in TESTS]
    rows = run_tasks(cfg, tasks, jobs, progress)
    by_label = {repr(pt): pt for pt in points}
    scores: dict[str, float] = {}
    for r in rows:
        scores[r.task.study] = scores.get(r.task.study, 0.0) + r.em
    return sorted(((s, by_label[k]) for k, s in scores.items()), key=lambda x: x[0])


def fixed_deviation(cfg, mode: str, pt: dict, jobs: int | None = None) -> float:
    """Largest |EM_fixed / EM_float - 1| over the six rows for universe point `pt`."""
    ov = (("flc", "mode", mode),) + tuple(("flc", k, v) for k, v in pt.items())
    tasks = [Task("calibrated", tr, te, "flc", arith, overrides=ov) for tr in TRAJECTORIES for te in TESTS
             for arith in ("float", "fixed")]
    rows = run_tasks(cfg, tasks, jobs)
    em = {(r.task.trajectory, r.task.test, r.task.arith): r.em for r in rows}
    return max(abs(em[(tr, te, "fixed")] / em[(tr, te, "float")] - 1.0) for tr in TRAJECTORIES for te in TESTS)
