"""Fixed-point outer loop: `outer.py` in integers (docs/fixed_point.md, "Outer loop").

Pose estimator, per period (sums of the last two wheel-speed samples, int64):

    sum4 = w_r' + w_r + w_l' + w_l,   diff4 = w_r' + w_r - w_l' - w_l      speed format
    ds   = sat32(rnd(k_ds sum4))                                          ds format   (r Ts / 4)
    dth  = clamp(rnd(k_th diff4), +-dth_max)                              binary angle (r Ts / 2d)
    g    = rnd(dth^2 >> g_shift),  h2 = sat32(rnd(k_h2 g))                h^2, h = dth / 2
    sinc = 1 - rnd(c6 rnd(h2 (1 - rnd(c20 h2)) >> 30))                    Q1.30, the float's series
    ch   = rnd(ds sinc >> 30),  c = th + rnd(dth >> 1)
    x   += rnd(ch cos(c) >> inc_shift),  y += rnd(ch sin(c) >> inc_shift)  int64, clamped to +-POS_LIMIT
    th  += dth                                                            modulo 2^32

The clamp of |dth| (0.2 rad a period: 80 rad/s of wheel-speed difference) keeps the sinc
series accurate, so the float's sin(h)/h branch and its division disappear. External fix
(x_f, y_f, th_f), if the estimator is 'external' and a fix came: the first is adopted, later
ones blend, x += rnd(l_xy (x_f - x) >> 30) (exact for 62-bit differences, `mul_q30_pos`),
th += rnd(l_th wrap(th_f - th) >> 30).

Tracking law, in wheel-speed units (u = v / r, q = (d / 2r) omega, w_r,l = u +- q):

    su = ff.w_r + ff.w_l,  u_d = rnd(su >> 1),  q_d = sat32(rnd((ff.w_r - ff.w_l) >> 1))
    dx = sat32(rnd((x_d - x) >> e_shift)), dy likewise                     e format [m]
    e_x = sat32(rnd(cos th dx + sin th dy >> 30)),  e_y = sat32(rnd(cos th dy - sin th dx >> 30))
    e_th = wrap(th_d - th)                                                binary angle
    du = clamp(rnd(kx e_x), +-du_max)                                     kx / r, dv_max / r
    p  = sat32(rnd(u_d e_y >> p_shift))                                   u_d e_y
    dq = clamp(rnd(ky p) + rnd(kth sin e_th), +-dq_max)                   d ky / 2, kth d / 2r
    t_r,l = sat32(rnd(su cos e_th >> 31) + du +- (q_d + dq))
    d_r,l = t_r,l - out_r,l;  big = max |d|;  if big > dw_max:
        s = div_nearest(dw_max << 30, big);  d_r,l = rnd(d_r,l s >> 30)   one division
    out_r,l = sat32(out_r,l + d_r,l)

`p` saturates only where |d ky / 2 p| is at least twice dq_max plus the largest heading
term, so the turn clamp decides alone there and the result equals the float's clamped value.
`step` quantizes at the boundary (speeds, `quantize_pos`, `angle_to_bam`; a fix that is not
finite counts as no fix) and dequantizes the outputs; `step_q` is all integer.
"""
from __future__ import annotations

from math import isfinite

from .fixed import POS_LIMIT, bam_to_angle, dequantize, div_nearest, quantize, quantize_pose, rshift_round, \
    sat32, wrap_bam
from .params import ESTIMATOR_EXTERNAL, OuterQParams
from .refgen_fixed import sincos_fn, trig_constants
from .signals import Measurement, MeasurementQ, Pose, PoseQ, WheelRef, WheelRefQ

MASK32 = 0xFFFFFFFF
Q30_LO = (1 << 30) - 1


def clamp_pos(x: int) -> int:
    if x > POS_LIMIT:
        return POS_LIMIT
    if x < -POS_LIMIT:
        return -POS_LIMIT
    return x


def mul_q30_pos(c: int, d: int) -> int:
    """rnd(c d >> 30) for 0 <= c <= 2^30 and |d| <= 2^62 without a 128-bit product:
    d = hi 2^30 + lo (0 <= lo < 2^30), so c d / 2^30 = c hi + c lo / 2^30 and only the
    second part is rounded (exact: c hi is an integer). |c hi| <= 2^62, c lo < 2^60."""
    hi = d >> 30
    lo = d & Q30_LO
    return c * hi + rshift_round(c * lo, 30)


