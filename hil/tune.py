"""Grid search of the FLC universes (the paper's Fig. 6 ranges are not in its text).

`ddtrack tune-flc` prints the grid's table and the best point; the defaults in
`codegen/defaults.toml` came from this command (docs/reproduction.md says which run).
"""
from __future__ import annotations

import itertools
import sys

from codegen import config as config_mod
from codegen.config import TESTS, TRAJECTORIES

from .reproduce import Task, progress_printer, run_tasks

GRID = {
    "e_max": (0.25, 0.5, 1.0, 2.0),
    "de_max": (0.25, 0.5, 1.0, 2.0),
    "out_max": (0.02, 0.05, 0.1),
}


def tune(cfg, mode: str = "incremental", jobs: int | None = None, progress=None) -> list[tuple[float, dict]]:
    """Score = sum over the six rows of EM (calibrated set): lower is better."""
    points = [dict(zip(GRID, vals)) for vals in itertools.product(*GRID.values())]
    tasks = []
    for pt in points:
        ov = (("flc", "mode", mode),) + tuple(("flc", k, v) for k, v in pt.items())
        tasks += [Task("calibrated", tr, te, "flc", study=repr(pt), overrides=ov) for tr in TRAJECTORIES for te in TESTS]
    rows = run_tasks(cfg, tasks, jobs, progress)
    scores: dict[str, float] = {}
    for r in rows:
        scores[r.task.study] = scores.get(r.task.study, 0.0) + r.em
    return sorted(((s, eval(k)) for k, s in scores.items()), key=lambda x: x[0])  # noqa: S307 (own repr)


def register(sub) -> None:
    p = sub.add_parser("tune-flc", help="grid search of the FLC universes on the calibrated set")
    p.add_argument("--params", metavar="FILE")
    p.add_argument("--mode", default="incremental", choices=("incremental", "absolute"))
    p.add_argument("--jobs", type=int, default=None)
    p.set_defaults(func=cmd_tune)


def cmd_tune(args) -> int:
    cfg = config_mod.load(args.params)
    ranked = tune(cfg, args.mode, args.jobs, progress_printer())
    print(f"FLC ({args.mode}) universes ranked by the sum of EM over the six rows (calibrated set):")
    for score, pt in ranked[:10]:
        print(f"  sum EM {score:9.4f}  " + "  ".join(f"{k} = {v:g}" for k, v in pt.items()))
    print(f"best: " + ", ".join(f"{k} = {v:g}" for k, v in ranked[0][1].items()), file=sys.stderr)
    return 0
