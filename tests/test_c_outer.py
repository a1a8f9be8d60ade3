"""The C outer loop (c_export/src/ddt_outer.c) equals the Python fixed-point one bit for bit.

Vector set (codegen/cbuild/vectors.py `outer_vectors`: the heading wrap at +-pi, the dth clamp, the
du / dq clamps and the slew limit at their thresholds +-1 LSB, the fix path with has_pose on and
off, extremes and garbage) and hypothesis sequences with start states, UBSan build in process
(the shared vector set also runs under ASan in test_c_conformance.py); reset; the float API; and
the closed loop, where the C firmware (reference generator, outer loop, inner controller) drives
the Python plant and reproduces the Python fixed-point EM, REM and LEM exactly.
"""
from __future__ import annotations

import numpy as np
import pytest
from ddtrack.codegen.cbuild import vectors as cvectors
from ddtrack.codegen.cbuild.bindings import CPoseEstimator, CPoseLaw, CTracker, replay
from ddtrack.codegen.config import TESTS, TRAJECTORIES
from ddtrack.firmware import Measurement, Pose, WheelRef
from ddtrack.firmware.fixed import INT32_MAX, INT32_MIN, POS_LIMIT
from ddtrack.firmware.outer_fixed import PoseEstimatorQ, PoseLawQ
from ddtrack.firmware.params import ESTIMATOR_EXTERNAL
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import firmware_for, run_case, split_controller
from fixed_helpers import SETTINGS, assert_conform
from hypothesis import given, settings
from hypothesis import strategies as st


@pytest.fixture(scope="module")
def vectors(cal_design):
    return cvectors.outer_vectors(cal_design.firmware)


def test_outer_vectors_in_process(vectors, py, cb):
    assert {v["unit"] for v in vectors} == {"pose_est_odo", "pose_est_ext", "pose_law"}
    assert_conform(vectors, py, cb)


