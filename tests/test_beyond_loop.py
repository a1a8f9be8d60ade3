"""The outer loop in the closed loop, the controller names, and `reproduce --beyond` end to end."""
from __future__ import annotations

import json
import re
import math
from dataclasses import replace

import numpy as np
import pytest
from ddtrack.codegen import config
from ddtrack.codegen.design import design
from ddtrack.codegen.errors import ParamError
from ddtrack.firmware.params import ESTIMATOR_EXTERNAL, ESTIMATOR_ODOMETRY
from ddtrack.hil.cli.main import main
from ddtrack.hil.sim import loop, scenarios
from ddtrack.hil.studies import beyond, report
from ddtrack.hil.studies.reproduce import Row, Task

CFG = config.load().robot_set("calibrated")
QUIET = replace(CFG, scenario=replace(CFG.scenario, noise_power=0.0, s_duration=4.0))


@pytest.fixture(scope="module")
def d_quiet():
    return design(QUIET)


def test_controller_names():
    assert loop.split_controller("lqr") == ("lqr", False, None)
    assert loop.split_controller("lqi+pose") == ("lqi", True, None)
    assert loop.split_controller("pid+pose+ext") == ("pid", True, ESTIMATOR_EXTERNAL)
    assert loop.split_controller("flc+pose+odo") == ("flc", True, ESTIMATOR_ODOMETRY)
    assert loop.split_controller("lqgi+pose+ext") == ("lqgi", True, ESTIMATOR_EXTERNAL)
    for bad in ("lqx", "lqr+ext", "lqr+pose+gps", "pose", "lqr+pose+ext+ext", ""):
        with pytest.raises(ParamError, match="controller"):
            loop.split_controller(bad)
    assert all(loop.split_controller(c)[0] for c in beyond.BEYOND_CONTROLLERS)


def test_external_fix_reaches_the_firmware_with_its_own_noise():
    sc = scenarios.build(CFG, "circle", 1)
    b = CFG.beyond
    assert sc.pose_noise.shape == (sc.n_steps, 3)
    np.testing.assert_allclose(sc.pose_noise.std(axis=0), [b.ext_sigma_xy, b.ext_sigma_xy, b.ext_sigma_theta],
                               rtol=0.1)
    # Its own stream: the wheel and current noise do not change with the fix's noise level.
    other = replace(CFG, beyond=replace(b, ext_sigma_xy=0.05))
    sc2 = scenarios.build(other, "circle", 1)
    assert np.array_equal(sc.noise, sc2.noise)
    np.testing.assert_allclose(sc2.pose_noise[:, 0], sc.pose_noise[:, 0] * 50.0)
    d = design(CFG)
    sim = loop.PlantSide(d, sc)
    sim.plant.theta = 3.1  # near +pi: the fix reports a wrapped heading
    m = sim.measure()
    assert m.has_pose
    assert m.x == pytest.approx(sim.plant.x + sc.pose_noise[0, 0])
    assert -math.pi < m.theta <= math.pi
    assert math.isclose(math.remainder(m.theta - (3.1 + sc.pose_noise[0, 2]), 2 * math.pi), 0.0, abs_tol=1e-12)


def test_odometry_follows_the_plant_without_noise(d_quiet):
    sc = scenarios.build(QUIET, "s", 2)
    est = np.zeros((sc.n_steps, 3))

    def log(k, side):
        p = side.tracker.estimator.pose
        est[k] = (p.x, p.y, p.theta)

    res = loop.run_case(d_quiet, sc, "lqi+pose", observer=log)
    err = est - res.record.pose
    assert np.abs(err[:, :2]).max() < 1e-4
    assert np.abs(err[:, 2]).max() < 1e-4


def test_pose_feedback_removes_a_start_offset_that_the_paper_scheme_keeps(d_quiet):
    sc = scenarios.build(QUIET, "s", 1)
    x0, y0, th0 = sc.start
    sc = replace(sc, start=(x0 - 0.05, y0 + 0.08, th0 - 0.1))

    def final_error(controller):
        rec = loop.run_case(d_quiet, sc, controller).record
        e = sc.zd[sc.n_steps - 1] - rec.pose[-1]
        return math.hypot(e[0], e[1]) + abs(e[2])

    assert final_error("lqi") > 0.05
    assert final_error("lqi+pose") < 0.01


