"""Closed loop: the fixed-point firmware's EM against the float firmware's, all 18 cases.

The criterion is the issue's: |EM_fixed / EM_float - 1| <= 2 % on every case. It holds
because the FLC universes are tuned for a robust loop (`ddtrack tune-flc` rejects
universes where the fixed and float EMs differ by more than 0.5 %: a loop that chaotic
could not be carried to an MCU). `test_chaotic_universe_is_detected` keeps the reason
visible: at a narrower universe of its grid, the same comparison fails.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from ddtrack.codegen.config import CONTROLLERS, TESTS, TRAJECTORIES
from ddtrack.codegen.design import design
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import run_case

TOL = 0.02


def _em(design_, sc, ctl, arith):
    with np.errstate(all="ignore"):
        return run_case(design_, sc, ctl, arith).metrics.em


@pytest.mark.parametrize("trajectory", TRAJECTORIES)
@pytest.mark.parametrize("test", TESTS)
def test_fixed_em_within_2_percent_of_float(cal_design, trajectory, test):
    sc = scenarios.build(cal_design.config, trajectory, test)
    failures = []
    for ctl in CONTROLLERS:
        em_f = _em(cal_design, sc, ctl, "float")
        em_q = _em(cal_design, sc, ctl, "fixed")
        rel = em_q / em_f - 1.0
        if not abs(rel) <= TOL:
            failures.append(f"{ctl}: EM float {em_f:.6g} fixed {em_q:.6g} ({rel:+.2%})")
    assert not failures, "; ".join(failures)


def test_chaotic_universe_is_detected(cal_design):
    """At e_max = de_max = 0.25 (in tune-flc's grid; the noise drives the FLC from shoulder to shoulder)
    8 / Test 2 differs by far more than 2 % (measured -8.8 %)."""
    cfg = cal_design.config
    cfg = replace(cfg, flc=replace(cfg.flc, e_max=0.25, de_max=0.25))
    d = design(cfg)
    sc = scenarios.build(cfg, "eight", 2)
    assert abs(_em(d, sc, "flc", "fixed") / _em(d, sc, "flc", "float") - 1.0) > TOL


@pytest.mark.parametrize("ctl", ["lqr", "pid"])
def test_linear_controllers_agree_far_closer_than_2_percent(cal_design, ctl):
    """LQR and PID loops are not chaotic: the fixed EM is within 1e-4 of the float EM."""
    sc = scenarios.build(cal_design.config, "circle", 2)
    em_f, em_q = _em(cal_design, sc, ctl, "float"), _em(cal_design, sc, ctl, "fixed")
    assert abs(em_q / em_f - 1.0) < 1e-4


def test_fixed_loop_on_the_printed_set_runs(printed_design):
    """The printed set's designs scale too (its PID loop is unstable in float and in fixed alike)."""
    sc = scenarios.build(printed_design.config, "s", 1)
    em_f, em_q = _em(printed_design, sc, "lqr", "float"), _em(printed_design, sc, "lqr", "fixed")
    assert abs(em_q / em_f - 1.0) < 1e-4
    assert printed_design.scaling.rho_q < 1.0