def test_outer_vectors_reach_what_they_claim(cal_design, vectors, py):
    oq = cal_design.firmware.fixed.outer
    outs = replay(py, vectors)
    law = [(v, o) for v, o in zip(vectors, outs) if v["unit"] == "pose_law"]
    est = [(v, o) for v, o in zip(vectors, outs) if v["unit"] != "pose_law"]
    # du and dq clamps at their thresholds: one-step vectors whose slew state is the target, so the
    # output is the state and `limited` is the clamp's decision, on and off
    one = [(v, o[0]) for v, o in law if len(v["steps"]) == 1 and v["state"] and v["state"] != [0, 0]]
    assert all(r[:2] == v["state"] for v, r in one)
    assert sum(r[2] for _, r in one) >= 4 and sum(1 - r[2] for _, r in one) >= 4
    vals = {abs(r[0]) for _, r in one}
    step = -(-oq.kx // (1 << oq.kx_shift))  # du moves by up to this many LSB per LSB of e_x
    assert {oq.du_max, oq.dq_max, oq.dq_max - 1} <= vals and any(oq.du_max - step <= x < oq.du_max for x in vals)
    # the slew limit: some step moves a wheel by exactly dw_max, and one by dw_max - 1 unscaled
    deltas = {abs(r[0]) for v, o in law if v["state"] == [0, 0] for r in o[:1]}
    assert oq.dw_max in deltas and oq.dw_max - 1 in deltas
    # the dth clamp: a heading step of exactly dth_max, and of dth_max - 1
    steps = set()
    for v, o in est:
        th = [v["state"][2] if v["state"] else 0] + [r[2] for r in o]
        steps |= {abs(((b - a + (1 << 31)) % (1 << 32)) - (1 << 31)) for a, b in zip(th, th[1:])}
    assert oq.dth_max in steps and oq.dth_max - 1 in steps and oq.dth_max + 1 not in steps
    # the wrap: headings on both sides of +-pi within one vector
    assert any(any(r[2] < (1 << 31) - (1 << 30) for r in o) and any((1 << 31) < r[2] < (3 << 30) for r in o)
               for _, o in est)
    # the fix path: adopted (has_fix 0 -> 1) with the external option only
    assert any(o[-1][4] == 1 for v, o in est if v["unit"] == "pose_est_ext")
    assert all(r[4] == 0 for v, o in est if v["unit"] == "pose_est_odo" and not v["state"] for r in o)


i32 = st.one_of(st.integers(INT32_MIN, INT32_MAX), st.sampled_from(cvectors.EXTREMES32),
                st.integers(-(1 << 25), 1 << 25))
u32 = st.one_of(st.integers(0, 0xFFFFFFFF), st.sampled_from([0, 1, (1 << 31) - 1, 1 << 31, (1 << 31) + 1,
                                                               0xFFFFFFFF]))
pos = st.one_of(st.integers(-POS_LIMIT, POS_LIMIT), st.sampled_from([-POS_LIMIT, -1, 0, 1, POS_LIMIT]),
                st.integers(-(1 << 56), 1 << 56))


@settings(max_examples=150, **SETTINGS)
@given(unit=st.sampled_from(["pose_est_odo", "pose_est_ext"]), data=st.data())
def test_estimator_sequences(py, cb, unit, data):
    state = data.draw(st.one_of(st.none(), st.tuples(pos, pos, u32, i32, i32, st.integers(0, 1), st.integers(0, 1))))
    steps = data.draw(st.lists(st.tuples(i32, i32, st.integers(0, 1), pos, pos, u32), min_size=1, max_size=30))
    assert_conform([{"unit": unit, "state": list(state) if state else None, "steps": [list(s) for s in steps]}],
                   py, cb)


@settings(max_examples=120, **SETTINGS)
@given(data=st.data())
def test_law_sequences(py, cb, data):
    state = data.draw(st.one_of(st.none(), st.tuples(i32, i32)))
    near = st.integers(-(1 << 52), 1 << 52)
    steps = []
    for _ in range(data.draw(st.integers(1, 30))):
        zx, zy = data.draw(pos), data.draw(pos)
        if data.draw(st.booleans()):  # an estimate near the desired pose
            ex = max(-POS_LIMIT, min(POS_LIMIT, zx + data.draw(near)))
            ey = max(-POS_LIMIT, min(POS_LIMIT, zy + data.draw(near)))
        else:
            ex, ey = data.draw(pos), data.draw(pos)
        steps.append([data.draw(i32), data.draw(i32), zx, zy, data.draw(u32), ex, ey, data.draw(u32)])
    assert_conform([{"unit": "pose_law", "state": list(state) if state else None, "steps": steps}], py, cb)


def test_reset_clears_the_c_state_and_replays(cal_design, c_lib):
    oq = cal_design.firmware.fixed.outer
    est, law = CPoseEstimator(c_lib, oq, ESTIMATOR_EXTERNAL), CPoseLaw(c_lib, oq)
    ref_e, ref_l = PoseEstimatorQ(oq, ESTIMATOR_EXTERNAL), PoseLawQ(oq)
    m, ff = Measurement(), WheelRef()

    def run(e, lw, n=200):
        out = []
        for k in range(n):
            m.w_r, m.w_l = 6.0 + 0.01 * k, 5.0
            m.has_pose, m.x, m.y, m.theta = k % 4 == 0, 0.001 * k, -0.002 * k, 0.01 * k
            ff.w_r, ff.w_l = 6.0, 5.5
            p = e.step(m)
            o = lw.step(ff, Pose(0.001 * k, 0.0, 0.0), e.pose_q)
            out.append((p.x, p.y, p.theta, o.w_r, o.w_l))
        return out

    whole = run(est, law)
    assert whole == run(ref_e, ref_l)  # C == Python through the float API
    assert est.s.primed and est.s.has_fix and law.s.out.w_r != 0
    est.reset()
    law.reset()
    assert (est.s.pose.x, est.s.pose.theta, est.s.primed, est.s.has_fix, est.s.w_r_prev) == (0, 0, 0, 0, 0)
    assert (law.s.out.w_r, law.s.out.w_l, law.s.limited) == (0, 0, 0)
    assert est.s.external == 1  # the option survives a reset
    assert run(est, law) == whole


def _pairs():
    rows = [(tr, te) for tr in TRAJECTORIES for te in TESTS]
    out = [(tr, te, c) for tr, te in rows for c in ("flc+pose", "lqr+pose+ext")]
    out += [(tr, te, c) for tr, te in (("circle", 2), ("eight", 1)) for c in ("pid+pose", "pid+pose+ext",
                                                                              "flc+pose+ext", "lqr+pose")]
    out += [(tr, te, c) for tr, te in (("s", 2), ("eight", 1)) for c in ("lqi+pose", "lqi+pose+ext")]
    return out


@pytest.mark.parametrize("trajectory,test,controller", _pairs())
def test_c_outer_loop_reproduces_python_fixed_metrics(cal_design, c_lib, trajectory, test, controller):
    sc = scenarios.build(cal_design.config, trajectory, test)
    kind, outer, estimator = split_controller(controller)
    py = run_case(cal_design, sc, controller, "fixed")
    tr = CTracker(c_lib, firmware_for(cal_design.firmware, estimator), kind, outer=outer)
    c = run_case(cal_design, sc, controller, "fixed", tracker=tr)
    assert np.array_equal(py.record.wheel_ref, c.record.wheel_ref)
    assert np.array_equal(py.record.volt, c.record.volt)
    assert (c.metrics.em, c.metrics.rem, c.metrics.lem) == (py.metrics.em, py.metrics.rem, py.metrics.lem)


def test_c_outer_loop_is_not_trivially_the_python_one(cal_design, c_lib):
    """Perturbing the C estimate once (1 mm) changes the run: the C outer loop is what runs."""
    sc = scenarios.build(cal_design.config, "s", 1)
    py = run_case(cal_design, sc, "lqr+pose", "fixed")
    tr = CTracker(c_lib, cal_design.firmware, "lqr", outer=True)
    k = [0]

    def poke(meas):
        k[0] += 1
        if k[0] == 300:
            tr.estimator.s.pose.x += 1 << (cal_design.firmware.fixed.outer.pos_frac - 10)

    c = run_case(cal_design, sc, "lqr+pose", "fixed", meas_link=poke, tracker=tr)
    assert not np.array_equal(py.record.wheel_ref, c.record.wheel_ref)
    assert c.metrics.em != py.metrics.em


@settings(max_examples=100, **SETTINGS)
@given(vals=st.lists(st.one_of(st.floats(-1e3, 1e3), st.sampled_from([float("nan"), float("inf"), -float("inf"),
                                                                        1e300, -1e300, -0.0])),
                     min_size=10, max_size=10), has=st.booleans())
def test_float_api_with_garbage_equals_python_fixed(cal_design, c_lib, vals, has):
    """The float boundary (quantize, C step, dequantize) of the C outer loop equals Python's, NaN,
    inf and huge values included."""
    oq = cal_design.firmware.fixed.outer
    pairs = [(PoseEstimatorQ(oq, ESTIMATOR_EXTERNAL), PoseLawQ(oq)),
             (CPoseEstimator(c_lib, oq, ESTIMATOR_EXTERNAL), CPoseLaw(c_lib, oq))]
    res = []
    for est, law in pairs:
        m, ff = Measurement(), WheelRef()
        out = []
        v = list(vals)
        for _ in range(3):
            m.w_r, m.w_l, m.x, m.y, m.theta = v[:5]
            m.has_pose = has
            ff.w_r, ff.w_l = v[5:7]
            p = est.step(m)
            o = law.step(ff, Pose(*v[7:10]), est.pose_q)
            out.append((p.x, p.y, p.theta, o.w_r, o.w_l, law.limited))
            v = v[1:] + v[:1]
        res.append(out)
    assert res[0] == res[1]