def test_external_fix_beats_the_paper_scheme_under_noise():
    # Seeded noise: deterministic. The S-shape's odometry drifts by ~0.25 m in 10 s; the fix removes it.
    d = design(CFG)
    sc = scenarios.build(CFG, "s", 1)
    em = {c: loop.run_case(d, sc, c).metrics.em for c in ("lqi", "lqi+pose+ext")}
    assert em["lqi+pose+ext"] < 0.5 * em["lqi"]


def test_targets_from_the_paper():
    em_t, eff_t, best = beyond.targets("circle", 1)
    assert (em_t, eff_t, best) == (pytest.approx(0.05134), pytest.approx(1.33 + 0.92), "pid")
    em_t, eff_t, best = beyond.targets("eight", 2)
    assert (em_t, eff_t, best) == (pytest.approx(8.088), pytest.approx(0.35 + 0.92), "lqr")


def _row(ctl, em, traj="circle", test=1):
    return Row(task=Task("calibrated", traj, test, ctl), em=em, rem=0.1, lem=0.1, chatter=0.0, final_error=0.0,
               duration=30.0, diverged=False)


def test_paper_table_never_shows_beyond_rows():
    rows = [_row("lqr", 3.0), _row("lqi+pose", 0.01)]
    text = report.main_table(rows, "calibrated", "t")
    assert "LQR" in text and "LQI" not in text
    assert [beyond.is_beyond(r.task) for r in rows] == [False, True]
    assert beyond.meets(_row("lqi+pose", 0.05)) == (True, True)
    assert beyond.meets(_row("lqi+pose", 0.06)) == (False, True)


def test_simulate_accepts_beyond_controllers(tmp_path, capsys):
    f = tmp_path / "p.toml"
    f.write_text(config.defaults_text().replace("s_duration = 10.0", "s_duration = 2.0"))
    assert main(["simulate", "--params", str(f), "--controller", "lqi+pose+ext", "--trajectory", "s",
                 "--test", "2"]) == 0
    assert "EM" in capsys.readouterr().out
    assert main(["simulate", "--params", str(f), "--controller", "lqi+pose", "--trajectory", "s", "--test", "2",
                 "--arith", "fixed"]) == 0  # the fixed outer loop around the fixed LQI
    assert "lqi+pose (fixed): OK  EM" in capsys.readouterr().out  # the verdict beside EM


@pytest.mark.parametrize("arith", ["float", "fixed"])
def test_reproduce_beyond_end_to_end(tmp_path, capsys, arith):
    f = tmp_path / "p.toml"
    text = config.defaults_text()
    for old, new in (("circle_period = 30.0", "circle_period = 1.5"), ("s_duration = 10.0", "s_duration = 1.5"),
                     ("figure8_period = 30.0", "figure8_period = 1.5")):
        assert old in text
        text = text.replace(old, new)
    f.write_text(text)
    out = tmp_path / "rep"
    assert main(["reproduce", "--params", str(f), "--beyond", "--no-figures", "--no-studies", "--out", str(out),
                 "--jobs", "2", "--arith", arith]) == 0
    body = capsys.readouterr().out
    assert "Beyond the paper" in body and "Which rows make the target" in body and "LQI (augmented" in body
    for c in beyond.BEYOND_CONTROLLERS:  # every controller, the LQG ones included, has its line in the targets table
        assert re.search(rf"(?m)^  {re.escape(c)} +\| ", body), c
    missed = [line for line in body.splitlines() if "[MISSED]" in line]
    assert all("is made in the first" in line for line in missed), missed  # the start share, --no-figures or not
    paper = json.loads((out / "results.json").read_text())
    assert {r["controller"] for r in paper["results"]} == {"lqr", "pid", "flc"}
    doc = json.loads((out / "beyond.json").read_text())
    assert {r["controller"] for r in doc["results"]} == set(beyond.BEYOND_CONTROLLERS)
    assert {r["arith"] for r in doc["results"]} == {arith}
    assert len(doc["results"]) == 6 * len(beyond.BEYOND_CONTROLLERS)
    assert all("meets_EM" in r and r["target_EM"] > 0 for r in doc["results"])
    assert set(doc["rows_meeting_target"]) == {f"{tr} T{te}" for tr in ("circle", "s", "eight") for te in (1, 2)}
