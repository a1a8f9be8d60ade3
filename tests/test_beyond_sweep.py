"""Robustness sweep (hil/studies/sweep.py, `ddtrack sweep`): determinism, the batch plant, end to end."""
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
    split = sweep.run_sweep(CFG, SPEC, jobs=2)
    for c in SPEC.controllers:
        assert np.array_equal(result.em[c], split.em[c])
        assert np.array_equal(result.lem[c], split.lem[c])
    other = sweep.run_sweep(CFG, replace(SPEC, seed=8, controllers=("pid",)), jobs=1)
    assert not np.array_equal(result.em["pid"], other.em["pid"])


def test_batch_plant_equals_the_scalar_run(result):
    """The batch is the one plant model: each run matches run_case on its own perturbed plant."""
    c = CFG.robot_set("calibrated")
    d = design(c)
    for i in (0, 2):
        f, seed = sweep.draw(SPEC, i)
        robot = replace(c.robot, **{n: getattr(c.robot, n) * f[j] for j, n in enumerate(sweep.SWEPT)})
        sc = scenarios.build(c, SPEC.trajectory, SPEC.test, seed=seed)
        for ctl in SPEC.controllers:
            m = loop.run_case(d, sc, ctl, robot=robot).metrics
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
    assert main(["sweep", "--runs", "0", "--out", "/tmp/never"]) == 2
    assert "ddtrack: error: --runs = 0: must be >= 1" in capsys.readouterr().err
    assert main(["sweep", "--controllers", "lqr,foo"]) == 2
    assert "ddtrack: error: --controllers = 'foo'" in capsys.readouterr().err  # the option as typed
