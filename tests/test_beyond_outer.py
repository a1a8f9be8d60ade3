"""Outer loop (firmware_py/outer.py): angle wrap, odometry, external fix, Kanayama-type law."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest
from ddtrack.firmware.outer import PoseEstimator, PoseLaw, sinc, wrap_pi
from ddtrack.firmware.params import ESTIMATOR_EXTERNAL, ESTIMATOR_ODOMETRY, OuterParams
from ddtrack.firmware.signals import Measurement, Pose, WheelRef
from hypothesis import given, settings
from hypothesis import strategies as st

P = OuterParams(ts=0.01, r=0.0925, d=0.37, kx=2.0, ky=10.0, kth=5.0, dv_max=0.3, domega_max=2.0,
                dw_max=0.15, estimator=ESTIMATOR_ODOMETRY, l_xy=0.2, l_th=0.25)
BIG = replace(P, dv_max=1e9, domega_max=1e9, dw_max=1e9)  # no clamps: the bare law
finite = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)
angle = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)


@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_wrap_is_in_range_and_congruent(a):
    w = wrap_pi(a)
    assert -math.pi < w <= math.pi
    k = (a - w) / (2 * math.pi)
    assert abs(k - round(k)) < 1e-6


def test_wrap_edges():
    assert wrap_pi(math.pi) == pytest.approx(math.pi)
    assert wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert wrap_pi(0.0) == 0.0
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


@given(st.floats(min_value=-3.0, max_value=3.0, allow_nan=False))
def test_sinc_matches_sin_over_h(h):
    ref = 1.0 if h == 0.0 else math.sin(h) / h
    assert sinc(h) == pytest.approx(ref, rel=0, abs=3e-10)


def _run_odometry(est: PoseEstimator, w_r: float, w_l: float, n: int) -> Pose:
    m = Measurement()
    m.w_r, m.w_l = w_r, w_l
    for _ in range(n):
        pose = est.step(m)
    return pose


def _arc(x0, y0, th0, w_r, w_l, t):
    """Closed-form pose after time t at constant wheel speeds."""
    v = P.r * (w_r + w_l) / 2.0
    om = P.r * (w_r - w_l) / P.d
    if abs(om) < 1e-12:
        return x0 + v * t * math.cos(th0), y0 + v * t * math.sin(th0), th0
    th = th0 + om * t
    return x0 + v / om * (math.sin(th) - math.sin(th0)), y0 - v / om * (math.cos(th) - math.cos(th0)), th


@settings(max_examples=60, deadline=None)
@given(w_r=st.floats(-30, 30), w_l=st.floats(-30, 30), th0=st.floats(-3.1, 3.1), x0=finite, y0=finite,
       n=st.integers(1, 400))
def test_odometry_is_exact_for_constant_wheel_speeds(w_r, w_l, th0, x0, y0, n):
    est = PoseEstimator(P)
    est.reset(x0, y0, th0)
    # The first sample only primes the estimator; each further one advances by one period.
    pose = _run_odometry(est, w_r, w_l, n + 1)
    x, y, th = _arc(x0, y0, th0, w_r, w_l, n * P.ts)
    assert pose.x == pytest.approx(x, abs=1e-9)
    assert pose.y == pytest.approx(y, abs=1e-9)
    assert wrap_pi(pose.theta - th) == pytest.approx(0.0, abs=1e-9)


def test_odometry_straight_and_spin():
    est = PoseEstimator(P)
    est.reset(0.0, 0.0, 0.0)
    pose = _run_odometry(est, 10.0, 10.0, 101)  # 1 s at v = 0.925 m/s
    assert (pose.x, pose.y, pose.theta) == pytest.approx((0.925, 0.0, 0.0), abs=1e-12)
    est.reset(1.0, 2.0, 0.0)
    w = math.pi * P.d / (2 * P.r)  # spin in place at r w / d = pi/2 rad/s, for 1 s
    pose = _run_odometry(est, w / 2, -w / 2, 101)
    assert (pose.x, pose.y) == pytest.approx((1.0, 2.0), abs=1e-12)
    assert pose.theta == pytest.approx(math.pi / 2, abs=1e-12)


def test_odometry_ignores_non_finite_samples():
    est = PoseEstimator(P)
    est.reset(0.5, 0.5, 0.1)
    m = Measurement()
    m.w_r, m.w_l = 5.0, 5.0
    est.step(m)
    before = (est.pose.x, est.pose.y, est.pose.theta)
    m.w_r = float("nan")
    est.step(m)
    assert (est.pose.x, est.pose.y, est.pose.theta) == before
    m.w_r = 5.0
    est.step(m)  # the last finite sample (5, 5) is still the previous one: one clean period
    assert est.pose.x == pytest.approx(before[0] + 5.0 * P.r * P.ts * math.cos(0.1), abs=1e-12)


def test_external_fix_first_adopted_then_blended():
    p = replace(P, estimator=ESTIMATOR_EXTERNAL, l_xy=0.5, l_th=0.5)
    est = PoseEstimator(p)
    est.reset(0.0, 0.0, 0.0)
    m = Measurement()
    m.x, m.y, m.theta, m.has_pose = 1.0, -1.0, 0.4, True
    pose = est.step(m)  # first fix replaces the start pose
    assert (pose.x, pose.y, pose.theta) == pytest.approx((1.0, -1.0, 0.4))
    m.x, m.y, m.theta = 2.0, -1.0, 0.6
    pose = est.step(m)  # wheels at rest: no odometry increment, half-way to the fix
    assert (pose.x, pose.y, pose.theta) == pytest.approx((1.5, -1.0, 0.5))
    for _ in range(60):
        pose = est.step(m)
    assert (pose.x, pose.y, pose.theta) == pytest.approx((2.0, -1.0, 0.6), abs=1e-12)


def test_external_fix_heading_blends_across_the_wrap():
    p = replace(P, estimator=ESTIMATOR_EXTERNAL, l_xy=0.5, l_th=0.5)
    est = PoseEstimator(p)
    m = Measurement()
    m.has_pose, m.theta = True, math.pi - 0.1
    est.step(m)
    m.theta = -math.pi + 0.1  # 0.2 rad further, across +-pi
    pose = est.step(m)
    assert wrap_pi(pose.theta - math.pi) == pytest.approx(0.0, abs=1e-12)


def test_odometry_option_ignores_fixes_and_external_ignores_missing_or_bad_fixes():
    m = Measurement()
    m.x, m.y, m.theta, m.has_pose = 5.0, 5.0, 1.0, True
    start = pytest.approx((0.1, 0.2, 0.3), abs=1e-15)
    est = PoseEstimator(P)  # odometry
    est.reset(0.1, 0.2, 0.3)
    assert (est.step(m).x, est.pose.y, est.pose.theta) == start
    est = PoseEstimator(replace(P, estimator=ESTIMATOR_EXTERNAL))
    est.reset(0.1, 0.2, 0.3)
    m.has_pose = False
    assert (est.step(m).x, est.pose.y, est.pose.theta) == start
    m.has_pose, m.x = True, float("inf")
    assert (est.step(m).x, est.pose.y, est.pose.theta) == start


def _law(p, ff_r, ff_l, zd, est, prev=None):
    law = PoseLaw(p)
    if prev is not None:
        law.out.w_r, law.out.w_l = prev
    ff = WheelRef()
    ff.w_r, ff.w_l = ff_r, ff_l
    return law, law.step(ff, Pose(*zd), Pose(*est))


@given(ff_r=finite, ff_l=finite, x=finite, y=finite, th=angle)
def test_zero_error_gives_the_feedforward(ff_r, ff_l, x, y, th):
    law, out = _law(BIG, ff_r, ff_l, (x, y, th), (x, y, th))
    assert (out.w_r, out.w_l) == pytest.approx((ff_r, ff_l), rel=1e-12, abs=1e-12)
    assert (law.e_x, law.e_y, law.e_th) == (0.0, 0.0, 0.0)
    assert not law.limited and not law.fault


@given(th=angle, dist=st.floats(0.01, 1.0))
def test_error_is_in_the_robot_frame(th, dist):
    # Desired pose straight ahead of the robot: pure e_x; to its left: pure e_y.
    ahead = (dist * math.cos(th), dist * math.sin(th), th)
    law, _ = _law(BIG, 10.0, 10.0, ahead, (0.0, 0.0, th))
    assert (law.e_x, law.e_y) == pytest.approx((dist, 0.0), abs=1e-12)
    left = (-dist * math.sin(th), dist * math.cos(th), th)
    law, _ = _law(BIG, 10.0, 10.0, left, (0.0, 0.0, th))
    assert (law.e_x, law.e_y) == pytest.approx((0.0, dist), abs=1e-12)


def test_error_signs_drive_the_robot_towards_the_path():
    ff = 10.0  # straight ahead, v_d = 0.925 m/s
    _, out = _law(BIG, ff, ff, (0.1, 0.0, 0.0), (0.0, 0.0, 0.0))  # desired ahead: speed up
    assert out.w_r > ff and out.w_l > ff and out.w_r == pytest.approx(out.w_l)
    _, out = _law(BIG, ff, ff, (-0.1, 0.0, 0.0), (0.0, 0.0, 0.0))  # desired behind: slow down
    assert out.w_r < ff and out.w_l < ff
    _, out = _law(BIG, ff, ff, (0.0, 0.1, 0.0), (0.0, 0.0, 0.0))  # desired to the left: turn left
    assert out.w_r > out.w_l
    _, out = _law(BIG, ff, ff, (0.0, 0.0, 0.2), (0.0, 0.0, 0.0))  # desired heading left: turn left
    assert out.w_r > out.w_l
    _, out = _law(BIG, ff, ff, (0.0, -0.1, -0.2), (0.0, 0.0, 0.0))  # both right: turn right
    assert out.w_r < out.w_l


def test_law_values():
    # v_d = 0.925, omega_d = 0; e_x = 0.05, e_y = 0.02, e_th = 0.1.
    law, out = _law(BIG, 10.0, 10.0, (0.05, 0.02, 0.1), (0.0, 0.0, 0.0))
    v = 0.925 * math.cos(0.1) + 2.0 * 0.05
    om = 0.925 * 10.0 * 0.02 + 5.0 * math.sin(0.1)
    assert out.w_r == pytest.approx((v + 0.185 * om) / 0.0925, rel=1e-12)
    assert out.w_l == pytest.approx((v - 0.185 * om) / 0.0925, rel=1e-12)


def test_corrections_are_clamped():
    law, out = _law(replace(P, dw_max=1e9), 10.0, 10.0, (5.0, 5.0, 0.0), (0.0, 0.0, 0.0))
    assert law.limited
    v = (out.w_r + out.w_l) * P.r / 2
    om = (out.w_r - out.w_l) * P.r / P.d
    assert v == pytest.approx(0.925 + P.dv_max)
    assert om == pytest.approx(P.domega_max)


def test_slew_limit_keeps_the_curvature():
    law, out = _law(replace(P, dv_max=1e9, domega_max=1e9), 8.0, 4.0, (0, 0, 0), (0, 0, 0), prev=(0.0, 0.0))
    assert law.limited
    assert out.w_r == pytest.approx(P.dw_max)  # the larger change moves by dw_max ...
    assert out.w_l == pytest.approx(P.dw_max / 2)  # ... the other by the same fraction
    for _ in range(200):
        ff = WheelRef()
        ff.w_r, ff.w_l = 8.0, 4.0
        out = law.step(ff, Pose(), Pose())
    assert (out.w_r, out.w_l) == pytest.approx((8.0, 4.0))
    assert not law.limited


def test_non_finite_estimate_falls_back_to_feedforward():
    law, out = _law(BIG, 6.0, 5.0, (0.0, 0.0, 0.0), (float("nan"), 0.0, 0.0))
    assert law.fault
    assert (out.w_r, out.w_l) == pytest.approx((6.0, 5.0))


def _unicycle_closed_loop(p, zd_fn, start, n, ts=0.01):
    """Ideal inner loop (wheels follow the reference exactly), exact pose from the odometry arc."""
    law = PoseLaw(p)
    est = PoseEstimator(p)
    x, y, th = start
    errs = []
    for k in range(n):
        z0, z1 = zd_fn(k * ts), zd_fn((k + 1) * ts)
        s = math.cos(z0[2]) * (z1[0] - z0[0]) + math.sin(z0[2]) * (z1[1] - z0[1])
        ff = WheelRef()
        ff.w_r = s / (p.r * ts) + p.d * (z1[2] - z0[2]) / (2 * p.r * ts)
        ff.w_l = s / (p.r * ts) - p.d * (z1[2] - z0[2]) / (2 * p.r * ts)
        out = law.step(ff, Pose(*z0), Pose(x, y, th))
        errs.append(math.hypot(z0[0] - x, z0[1] - y) + abs(wrap_pi(z0[2] - th)))
        est.reset(x, y, th)
        m = Measurement()
        m.w_r, m.w_l = out.w_r, out.w_l
        est.step(m)
        est.step(m)
        x, y, th = est.pose.x, est.pose.y, est.pose.theta
    return errs


def test_kanayama_law_converges_on_a_circle_from_an_offset():
    rad, per = 2.0, 30.0
    w = 2 * math.pi / per

    def zd(t):
        return rad * math.cos(w * t), rad * math.sin(w * t), w * t + math.pi / 2

    errs = _unicycle_closed_loop(replace(P, dw_max=1e9), zd, (2.15, -0.1, math.pi / 2 + 0.2), 3000)
    assert errs[0] > 0.3
    assert max(errs[-500:]) < 1e-3
    # and without the law the offset stays: feedforward only
    errs_ff = _unicycle_closed_loop(replace(P, kx=1e-12, ky=1e-12, kth=1e-12, dw_max=1e9), zd,
                                    (2.15, -0.1, math.pi / 2 + 0.2), 3000)
    assert min(errs_ff[-500:]) > 0.1