class PoseEstimatorQ:
    """Fixed-point odometry (+ external fix). `estimator` overrides the designed option."""

    __slots__ = ("q", "external", "pose", "pose_q", "primed", "has_fix", "_w_r_prev", "_w_l_prev", "_m", "_fix",
                 "_sincos")

    def __init__(self, q: OuterQParams, estimator: int | None = None) -> None:
        self.q = q
        self._sincos = sincos_fn(trig_constants(q))  # the shared sine table's (sin, cos), its constants bound once
        self.external = (q.estimator if estimator is None else estimator) == ESTIMATOR_EXTERNAL
        self.pose = Pose()
        self.pose_q = PoseQ()
        self._m = MeasurementQ()
        self._fix = PoseQ()
        self.reset()

    def reset(self, x: float = 0.0, y: float = 0.0, theta: float = 0.0) -> None:
        """Start from pose (x, y, theta), quantized; the first external fix, if any, replaces it."""
        self.reset_q(quantize_pose(self.pose_q, x, y, theta, self.q.pos_frac))

    def reset_q(self, start: PoseQ | None = None) -> None:
        p = self.pose_q
        if start is None:
            p.x = p.y = p.theta = 0
        elif start is not p:
            p.x, p.y, p.theta = start.x, start.y, start.theta
        self.primed = False
        self.has_fix = False
        self._w_r_prev = 0
        self._w_l_prev = 0
        m, f = self._m, self._fix  # the boundary's records too: a reset leaves nothing of the last run
        m.w_r = m.w_l = m.i_r = m.i_l = 0
        f.x = f.y = f.theta = 0
        self._out()

    def _out(self) -> None:
        p, f = self.pose_q, self.q.pos_frac
        self.pose.set(dequantize(p.x, f), dequantize(p.y, f), bam_to_angle(p.theta))

    def step_q(self, m: MeasurementQ, fix: PoseQ | None) -> PoseQ:
        """One period: m.w_r, m.w_l (speed format); `fix`: an external pose fix or None."""
        q = self.q
        p = self.pose_q
        if self.primed:
            sr = self._w_r_prev + m.w_r
            sl = self._w_l_prev + m.w_l
            ds = sat32(rshift_round(q.k_ds * (sr + sl), q.k_ds_shift))
            dth = rshift_round(q.k_th * (sr - sl), q.k_th_shift)
            if dth > q.dth_max:
                dth = q.dth_max
            elif dth < -q.dth_max:
                dth = -q.dth_max
            g = rshift_round(dth * dth, q.g_shift)
            h2 = sat32(rshift_round(q.k_h2 * g, q.k_h2_shift))
            inner = (1 << 30) - rshift_round(q.c20 * h2, q.c20_shift)
            t = rshift_round(h2 * inner, 30)
            sinc = (1 << 30) - rshift_round(q.c6 * t, q.c6_shift)
            ch = rshift_round(ds * sinc, 30)
            c = (p.theta + rshift_round(dth, 1)) & MASK32
            sin_c, cos_c = self._sincos(c)
            p.x = clamp_pos(p.x + rshift_round(ch * cos_c, q.inc_shift))
            p.y = clamp_pos(p.y + rshift_round(ch * sin_c, q.inc_shift))
            p.theta = (p.theta + dth) & MASK32
        self._w_r_prev = m.w_r
        self._w_l_prev = m.w_l
        self.primed = True
        if self.external and fix is not None:
            if self.has_fix:
                p.x = clamp_pos(p.x + mul_q30_pos(q.l_xy, fix.x - p.x))
                p.y = clamp_pos(p.y + mul_q30_pos(q.l_xy, fix.y - p.y))
                p.theta = (p.theta + rshift_round(q.l_th * wrap_bam(fix.theta - p.theta), q.l_frac)) & MASK32
            else:
                p.x, p.y, p.theta = fix.x, fix.y, fix.theta
                self.has_fix = True
        return p

    def step(self, m: Measurement) -> Pose:
        q = self.q
        mq = self._m
        mq.w_r = quantize(m.w_r, q.speed_frac)
        mq.w_l = quantize(m.w_l, q.speed_frac)
        fix = None
        if m.has_pose and isfinite(m.x) and isfinite(m.y) and isfinite(m.theta):
            fix = quantize_pose(self._fix, m.x, m.y, m.theta, q.pos_frac)
        self.step_q(mq, fix)
        self._out()
        return self.pose


