"""Pose-tracking outer loop (SPEC section 4): pose estimate plus a Kanayama-type law.

The paper's scheme feeds the wheel-speed controller a feedforward reference
only, so a pose error, once made, stays. Here, each period:

1. `PoseEstimator` dead-reckons the pose from the measured wheel speeds
   (trapezoid of the last two samples, integrated along the exact circular
   arc), and with the 'external' option pulls it towards an external pose
   fix with constant gains (a steady-state Kalman filter, gains designed offline).
2. `PoseLaw` turns the desired pose, the reference generator's feedforward
   wheel speeds and the estimate into corrected wheel-speed references, a
   Kanayama-type law (Kanayama et al. 1990) on robot-frame errors:

       e_x = cos th (x_d - x) + sin th (y_d - y)
       e_y = -sin th (x_d - x) + cos th (y_d - y)       e_th = wrap(th_d - th)
       v = v_d cos e_th + sat(kx e_x)
       omega = omega_d + sat(v_d ky e_y + kth sin e_th)
       w_r,l = slew((v +- d omega / 2) / r)

   The slew limit (dw_max per period on the larger wheel change, both wheels
   scaled by the same factor so the commanded curvature is kept) bounds the
   wheel acceleration: the start from rest, where the path already moves,
   and any large correction ask for no more torque than that.

   Kanayama scales the heading term by v_d as well; here it is not, so the
   heading loop keeps its bandwidth on slow paths (the 8-shape runs at ~0.1 m/s).
   Kanayama's Lyapunov function V = (e_x^2 + e_y^2)/2 + (1 - cos e_th)/ky still
   gives dV/dt = -kx e_x^2 - (kth/ky) sin^2 e_th <= 0 (docs/beyond.md).

Only + - * /, comparisons, sin/cos and fmod (for the angle wrap) are used, so
a fixed-point and a C version can follow op for op. Angles are kept wrapped to
(-pi, pi]. Non-finite inputs never poison the state: an odometry increment or
a fix that is not finite is skipped, a non-finite correction falls back to the
feedforward and sets `fault`.
"""
from __future__ import annotations

from math import cos, fmod, isfinite, pi, sin

from .params import ESTIMATOR_EXTERNAL, OuterParams
from .signals import Measurement, Pose, WheelRef

TWO_PI = 2.0 * pi

# sin(h)/h by its series below this |h| (error <= h^6/5040 < 2e-10 there).
_SINC_SERIES_LIMIT = 0.1


