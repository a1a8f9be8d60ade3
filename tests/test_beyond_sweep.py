"""Robustness sweep (hil/studies/sweep.py, `ddtrack sweep`): determinism, each run is run_case, the plan, Dask, end to end."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from ddtrack.codegen import config
from ddtrack.codegen.design import design
from ddtrack.codegen.errors import ParamError
from ddtrack.hil.cli.main import main
from ddtrack.hil.sim import loop, scenarios
from ddtrack.hil.studies import sweep

# A 3-s S-shape keeps these runs short; the sweep code does not care about the duration.
CFG = replace(config.load(), scenario=replace(config.load().scenario, s_duration=3.0))
SPEC = sweep.SweepSpec(runs=3, seed=7, controllers=("pid", "lqi+pose+ext"), trajectory="s", test=2)


@pytest.fixture(scope="module")
def result():
    return sweep.run_sweep(CFG, SPEC, jobs=1)


def test_draws_are_within_the_spread_and_depend_only_on_seed_and_index():
    f0, s0 = sweep.draw(SPEC, 0)
    assert np.all(np.abs(f0 - 1.0) <= SPEC.spread)
    f0b, s0b = sweep.draw(replace(SPEC, controllers=("lqr",), runs=50), 0)
    assert np.array_equal(f0, f0b) and s0 == s0b
    f1, s1 = sweep.draw(SPEC, 1)
    assert not np.array_equal(f0, f1) and s0 != s1
    assert not np.array_equal(f0, sweep.draw(replace(SPEC, seed=8), 0)[0])


def test_sweep_is_deterministic_for_a_seed(result, monkeypatch):
    again = sweep.run_sweep(CFG, SPEC, jobs=1)
    for c in SPEC.controllers:
        assert np.array_equal(result.em[c], again.em[c])
        assert np.array_equal(result.rem[c], again.rem[c])
    # Other chunking and two worker processes: the same numbers.
    monkeypatch.setattr(sweep, "MAX_CHUNK", 1)
    monkeypatch.setattr(sweep, "MIN_RUNS_PER_WORKER", 1)
    split = sweep.run_sweep(CFG, SPEC, jobs=2)
    assert split.backend == "process pool of 2"
    for c in SPEC.controllers:
        assert np.array_equal(result.em[c], split.em[c])
        assert np.array_equal(result.lem[c], split.lem[c])
    other = sweep.run_sweep(CFG, replace(SPEC, seed=8, controllers=("pid",)), jobs=1)
    assert not np.array_equal(result.em["pid"], other.em["pid"])


def test_each_run_equals_run_case_on_its_plant(result):
    """Run i of the sweep is run_case on run i's perturbed plant and noise, on the Python plant too."""
    c = CFG.robot_set("calibrated")
    d = design(c)
    for i in (0, 2):
        f, seed = sweep.draw(SPEC, i)
        robot = replace(c.robot, **{n: getattr(c.robot, n) * f[j] for j, n in enumerate(sweep.SWEPT)})
        sc = scenarios.build(c, SPEC.trajectory, SPEC.test, seed=seed)
        for ctl in SPEC.controllers:
            m = loop.run_case(d, sc, ctl, robot=robot, plant="python").metrics
            assert (m.em, m.rem, m.lem) == (result.em[ctl][i], result.rem[ctl][i], result.lem[ctl][i])


def test_parameter_spread_changes_the_result(result):
    nominal = sweep.run_sweep(CFG, replace(SPEC, spread=0.0, controllers=("pid",)), jobs=1)
    assert not np.array_equal(nominal.em["pid"], result.em["pid"])
    assert np.all(np.isfinite(result.em["pid"])) and not result.diverged["pid"].any()


def test_fixed_point_sweep_follows_the_float_one(result):
    """The same draws with the fixed-point firmware: the linear loops off-nominal agree as on it."""
    fixed = sweep.run_sweep(CFG, replace(SPEC, arith="fixed"), jobs=1)
    for c in SPEC.controllers:
        assert not np.array_equal(fixed.em[c], result.em[c])  # another firmware really ran
        assert np.allclose(fixed.em[c], result.em[c], rtol=1e-4, atol=0)


def test_spec_is_checked():
    for bad, field in ((replace(SPEC, runs=0), "--runs"), (replace(SPEC, spread=1.5), "--spread"),
                       (replace(SPEC, trajectory="zigzag"), "--trajectory"), (replace(SPEC, test=3), "--test"),
                       (replace(SPEC, controllers=("lqr", "lqr")), "--controllers"),
                       (replace(SPEC, controllers=("lqr+odo",)), "controller"), (replace(SPEC, arith="c"), "--arith")):
        with pytest.raises(ParamError, match=field):
            bad.check()


