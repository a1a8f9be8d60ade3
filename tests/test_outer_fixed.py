"""The fixed-point outer loop (firmware_py/outer_fixed.py) against the float one (outer.py).

Per step from the same state, within the bounds `codegen.scaling.design_outer` states; the
heading wrap at +-pi; the dth clamp; each clamp of the law and the slew limit; the external
fix path; garbage inputs; reset; step == step_q between quantize and dequantize; allocation-free
steps; and the closed loop: '+pose' / '+pose+ext' with the LQR and the PID inner loop in fixed
point give an EM within 2 % of float (in fact within 1e-5). The FLC rows are the documented
exception: the float 'flc+pose' loop itself moves its EM by more than 2 % under a constant
1e-7 rad/s bias on one measured wheel speed (docs/fixed_point.md, "Outer loop").
"""
from __future__ import annotations

import math
import random

import numpy as np
import pytest
from ddtrack.codegen.config import TESTS, TRAJECTORIES
from ddtrack.firmware import Measurement, Pose, WheelRef
from ddtrack.firmware.fixed import (
    INT32_MAX,
    INT32_MIN,
    POS_LIMIT,
    angle_to_bam,
    bam_to_angle,
    dequantize,
    quantize,
    quantize_pos,
)
from ddtrack.firmware.outer import PoseEstimator, PoseLaw, wrap_pi
from ddtrack.firmware.outer_fixed import PoseEstimatorQ, PoseLawQ, mul_q30_pos
from ddtrack.firmware.params import ESTIMATOR_EXTERNAL, ESTIMATOR_ODOMETRY
from ddtrack.firmware.signals import MeasurementQ, PoseQ, WheelRefQ
from ddtrack.firmware.tracker import Tracker
from ddtrack.hil.sim import scenarios
from ddtrack.hil.sim.loop import run_case
from fixed_helpers import SETTINGS, net_allocations
from hypothesis import given, settings
from hypothesis import strategies as st

TOL = 0.02


@pytest.fixture(scope="module")
def d(cal_design):
    return cal_design


@pytest.fixture(scope="module")
def oq(cal_design):
    return cal_design.firmware.fixed.outer


def _grid_pose(x, y, th, f):
    """A float pose on the fixed grid, and its integers."""
    pq = PoseQ()
    pq.x, pq.y, pq.theta = quantize_pos(x, f), quantize_pos(y, f), angle_to_bam(th)
    return Pose(dequantize(pq.x, f), dequantize(pq.y, f), bam_to_angle(pq.theta)), pq


def _twins(d, estimator=ESTIMATOR_ODOMETRY):
    from dataclasses import replace

    op = replace(d.firmware.outer, estimator=estimator)
    return PoseEstimator(op), PoseEstimatorQ(d.firmware.fixed.outer, estimator)


# ---- the design ---------------------------------------------------------------------------------------

def test_design_states_outer_formats_headroom_and_bounds(d, oq):
    names = {h.name for h in d.scaling.headroom}
    outer = [h for h in d.scaling.headroom if h.name.startswith("outer")]
    assert len(outer) >= 14 and all(h.holds for h in outer)
    assert "outer robot-frame rotation" in names
    b = d.scaling.bounds
    assert 0 < b["outer_est_xy"].at(1) < 1e-7  # metres per step
    assert 0 < b["outer_est_theta"].per_step < 1e-8  # rad per step
    assert 0 < b["outer_law"].at(1) < 1e-3  # rad/s
    assert oq.pos_frac == d.firmware.fixed.refgen.pos_frac and oq.sin_table is d.firmware.fixed.refgen.sin_table
    assert d.firmware.fixed.format("outer error").frac == oq.e_frac
    assert math.isclose(dequantize(oq.dth_max, 0) / (2 ** 32) * 2 * math.pi, 0.2, rel_tol=1e-8)