def wrap_pi(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    w = fmod(a + pi, TWO_PI)
    if w <= 0.0:
        w += TWO_PI
    return w - pi


def sinc(h: float) -> float:
    """sin(h) / h, with sinc(0) = 1."""
    h2 = h * h
    if h2 < _SINC_SERIES_LIMIT * _SINC_SERIES_LIMIT:
        return 1.0 - h2 * (1.0 / 6.0) * (1.0 - h2 * (1.0 / 20.0))
    return sin(h) / h


class PoseEstimator:
    """Odometry from measured wheel speeds, optionally corrected by external pose fixes.

    The estimate at sample k uses the measurements up to k: the increment over
    [k-1, k] from the mean of the two wheel-speed samples, exact for constant
    wheel speeds.
    """

    __slots__ = ("p", "pose", "primed", "has_fix", "_w_r_prev", "_w_l_prev", "_k_lin", "_k_rot")

    def __init__(self, p: OuterParams) -> None:
        self.p = p
        self.pose = Pose()
        # Per period: ds = k_lin (w_r + w_l), dth = k_rot (w_r - w_l), on the mean speeds.
        self._k_lin = 0.5 * p.r * p.ts
        self._k_rot = p.r * p.ts / p.d
        self.reset()

    @property
    def external(self) -> bool:
        """Whether external pose fixes are used (as `PoseEstimatorQ.external`)."""
        return self.p.estimator == ESTIMATOR_EXTERNAL

    def reset(self, x: float = 0.0, y: float = 0.0, theta: float = 0.0) -> None:
        """Start from pose (x, y, theta); the first external fix, if any, replaces it."""
        self.pose.set(x, y, wrap_pi(theta))
        self.primed = False  # no wheel-speed sample seen yet
        self.has_fix = False  # no external fix used yet
        self._w_r_prev = 0.0
        self._w_l_prev = 0.0

    def step(self, m: Measurement) -> Pose:
        p = self.p
        pose = self.pose
        if self.primed:
            w_r = 0.5 * (self._w_r_prev + m.w_r)
            w_l = 0.5 * (self._w_l_prev + m.w_l)
            ds = self._k_lin * (w_r + w_l)
            dth = self._k_rot * (w_r - w_l)
            if isfinite(ds) and isfinite(dth):
                h = 0.5 * dth
                ch = ds * sinc(h)
                c = pose.theta + h
                pose.x += ch * cos(c)
                pose.y += ch * sin(c)
                pose.theta = wrap_pi(pose.theta + dth)
        if isfinite(m.w_r) and isfinite(m.w_l):
            self._w_r_prev = m.w_r
            self._w_l_prev = m.w_l
            self.primed = True
        if p.estimator == ESTIMATOR_EXTERNAL and m.has_pose and isfinite(m.x) and isfinite(m.y) \
                and isfinite(m.theta):
            if self.has_fix:
                pose.x += p.l_xy * (m.x - pose.x)
                pose.y += p.l_xy * (m.y - pose.y)
                pose.theta = wrap_pi(pose.theta + p.l_th * wrap_pi(m.theta - pose.theta))
            else:
                pose.set(m.x, m.y, wrap_pi(m.theta))
                self.has_fix = True
        return pose


class PoseLaw:
    """Kanayama-type tracking law: feedforward wheel speeds + pose error -> wheel-speed reference."""

    __slots__ = ("p", "out", "e_x", "e_y", "e_th", "limited", "fault", "_inv_r", "_half_d", "_half_r",
                 "_r_d")

    def __init__(self, p: OuterParams) -> None:
        self.p = p
        self.out = WheelRef()
        self._inv_r = 1.0 / p.r
        self._half_d = 0.5 * p.d
        self._half_r = 0.5 * p.r
        self._r_d = p.r / p.d
        self.reset()

    def reset(self) -> None:
        self.out.w_r = 0.0
        self.out.w_l = 0.0
        self.e_x = 0.0
        self.e_y = 0.0
        self.e_th = 0.0
        self.limited = False  # a correction was clamped this step
        self.fault = False  # a correction was not finite: feedforward only this step

    def step(self, ff: WheelRef, zd: Pose, est: Pose) -> WheelRef:
        p = self.p
        v_d = self._half_r * (ff.w_r + ff.w_l)
        om_d = self._r_d * (ff.w_r - ff.w_l)
        c = cos(est.theta)
        s = sin(est.theta)
        dx = zd.x - est.x
        dy = zd.y - est.y
        e_x = c * dx + s * dy
        e_y = c * dy - s * dx
        e_th = wrap_pi(zd.theta - est.theta)
        self.e_x = e_x
        self.e_y = e_y
        self.e_th = e_th
        cos_e = cos(e_th)
        dv = p.kx * e_x
        dom = v_d * p.ky * e_y + p.kth * sin(e_th)
        limited = False
        if dv > p.dv_max:
            dv = p.dv_max
            limited = True
        elif dv < -p.dv_max:
            dv = -p.dv_max
            limited = True
        if dom > p.domega_max:
            dom = p.domega_max
            limited = True
        elif dom < -p.domega_max:
            dom = -p.domega_max
            limited = True
        v = v_d * cos_e + dv
        om = om_d + dom
        self.fault = not (isfinite(v) and isfinite(om))
        if self.fault:
            v = v_d
            om = om_d
        out = self.out
        # Slew limit on both wheels with one factor, so the reference keeps its curvature while it ramps.
        d_r = (v + self._half_d * om) * self._inv_r - out.w_r
        d_l = (v - self._half_d * om) * self._inv_r - out.w_l
        a_r = d_r if d_r >= 0.0 else -d_r
        a_l = d_l if d_l >= 0.0 else -d_l
        big = a_r if a_r > a_l else a_l
        if big > p.dw_max:
            scale = p.dw_max / big
            d_r *= scale
            d_l *= scale
            limited = True
        self.limited = limited
        out.w_r += d_r
        out.w_l += d_l
        return out