def test_sweep_command_end_to_end(tmp_path, capsys):
    out = tmp_path / "sw"
    params = tmp_path / "p.toml"
    params.write_text(config.defaults_text().replace("s_duration = 10.0", "s_duration = 2.0"))
    rc = main(["sweep", "--params", str(params), "--runs", "2", "--seed", "3", "--controllers", "pid,lqi+pose",
               "--trajectory", "s", "--test", "1", "--out", str(out), "--jobs", "1"])
    assert rc == 0
    text = capsys.readouterr()
    assert "pid+pose" not in text.out and "lqi+pose" in text.out and "median" in text.out
    assert "runs" in text.err  # the progress bar
    doc = json.loads((out / "sweep.json").read_text())
    assert len(doc["runs"]) == 2 and set(doc["summary"]) == {"pid", "lqi+pose"}
    assert doc["runs"][0]["results"]["pid"]["EM"] > 0
    assert (out / "sweep_em.png").stat().st_size > 1000
    assert len((out / "sweep.csv").read_text().strip().splitlines()) == 1 + 2 * 2
    assert "EM [m s]" in (out / "sweep.csv").read_text().splitlines()[0].split(",")


def test_sweep_command_bad_input_is_one_line(capsys):
    with pytest.raises(SystemExit) as exc:  # argparse's check of the option's bound
        main(["sweep", "--runs", "0", "--out", "/tmp/never"])
    assert exc.value.code == 2
    assert "ddtrack: error: argument --runs: must be an integer in [1, 100000], got '0'" in capsys.readouterr().err
    assert main(["sweep", "--controllers", "lqr,foo"]) == 2
    assert "ddtrack: error: --controllers = 'foo'" in capsys.readouterr().err  # the option as typed


def test_plan_follows_runs_and_workers():
    def plan(runs, jobs, ctls=("lqr",)):
        workers, work = sweep.plan(replace(SPEC, runs=runs, controllers=ctls), jobs)
        flat = [p for w in work for p in w]
        assert flat == [(c, i) for c in ctls for i in range(runs)]  # every run once, in order
        sizes = [len(w) for w in work]
        if workers > 1:  # guided: non-increasing, down to one run at the end (the workers finish together)
            assert sizes == sorted(sizes, reverse=True) and sizes[-1] == 1
        return workers, len(work), max(sizes)

    assert plan(3, 2)[0] == 1  # too few runs to repay a second process
    # 2 workers: each chunk a quarter of the runs not yet planned (3, 2, 2, 1, 1, 1 for 10 runs)
    assert plan(10, 2) == (2, 6, 3)
    assert plan(100, 2) == (2, 14, 25)
    assert plan(1000, 2) == (2, 32, sweep.MAX_CHUNK)
    assert plan(1000, 8)[:2] == (8, 75)
    assert plan(100, 1) == (1, 20, 5)  # in this process: 20 equal chunks, for the progress bar


def test_dask_local_cluster_equals_the_process_pool():
    pytest.importorskip("distributed")
    spec = replace(SPEC, runs=6)
    pool = sweep.run_sweep(CFG, spec, jobs=2)
    seen = []
    dk = sweep.run_sweep(CFG, spec, dask="local:2", progress=lambda *a: seen.append(a))
    assert dk.backend.startswith("dask local:2 (2 worker threads)")
    for c in spec.controllers:
        for name in ("em", "rem", "lem", "diverged"):
            assert np.array_equal(getattr(pool, name)[c], getattr(dk, name)[c]), (c, name)
    assert seen and seen[-1][2:] == (12, 12) and [s[0] for s in seen] == list(range(1, len(seen) + 1))


def test_dask_sweep_survives_a_killed_worker():
    """A worker killed mid-sweep: its chunks run again elsewhere, every run is counted once, the result is
    the process pool's."""
    distributed = pytest.importorskip("distributed")
    import os
    import signal

    spec = replace(SPEC, runs=8)
    pool = sweep.run_sweep(CFG, spec, jobs=1)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None)
    client = distributed.Client(cluster)
    killed = {}

    def progress(i, n, done, total):
        if killed:
            return
        busy = {w: keys for w, keys in client.processing().items() if keys}
        if busy:
            addr = next(iter(busy))
            pid = client.run(os.getpid, workers=[addr])[addr]
            os.kill(pid, signal.SIGKILL)
            killed.update(addr=addr, pid=pid, lost=len(busy[addr]))

    try:
        res = sweep.run_sweep(CFG, spec, dask=cluster.scheduler_address, progress=progress)
        pids_after = set(client.run(os.getpid).values())
    finally:
        client.close()
        cluster.close()
    assert killed and killed["lost"] >= 1 and killed["pid"] not in pids_after
    for c in spec.controllers:
        assert np.array_equal(pool.em[c], res.em[c]) and np.array_equal(pool.lem[c], res.lem[c])


def test_dask_option_is_checked(capsys):
    assert main(["sweep", "--dask", "local:0"]) == 2
    assert "ddtrack: error: --dask = 'local:0'" in capsys.readouterr().err
    assert main(["sweep", "--dask", "what"]) == 2
    assert "--dask" in capsys.readouterr().err
    assert main(["sweep", "--dask", "local:2", "--jobs", "2"]) == 2
    assert "--jobs" in capsys.readouterr().err