class PoseLawQ:
    """Fixed-point Kanayama-type law with clamps and the slew limit."""

    __slots__ = ("q", "out", "out_q", "e_x", "e_y", "e_th", "limited", "fault", "_ff", "_zd", "_est", "_sincos")

    def __init__(self, q: OuterQParams) -> None:
        self.q = q
        self._sincos = sincos_fn(trig_constants(q))
        self.out = WheelRef()
        self.out_q = WheelRefQ()
        self._ff = WheelRefQ()
        self._zd = PoseQ()
        self._est = PoseQ()
        self.reset()

    def reset(self) -> None:
        self.out.w_r = 0.0
        self.out.w_l = 0.0
        self.out_q.w_r = 0
        self.out_q.w_l = 0
        self.e_x = 0  # e format
        self.e_y = 0
        self.e_th = 0  # binary angle, signed
        self.limited = False
        self.fault = False  # never set: integer arithmetic has no non-finite values (API parity)
        self._ff.w_r = self._ff.w_l = 0
        for p in (self._zd, self._est):
            p.x = p.y = p.theta = 0

    def step_q(self, ff: WheelRefQ, zd: PoseQ, est: PoseQ) -> WheelRefQ:
        q = self.q
        su = ff.w_r + ff.w_l
        u_d = rshift_round(su, 1)
        q_d = sat32(rshift_round(ff.w_r - ff.w_l, 1))
        s, c = self._sincos(est.theta)
        dx = sat32(rshift_round(zd.x - est.x, q.e_shift))
        dy = sat32(rshift_round(zd.y - est.y, q.e_shift))
        e_x = sat32(rshift_round(c * dx + s * dy, q.trig_frac))
        e_y = sat32(rshift_round(c * dy - s * dx, q.trig_frac))
        e_th = wrap_bam(zd.theta - est.theta)
        self.e_x, self.e_y, self.e_th = e_x, e_y, e_th
        sin_e, cos_e = self._sincos(e_th & MASK32)
        limited = False
        du = rshift_round(q.kx * e_x, q.kx_shift)
        if du > q.du_max:
            du = q.du_max
            limited = True
        elif du < -q.du_max:
            du = -q.du_max
            limited = True
        p = sat32(rshift_round(u_d * e_y, q.p_shift))
        dq = rshift_round(q.ky * p, q.ky_shift) + rshift_round(q.kth * sin_e, q.kth_shift)
        if dq > q.dq_max:
            dq = q.dq_max
            limited = True
        elif dq < -q.dq_max:
            dq = -q.dq_max
            limited = True
        u = rshift_round(su * cos_e, q.trig_frac + 1) + du
        out = self.out_q
        d_r = sat32(u + q_d + dq) - out.w_r
        d_l = sat32(u - q_d - dq) - out.w_l
        a_r = d_r if d_r >= 0 else -d_r
        a_l = d_l if d_l >= 0 else -d_l
        big = a_r if a_r > a_l else a_l
        if big > q.dw_max:
            sc = div_nearest(q.dw_max << q.scale_frac, big)
            d_r = rshift_round(d_r * sc, q.scale_frac)
            d_l = rshift_round(d_l * sc, q.scale_frac)
            limited = True
        self.limited = limited
        out.w_r = sat32(out.w_r + d_r)
        out.w_l = sat32(out.w_l + d_l)
        return out

    def step(self, ff: WheelRef, zd: Pose, est: Pose | PoseQ) -> WheelRef:
        """`est`: a float pose (quantized here) or the fixed estimator's `pose_q` (used as is)."""
        q = self.q
        fq, zq = self._ff, self._zd
        fq.w_r = quantize(ff.w_r, q.speed_frac)
        fq.w_l = quantize(ff.w_l, q.speed_frac)
        quantize_pose(zq, zd.x, zd.y, zd.theta, q.pos_frac)
        eq = est if type(est) is PoseQ else quantize_pose(self._est, est.x, est.y, est.theta, q.pos_frac)
        oq = self.step_q(fq, zq, eq)
        self.out.w_r = dequantize(oq.w_r, q.speed_frac)
        self.out.w_l = dequantize(oq.w_l, q.speed_frac)
        return self.out
