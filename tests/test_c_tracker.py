"""The C top level (c_export/src/ddt_tracker.c: reference generator, optional outer loop and the
controller chosen at init, one call a period) equals the Python fixed-point `Tracker` bit for bit
in the closed loop, for every controller and outer-loop option; an unknown controller kind gives
the defined safe output (zero volts, FAULT)."""
from __future__ import annotations

import ctypes

import numpy as np
import pytest
from ddtrack.codegen.cbuild.bindings import (
    TRACKER_INVALID,
    CFirmwareError,
    CTopTracker,
    MeasQ,
    PoseQ_,
    TrackerS,
)
from ddtrack.firmware.signals import STATUS_FAULT
from ddtrack.hil.can.run import truncate
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import firmware_for, run_case, split_controller

CASES = [("lqr", "exact", "circle", 2), ("pid", "exact", "s", 1), ("flc", "exact", "eight", 2),
         ("flc", "lut", "circle", 1), ("lqi", "exact", "s", 2), ("lqr+pose", "exact", "eight", 1),
         ("pid+pose+ext", "exact", "circle", 2), ("flc+pose+ext", "lut", "s", 2), ("lqi+pose+ext", "exact", "eight", 2),
         ("lqi+pose+odo", "exact", "s", 1), ("lqg", "exact", "eight", 1), ("lqgi+pose+ext", "exact", "circle", 1)]


@pytest.mark.parametrize("controller, path, trajectory, test", CASES)
def test_c_top_level_equals_python_fixed_tracker(cal_design, c_lib, controller, path, trajectory, test):
    sc = scenarios.build(cal_design.config, trajectory, test)
    sc = truncate(sc, 600)
    kind, outer, estimator = split_controller(controller)
    py = run_case(cal_design, sc, controller, "fixed", flc_path=path)
    top = CTopTracker(c_lib, firmware_for(cal_design.firmware, estimator), kind, path, outer=outer)
    c = run_case(cal_design, sc, controller, "fixed", tracker=top)
    assert np.array_equal(py.record.wheel_ref, c.record.wheel_ref)
    assert np.array_equal(py.record.volt, c.record.volt)
    assert (c.metrics.em, c.metrics.rem, c.metrics.lem) == (py.metrics.em, py.metrics.rem, py.metrics.lem)
    assert (top.estimator is not None and top.estimator.external) == controller.endswith("+ext")


def test_reset_replays_and_the_c_state_is_what_runs(cal_design, c_lib):
    sc = scenarios.build(cal_design.config, "s", 1)
    sc = truncate(sc, 300)
    top = CTopTracker(c_lib, cal_design.firmware, "lqi", outer=True)
    first = run_case(cal_design, sc, "lqi+pose", "fixed", tracker=top)
    top.reset()  # (run_case sets the start pose, it does not reset a tracker handed to it)
    again = run_case(cal_design, sc, "lqi+pose", "fixed", tracker=top)
    assert np.array_equal(first.record.volt, again.record.volt)
    k = [0]

    def poke(meas):
        k[0] += 1
        if k[0] == 100:
            top.s.est.pose.x += 1 << (cal_design.firmware.fixed.outer.pos_frac - 10)  # ~1 mm in the C estimate

    top.reset()
    poked = run_case(cal_design, sc, "lqi+pose", "fixed", tracker=top, meas_link=poke)
    assert not np.array_equal(first.record.volt, poked.record.volt)


def test_unknown_kind_is_a_defined_safe_output(c_lib):
    s = TrackerS()
    c_lib.tracker_init(ctypes.byref(s), 9, 0, 0)
    assert s.kind == TRACKER_INVALID
    m, z = MeasQ(1000, -1000, 5, 5), PoseQ_(0, 0, 0)
    for _ in range(3):
        o = c_lib.tracker_step(ctypes.byref(s), ctypes.byref(m), None, ctypes.byref(z), ctypes.byref(z)).contents
        assert (o.v_r, o.v_l, o.status) == (0, 0, STATUS_FAULT)


def test_binding_refuses_what_the_c_tracker_does_not_have(cal_design, c_lib):
    with pytest.raises(CFirmwareError, match="the C tracker has"):
        CTopTracker(c_lib, cal_design.firmware, "mpc")
    with pytest.raises(CFirmwareError, match="the C tracker has"):
        CTopTracker(c_lib, cal_design.firmware, "lqr", "lut")