def test_mul_q30_pos_is_the_exact_rounded_product():
    rnd = random.Random(1)
    for _ in range(2000):
        c = rnd.choice((0, 1, 1 << 30, rnd.randint(0, 1 << 30)))
        dd = rnd.choice((-2 * POS_LIMIT, 2 * POS_LIMIT, -1, 0, 1, rnd.randint(-2 * POS_LIMIT, 2 * POS_LIMIT)))
        assert mul_q30_pos(c, dd) == (c * dd + (1 << 29)) >> 30


# ---- estimator: one step from the same state ------------------------------------------------------------

wheel = st.floats(-40.0, 40.0)


@settings(max_examples=300, **SETTINGS)
@given(x=st.floats(-100, 100), y=st.floats(-100, 100), th=st.floats(-4, 4), w=st.lists(wheel, min_size=4, max_size=4),
       scale=st.sampled_from([1.0, 0.01]))
def test_estimator_one_step_within_bound(d, oq, x, y, th, w, scale):
    ef, eq = _twins(d)
    pose, pq = _grid_pose(x, y, th, oq.pos_frac)
    w = [quantize(v * scale, oq.speed_frac) for v in w]
    eq.reset_q(pq)
    ef.reset(pose.x, pose.y, pose.theta)
    m0, m1 = Measurement(), Measurement()
    m0.w_r, m0.w_l = dequantize(w[0], oq.speed_frac), dequantize(w[1], oq.speed_frac)
    m1.w_r, m1.w_l = dequantize(w[2], oq.speed_frac), dequantize(w[3], oq.speed_frac)
    for m in (m0, m1):
        a, b = ef.step(m), eq.step(m)
    bxy, bth = d.scaling.bounds["outer_est_xy"].at(1), d.scaling.bounds["outer_est_theta"].at(1)
    assert abs(a.x - b.x) <= bxy and abs(a.y - b.y) <= bxy
    assert abs(wrap_pi(a.theta - b.theta)) <= bth


@pytest.mark.parametrize("seed", [1, 2])
def test_estimator_heading_drift_within_linear_bound(d, oq, seed):
    """1,000 steps of noisy wheel speeds from the same start: heading within n x per_step, and the
    positions within the sum of the per-step bound and |ds| times the heading bound so far."""
    rnd = random.Random(seed)
    ef, eq = _twins(d)
    m = Measurement()
    b_xy, b_th = d.scaling.bounds["outer_est_xy"], d.scaling.bounds["outer_est_theta"]
    pos_bound, worst = 0.0, 0.0
    p = d.firmware.outer
    for k in range(1000):
        m.w_r = dequantize(quantize(8.0 + 3 * math.sin(k / 50) + rnd.gauss(0, 0.05), oq.speed_frac), oq.speed_frac)
        m.w_l = dequantize(quantize(6.0 + rnd.gauss(0, 0.05), oq.speed_frac), oq.speed_frac)
        a, b = ef.step(m), eq.step(m)
        n = max(k, 1)
        assert abs(wrap_pi(a.theta - b.theta)) <= b_th.at(n)
        pos_bound += b_xy.at(1) + 0.5 * p.r * p.ts * (abs(m.w_r) + abs(m.w_l) + 20) * b_th.at(n)
        worst = max(worst, abs(a.x - b.x), abs(a.y - b.y))
        assert abs(a.x - b.x) <= pos_bound and abs(a.y - b.y) <= pos_bound
    assert worst > 0.0  # the twins are not the same code


def test_estimator_heading_wraps_at_pi(d, oq):
    """Turning on the spot through +-pi: the binary angle wraps, the dequantized heading jumps
    from +pi to -pi exactly like the float's, and the two stay together."""
    ef, eq = _twins(d)
    ef.reset(0.0, 0.0, math.pi - 0.05)
    eq.reset(0.0, 0.0, math.pi - 0.05)
    m = Measurement()
    m.w_r, m.w_l = 4.0, -4.0  # 0.02 rad a period
    seen_wrap = False
    for _ in range(10):
        a, b = ef.step(m), eq.step(m)
        assert abs(wrap_pi(a.theta - b.theta)) < 1e-7
        seen_wrap |= b.theta < 0.0
        assert -math.pi < b.theta <= math.pi
    assert seen_wrap
    assert bam_to_angle(1 << 31) == math.pi and bam_to_angle((1 << 31) + 1) < 0.0  # (-pi, pi], as wrap_pi


