"""The project's firmware steps allocate nothing that outlives them (same method as test_fixed_alloc)."""
from __future__ import annotations

import random
from dataclasses import replace

import pytest
from ddtrack.codegen import config, design
from ddtrack.firmware import Measurement, make_controller
from ddtrack.firmware.params import ESTIMATOR_EXTERNAL
from ddtrack.firmware.tracker import Tracker
from test_fixed_alloc import MS, POSES, RS, _net_after


@pytest.fixture(scope="module")
def fw():
    return design.design(config.load().robot_set("calibrated")).firmware


def _with_fixes(n: int = 257) -> list[Measurement]:
    rnd = random.Random(1)
    out = []
    for m0 in MS[:n]:
        m = Measurement()
        m.w_r, m.w_l, m.i_r, m.i_l = m0.w_r, m0.w_l, m0.i_r, m0.i_l
        m.x, m.y, m.theta, m.has_pose = rnd.uniform(-3, 3), rnd.uniform(-3, 3), rnd.uniform(-3.1, 3.1), True
        out.append(m)
    return out


def test_lqi_step_is_allocation_free(fw):
    ctl = make_controller("lqi", fw)
    n = len(MS)
    assert _net_after(ctl, lambda k: ctl.step(MS[k % n], RS[k % n])) == (0, 0)


@pytest.mark.parametrize("kind,external", [("lqi", False), ("lqi", True), ("pid", False)])
def test_tracker_with_outer_loop_is_allocation_free(fw, kind, external):
    params = replace(fw, outer=replace(fw.outer, estimator=ESTIMATOR_EXTERNAL)) if external else fw
    tr = Tracker(params, kind, outer=True)
    ms = _with_fixes() if external else MS
    n = len(ms)
    assert _net_after(tr, lambda k: tr.step(ms[k % n], POSES[k % n], POSES[(k + 1) % n]), 2000) == (0, 0)
