"""Closed loop: the C firmware drives the Python plant and reproduces the Python fixed-point run exactly.

`CTracker` has the API of `firmware_py.tracker.Tracker` (its reference generator and
controller step in C); `ddtrack.hil.sim.loop.run_case(..., tracker=...)` runs it against the same plant,
noise and metrics code. EM, REM and LEM must be equal as floats, not close: the voltages
applied at every step are the same numbers.
"""
from __future__ import annotations

import numpy as np
import pytest
from ddtrack.codegen.cbuild.bindings import CTracker
from ddtrack.codegen.config import TESTS, TRAJECTORIES
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import run_case

VARIANTS = (("lqr", "exact"), ("pid", "exact"), ("flc", "exact"), ("flc", "lut"))


@pytest.mark.parametrize("trajectory", TRAJECTORIES)
@pytest.mark.parametrize("test", TESTS)
def test_c_firmware_reproduces_python_fixed_metrics(cal_design, c_lib, trajectory, test):
    sc = scenarios.build(cal_design.config, trajectory, test)
    for ctl, path in VARIANTS:
        py = run_case(cal_design, sc, ctl, "fixed", flc_path=path)
        c = run_case(cal_design, sc, ctl, "fixed", tracker=CTracker(c_lib, cal_design.firmware, ctl, path))
        label = f"{trajectory}/{test} {ctl} {path}"
        assert np.array_equal(py.record.volt, c.record.volt), label
        assert np.array_equal(py.record.wheel_ref, c.record.wheel_ref), label
        assert (c.metrics.em, c.metrics.rem, c.metrics.lem) == (py.metrics.em, py.metrics.rem, py.metrics.lem), label


def test_c_tracker_is_not_trivially_the_python_one(cal_design, c_lib):
    """The C run really runs C: a tracker whose C state is perturbed once diverges from Python."""
    sc = scenarios.build(cal_design.config, "s", 1)
    py = run_case(cal_design, sc, "pid", "fixed")
    tr = CTracker(c_lib, cal_design.firmware, "pid")
    k = [0]

    def poke(meas):  # called before every controller step
        k[0] += 1
        if k[0] == 200:
            tr.ctl.s.right.integ += 1 << 20  # 0.125 V in the C integrator

    c = run_case(cal_design, sc, "pid", "fixed", meas_link=poke, tracker=tr)
    assert not np.array_equal(py.record.volt, c.record.volt)
    assert c.metrics.em != py.metrics.em