def test_dth_clamp(d, oq):
    """A wheel-speed difference beyond 80 rad/s turns the estimate by exactly dth_max a period."""
    _, eq = _twins(d)
    mq = MeasurementQ()
    mq.w_r, mq.w_l = INT32_MAX, INT32_MIN
    eq.step_q(mq, None)
    th0 = eq.pose_q.theta
    eq.step_q(mq, None)  # sums of two samples: 4 x 1024 rad/s of difference
    assert (eq.pose_q.theta - th0) % (1 << 32) == oq.dth_max
    th1 = eq.pose_q.theta
    mq.w_r, mq.w_l = INT32_MIN, INT32_MAX
    eq.step_q(mq, None)  # the mean of the two samples has no difference: no turn
    assert eq.pose_q.theta == th1
    eq.step_q(mq, None)
    assert (th1 - eq.pose_q.theta) % (1 << 32) == oq.dth_max
    # just inside the clamp, the float agrees
    ef, eq = _twins(d)
    m = Measurement()
    m.w_r, m.w_l = 39.0, -39.0  # 78 rad/s of difference: 0.195 rad a period
    for _ in range(3):
        a, b = ef.step(m), eq.step(m)
    assert abs(wrap_pi(a.theta - b.theta)) < 1e-8 and abs(a.x - b.x) < 1e-9


def test_external_fix_path(d, oq):
    ef, eq = _twins(d, ESTIMATOR_EXTERNAL)
    m = Measurement()
    m.w_r = m.w_l = 5.0
    a, b = ef.step(m), eq.step(m)  # no fix yet: odometry
    assert (b.x, b.y) == (0.0, 0.0) and not eq.has_fix
    m.has_pose, m.x, m.y, m.theta = True, 1.0, -2.0, 3.1
    a, b = ef.step(m), eq.step(m)  # the first fix is adopted as it is
    fixq = _grid_pose(1.0, -2.0, 3.1, oq.pos_frac)[0]
    assert (b.x, b.y, b.theta) == (fixq.x, fixq.y, fixq.theta) and eq.has_fix
    m.x, m.y, m.theta = 1.5, -2.5, -3.1  # across the wrap: blends the short way round
    for _ in range(30):
        a, b = ef.step(m), eq.step(m)
        assert abs(a.x - b.x) < 1e-6 and abs(a.y - b.y) < 1e-6 and abs(wrap_pi(a.theta - b.theta)) < 1e-6
    assert abs(wrap_pi(b.theta + 3.1)) < 0.05
    m.has_pose = False
    x0 = eq.pose_q.x
    eq.step(m)
    ef.step(m)
    assert eq.pose_q.x != x0  # odometry only, no pull
    m.has_pose, m.x = True, float("nan")  # a fix that is not finite counts as none
    snap = (eq.pose_q.x, eq.pose_q.y)
    eq.step(m)
    ef.step(m)
    assert abs(eq.pose.x - ef.pose.x) < 1e-5 and (eq.pose_q.x, eq.pose_q.y) != snap
    # the odometry option ignores fixes
    _, eo = _twins(d, ESTIMATOR_ODOMETRY)
    m.x = 50.0
    for _ in range(3):
        eo.step(m)
    assert abs(eo.pose.x) < 0.2


