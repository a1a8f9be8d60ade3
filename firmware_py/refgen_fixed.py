"""Fixed-point reference generator: `refgen.py` in integers, with a sine table.

    dx  = sat32(rnd(x(k+1) - x(k) >> d_shift)), dy likewise         s format (positions: int64,
                                                                   |x| <= 2**61, so no overflow)
    s   = sat32(rnd(cos(th) dx + sin(th) dy >> 30))                s format (int64 accumulator)
    lin = sat32(rnd(a_lin s)),  a_lin = 1 / (r Ts)                 speed format
    dth = th(k+1) - th(k) modulo 2**32, as int32                   binary angle
    rot = sat32(rnd(a_rot dth)), a_rot = d / (2 r Ts) per BAM unit speed format
    w_r = sat32(lin + rot),  w_l = sat32(lin - rot)

Angles are 32-bit binary angles (2**32 = 2 pi): the modular difference is the
heading change for |dth| < pi, whatever the unwrapped input angles were.
sin and cos come from a quarter-wave table of 2**trig_bits intervals (Q1.30):
the nearest node, then a third-order Taylor step (the table gives the node's sin
and cos both); the design step states its error.
"""
from __future__ import annotations

from .fixed import dequantize, quantize_pose, rshift_round, sat32, wrap_bam
from .params import RefGenQParams
from .signals import Pose, PoseQ, WheelRef, WheelRefQ

QUARTER = 1 << 30  # binary angle of pi/2


def _node(b: int, q) -> tuple[int, int, int]:
    """The nearest table node of b on the whole circle: (sin, cos at the node, offset r in BAM units)."""
    bits = q.trig_bits
    sh = 30 - bits
    half = 1 << (sh - 1)
    u = (b + half) & 0xFFFFFFFF
    k = u >> sh  # node 0 .. 4 2**bits - 1
    r = (u & ((1 << sh) - 1)) - half  # -half <= r < half
    j = k & ((1 << bits) - 1)
    quad = k >> bits
    t = q.sin_table
    a = t[j]
    c = t[(1 << bits) - j]
    if quad == 0:
        return a, c, r
    if quad == 1:
        return c, -a, r
    if quad == 2:
        return -a, -c, r
    return -c, a, r


def sin_bam(b: int, q) -> int:
    """sin of the binary angle b (0 .. 2**32 - 1), Q1.30: the nearest node of a quarter-wave
    table of 2**trig_bits intervals, then Taylor to third order in h = the offset in rad:
    sin = s0 + h (c0 - h/2 (s0 + h/3 c0)). `q`: RefGenQParams or OuterQParams."""
    s0, c0, r = _node(b, q)
    f = q.trig_frac
    h = rshift_round(r * q.trig_h, q.trig_h_shift)
    h2 = rshift_round(h, 1)
    h3 = rshift_round(h * q.trig_third, q.trig_third_shift)
    t = s0 + rshift_round(h3 * c0, f)
    t = c0 - rshift_round(h2 * t, f)
    return s0 + rshift_round(h * t, f)


def cos_bam(b: int, q) -> int:
    """cos of the binary angle b, Q1.30: cos = c0 - h (s0 + h/2 (c0 - h/3 s0)) (as sin_bam)."""
    s0, c0, r = _node(b, q)
    f = q.trig_frac
    h = rshift_round(r * q.trig_h, q.trig_h_shift)
    h2 = rshift_round(h, 1)
    h3 = rshift_round(h * q.trig_third, q.trig_third_shift)
    t = c0 - rshift_round(h3 * s0, f)
    t = s0 + rshift_round(h2 * t, f)
    return c0 - rshift_round(h * t, f)


class RefGenQ:
    __slots__ = ("q", "out", "out_q", "_p0", "_p1")

    def __init__(self, q: RefGenQParams) -> None:
        self.q = q
        self.out = WheelRef()
        self.out_q = WheelRefQ()
        self._p0 = PoseQ()
        self._p1 = PoseQ()

    def reset(self) -> None:
        self.out.w_r = 0.0
        self.out.w_l = 0.0
        self.out_q.w_r = 0
        self.out_q.w_l = 0
        for p in (self._p0, self._p1):
            p.x = 0
            p.y = 0
            p.theta = 0

    def step_q(self, p0: PoseQ, p1: PoseQ) -> WheelRefQ:
        q = self.q
        dx = sat32(rshift_round(p1.x - p0.x, q.d_shift))
        dy = sat32(rshift_round(p1.y - p0.y, q.d_shift))
        c = cos_bam(p0.theta, q)
        s = sin_bam(p0.theta, q)
        disp = sat32(rshift_round(c * dx + s * dy, q.trig_frac))
        lin = sat32(rshift_round(q.a_lin * disp, q.a_lin_shift))
        rot = sat32(rshift_round(q.a_rot * wrap_bam(p1.theta - p0.theta), q.a_rot_shift))
        out = self.out_q
        out.w_r = sat32(lin + rot)
        out.w_l = sat32(lin - rot)
        return out

    def step(self, zd_now: Pose, zd_next: Pose) -> WheelRef:
        q = self.q
        p0, p1 = self._p0, self._p1
        quantize_pose(p0, zd_now.x, zd_now.y, zd_now.theta, q.pos_frac)
        quantize_pose(p1, zd_next.x, zd_next.y, zd_next.theta, q.pos_frac)
        oq = self.step_q(p0, p1)
        self.out.w_r = dequantize(oq.w_r, q.speed_frac)
        self.out.w_l = dequantize(oq.w_l, q.speed_frac)
        return self.out