def test_estimator_garbage_saturates_never_wraps(d, oq):
    _, eq = _twins(d, ESTIMATOR_EXTERNAL)
    m = Measurement()
    for v in (float("nan"), float("inf"), -float("inf"), 1e300, -1e300):
        m.w_r, m.w_l, m.has_pose, m.x, m.y, m.theta = v, -v if v == v else v, True, v, v, v
        p = eq.step(m)
        q = eq.pose_q
        assert -POS_LIMIT <= q.x <= POS_LIMIT and -POS_LIMIT <= q.y <= POS_LIMIT and 0 <= q.theta < 1 << 32
        assert math.isfinite(p.x) and math.isfinite(p.theta)
    fix = PoseQ()
    fix.x, fix.y = POS_LIMIT, -POS_LIMIT
    eq.reset_q()
    mq = MeasurementQ()
    mq.w_r = mq.w_l = INT32_MAX
    eq.step_q(mq, fix)
    for _ in range(300):
        eq.step_q(mq, fix)  # pushed beyond the limit by odometry and by the fix: clamped
    assert eq.pose_q.x == POS_LIMIT or eq.pose_q.x > POS_LIMIT - (1 << 60)
    assert -POS_LIMIT <= eq.pose_q.y <= POS_LIMIT


# ---- law: one step from the same slew state -------------------------------------------------------------

@settings(max_examples=400, **SETTINGS)
@given(ff=st.lists(st.floats(-1, 1), min_size=2, max_size=2), out=st.lists(st.floats(-1, 1), min_size=2, max_size=2),
       zd=st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-4, 4)),
       err=st.tuples(st.floats(-0.7, 0.7), st.floats(-0.7, 0.7), st.floats(-4, 4)),
       scale=st.sampled_from([1.0, 0.03, 1e-3]))
def test_law_one_step_within_bound(d, oq, ff, out, zd, err, scale):
    W = d.scaling.ranges.speed * scale
    lf, lq = PoseLaw(d.firmware.outer), PoseLawQ(oq)
    f = oq.speed_frac
    ffq = [quantize(v * W, f) for v in ff]
    lq.out_q.w_r, lq.out_q.w_l = (quantize(v * W, f) for v in out)
    lf.out.w_r, lf.out.w_l = dequantize(lq.out_q.w_r, f), dequantize(lq.out_q.w_l, f)
    ffr = WheelRef()
    ffr.w_r, ffr.w_l = dequantize(ffq[0], f), dequantize(ffq[1], f)
    zf, _ = _grid_pose(*zd, oq.pos_frac)
    ef, _ = _grid_pose(zd[0] - err[0], zd[1] - err[1], zd[2] - err[2], oq.pos_frac)
    a = lf.step(ffr, zf, ef)
    b = lq.step(ffr, zf, ef)
    bound = d.scaling.bounds["outer_law"].at(1)
    assert abs(a.w_r - b.w_r) <= bound and abs(a.w_l - b.w_l) <= bound


def _law_q(oq, ff=(0, 0), zd=(0, 0, 0), est=(0, 0, 0), out=(0, 0)):
    law = PoseLawQ(oq)
    law.out_q.w_r, law.out_q.w_l = out
    f, z, e = WheelRefQ(), PoseQ(), PoseQ()
    f.w_r, f.w_l = ff
    z.x, z.y, z.theta = zd
    e.x, e.y, e.theta = est
    o = law.step_q(f, z, e)
    return law, (o.w_r, o.w_l)


def test_law_clamps_and_slew(d, oq):
    one_m = 1 << oq.pos_frac
    big_out = (1 << 30, 1 << 30)  # slew state far away: the clamps show in t = out + d, not limited by slew
    # du clamp: 1 m ahead along the heading -> kx e_x = 2 m/s, clamped to dv_max / r
    law, _ = _law_q(oq, zd=(one_m, 0, 0), out=big_out)
    assert law.limited and law.e_x == 1 << oq.e_frac
    law_in, o_in = _law_q(oq, zd=(one_m // 1000, 0, 0), out=(0, 0))  # 1 mm: kx e_x = 2 mm/s, no clamp
    assert o_in[0] == o_in[1] > 0
    # the du clamp value itself, with the slew limit off (out already at the target)
    t = oq.du_max
    law2, o2 = _law_q(oq, zd=(one_m, 0, 0), out=(t, t))
    assert o2 == (t, t) and law2.limited
    # dq clamp: heading error pi/2 -> kth sin = 10 rad/s of wheel difference, clamped to 4 rad/s
    law3, o3 = _law_q(oq, zd=(0, 0, 1 << 30), out=(oq.dq_max, -oq.dq_max))
    assert o3 == (oq.dq_max, -oq.dq_max) and law3.limited
    # slew: from rest, a 10 rad/s feedforward step moves each wheel by at most dw_max (+1 LSB)
    w = quantize(10.0, oq.speed_frac)
    law4, o4 = _law_q(oq, ff=(w, w // 2))
    assert law4.limited and abs(o4[0] - oq.dw_max) <= 1 and abs(o4[1] - oq.dw_max // 2) <= 1  # curvature kept
    law5, o5 = _law_q(oq, ff=(oq.dw_max, -oq.dw_max))  # exactly at the limit: not scaled
    assert o5 == (oq.dw_max, -oq.dw_max) and not law5.limited
    law6, o6 = _law_q(oq, ff=(oq.dw_max + 2, 0))
    assert law6.limited and o6[0] == oq.dw_max


def test_law_heading_error_wraps(d, oq):
    """Estimate at pi - eps, desired at -pi + eps: the heading error is +2 eps, in both twins."""
    eps = 1e-3
    lf, lq = PoseLaw(d.firmware.outer), PoseLawQ(oq)
    ff = WheelRef()
    zf, _ = _grid_pose(0.0, 0.0, -math.pi + eps, oq.pos_frac)
    ef, _ = _grid_pose(0.0, 0.0, math.pi - eps, oq.pos_frac)
    a, b = lf.step(ff, zf, ef), lq.step(ff, zf, ef)
    assert abs(bam_to_angle(lq.e_th & 0xFFFFFFFF) - lf.e_th) < 1e-12 and abs(lf.e_th - 2 * eps) < 2e-9
    assert b.w_r > 0 > b.w_l and abs(a.w_r - b.w_r) < 1e-5


@settings(max_examples=100, **SETTINGS)
@given(vals=st.lists(st.one_of(st.floats(-1e3, 1e3), st.sampled_from([float("nan"), float("inf"), -float("inf"),
                                                                        1e300, -1e300])), min_size=8, max_size=8))
def test_law_garbage_saturates(d, oq, vals):
    lq = PoseLawQ(oq)
    ff = WheelRef()
    ff.w_r, ff.w_l = vals[:2]
    for _ in range(2):
        o = lq.step(ff, Pose(*vals[2:5]), Pose(*vals[5:8]))
        assert INT32_MIN <= lq.out_q.w_r <= INT32_MAX and INT32_MIN <= lq.out_q.w_l <= INT32_MAX
        assert math.isfinite(o.w_r) and math.isfinite(o.w_l) and not lq.fault


# ---- boundary, reset, allocation -------------------------------------------------------------------------

def test_step_is_step_q_between_quantize_and_dequantize(d, oq):
    rnd = random.Random(3)
    e1, e2 = PoseEstimatorQ(oq, ESTIMATOR_EXTERNAL), PoseEstimatorQ(oq, ESTIMATOR_EXTERNAL)
    l1, l2 = PoseLawQ(oq), PoseLawQ(oq)
    m, mq, fix = Measurement(), MeasurementQ(), PoseQ()
    for k in range(300):
        m.w_r, m.w_l = rnd.uniform(-20, 20), rnd.uniform(-20, 20)
        m.has_pose = k % 3 == 0
        m.x, m.y, m.theta = rnd.uniform(-5, 5), rnd.uniform(-5, 5), rnd.uniform(-4, 4)
        p = e1.step(m)
        mq.w_r, mq.w_l = quantize(m.w_r, oq.speed_frac), quantize(m.w_l, oq.speed_frac)
        fix.x, fix.y, fix.theta = quantize_pos(m.x, oq.pos_frac), quantize_pos(m.y, oq.pos_frac), angle_to_bam(m.theta)
        pq = e2.step_q(mq, fix if m.has_pose else None)
        assert (p.x, p.y, p.theta) == (dequantize(pq.x, oq.pos_frac), dequantize(pq.y, oq.pos_frac),
                                       bam_to_angle(pq.theta))
        ff = WheelRef()
        ff.w_r, ff.w_l = rnd.uniform(-20, 20), rnd.uniform(-20, 20)
        zd = Pose(rnd.uniform(-5, 5), rnd.uniform(-5, 5), rnd.uniform(-4, 4))
        o = l1.step(ff, zd, e1.pose_q)
        fq, zq = WheelRefQ(), PoseQ()
        fq.w_r, fq.w_l = quantize(ff.w_r, oq.speed_frac), quantize(ff.w_l, oq.speed_frac)
        zq.x, zq.y, zq.theta = quantize_pos(zd.x, oq.pos_frac), quantize_pos(zd.y, oq.pos_frac), angle_to_bam(zd.theta)
        oq2 = l2.step_q(fq, zq, pq)
        assert (o.w_r, o.w_l) == (dequantize(oq2.w_r, oq.speed_frac), dequantize(oq2.w_l, oq.speed_frac))


@pytest.mark.parametrize("kind", ["lqr", "pid", "flc"])
def test_tracker_reset_replays_exactly(d, kind):
    sc = scenarios.build(d.config, "s", 1)
    a = run_case(d, sc, kind + "+pose+ext", "fixed")
    tr = Tracker(__import__("ddtrack.hil.sim.loop", fromlist=["firmware_for"]).firmware_for(d.firmware, ESTIMATOR_EXTERNAL),
                 kind, "fixed", outer=True)
    b = run_case(d, sc, kind + "+pose+ext", "fixed", tracker=tr)
    tr.reset()
    c = run_case(d, sc, kind + "+pose+ext", "fixed", tracker=tr)
    assert np.array_equal(a.record.volt, b.record.volt) and np.array_equal(b.record.volt, c.record.volt)
    assert np.array_equal(b.record.wheel_ref, c.record.wheel_ref)
    assert not np.array_equal(a.record.wheel_ref, run_case(d, sc, kind, "fixed").record.wheel_ref)


def test_fixed_outer_needs_fixed_outer_params(d):
    from dataclasses import replace

    fw = replace(d.firmware, fixed=replace(d.firmware.fixed, outer=None))
    with pytest.raises(ValueError, match="fixed-point outer loop"):
        Tracker(fw, "lqr", "fixed", outer=True)


@pytest.mark.parametrize("kind", ["lqr", "flc", "lqi"])
def test_tracker_with_outer_loop_step_is_allocation_free(d, kind):
    from ddtrack.hil.sim.loop import firmware_for

    tr = Tracker(firmware_for(d.firmware, ESTIMATOR_EXTERNAL), kind, "fixed", outer=True)
    rnd = random.Random(0)
    ms, poses = [], []
    for k in range(101):
        m = Measurement()
        m.w_r, m.w_l, m.i_r, m.i_l = (rnd.uniform(-30.0, 30.0) for _ in range(4))
        m.has_pose, m.x, m.y, m.theta = k % 2 == 0, rnd.uniform(-3, 3), rnd.uniform(-3, 3), rnd.uniform(-3, 3)
        ms.append(m)
        poses.append(Pose(rnd.uniform(-3, 3), rnd.uniform(-3, 3), rnd.uniform(-50, 50)))

    def step(k):
        tr.step(ms[k % 101], poses[k % 101], poses[(k + 1) % 101])

    assert net_allocations(tr, step, 2000, warmup=500) == (0, 0)


# ---- closed loop -----------------------------------------------------------------------------------------

def _em(d, sc, ctl, arith, link=None):
    with np.errstate(all="ignore"):
        return run_case(d, sc, ctl, arith, meas_link=link).metrics.em


@pytest.mark.parametrize("trajectory", TRAJECTORIES)
@pytest.mark.parametrize("test", TESTS)
def test_fixed_em_within_2_percent_of_float_with_outer_loop(d, trajectory, test):
    sc = scenarios.build(d.config, trajectory, test)
    failures = []
    for ctl in ("lqr+pose", "pid+pose", "lqi+pose", "lqr+pose+ext", "pid+pose+ext", "lqi+pose+ext"):
        em_f, em_q = _em(d, sc, ctl, "float"), _em(d, sc, ctl, "fixed")
        rel = em_q / em_f - 1.0
        if not abs(rel) <= TOL:
            failures.append(f"{ctl}: EM float {em_f:.6g} fixed {em_q:.6g} ({rel:+.2%})")
        assert abs(rel) < 1e-4, (ctl, rel)  # the linear inner loops: far closer than 2 %
    assert not failures, "; ".join(failures)


def test_flc_with_outer_loop_is_chaotic_in_float(d):
    """Why 'flc+pose' is outside 2 %: the float loop alone, with a constant bias of 1e-7 rad/s on
    the measured left wheel speed, moves its EM by more than 2 % (the LQR loop by < 1e-4)."""
    sc = scenarios.build(d.config, "eight", 2)

    def bias(m):
        m.w_l += 1e-7

    em = _em(d, sc, "flc+pose", "float")
    assert abs(_em(d, sc, "flc+pose", "float", bias) / em - 1.0) > TOL
    em_l = _em(d, sc, "lqr+pose", "float")
    assert abs(_em(d, sc, "lqr+pose", "float", bias) / em_l - 1.0) < 1e-4


def test_fixed_outer_loop_follows_the_float_one_along_a_flc_run(d, oq):
    """Open loop along the float 'flc+pose' run (the same measurements into both twins): the fixed
    estimate stays within the heading bound and micrometres of the float one, so the closed-loop
    spread of the FLC rows comes from the loop, not from the outer loop's arithmetic."""
    sc = scenarios.build(d.config, "eight", 2)
    ms = []

    def keep(m):
        c = Measurement()
        c.w_r, c.w_l = dequantize(quantize(m.w_r, oq.speed_frac), oq.speed_frac), \
            dequantize(quantize(m.w_l, oq.speed_frac), oq.speed_frac)
        ms.append(c)

    run_case(d, sc, "flc+pose", "float", meas_link=keep)
    ef, eq = _twins(d)
    ef.reset(*sc.start)
    eq.reset(*sc.start)
    ef.reset(eq.pose.x, eq.pose.y, eq.pose.theta)
    b_th = d.scaling.bounds["outer_est_theta"]
    worst = 0.0
    for k, m in enumerate(ms):
        a, b = ef.step(m), eq.step(m)
        assert abs(wrap_pi(a.theta - b.theta)) <= b_th.at(max(k, 1))
        worst = max(worst, abs(a.x - b.x), abs(a.y - b.y))
    assert worst < 1e-6


def test_simulate_runs_the_fixed_outer_loop(tmp_path, capsys):
    from ddtrack.codegen import config
    from ddtrack.hil.cli.main import main

    f = tmp_path / "p.toml"
    f.write_text(config.defaults_text().replace("s_duration = 10.0", "s_duration = 2.0"))
    assert main(["simulate", "--params", str(f), "--controller", "pid+pose+ext", "--trajectory", "s", "--test", "2",
                 "--arith", "fixed"]) == 0
    assert "(fixed): EM" in capsys.readouterr().out
    assert main(["simulate", "--params", str(f), "--controller", "lqi+pose+ext", "--trajectory", "s", "--test", "2",
                 "--arith", "fixed"]) == 0  # with the fixed LQI inside
