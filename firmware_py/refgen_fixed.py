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
sin and cos come from a quarter-wave table of 2**trig_bits intervals (Q1.30)
with linear interpolation; the design step states its error.
"""
from __future__ import annotations

from .fixed import dequantize, quantize_pose, rshift_round, sat32, wrap_bam
from .params import RefGenQParams
from .signals import Pose, PoseQ, WheelRef, WheelRefQ

QUARTER = 1 << 30  # binary angle of pi/2


def sin_bam(b: int, table: tuple[int, ...], bits: int) -> int:
    """sin of the binary angle b (0 .. 2**32 - 1), Q1.30, table lookup + linear interpolation."""
    quad = b >> 30
    r = b & (QUARTER - 1)
    if quad & 1:
        r = QUARTER - r
    sh = 30 - bits
    idx = r >> sh
    if idx >= (1 << bits):
        v = table[1 << bits]
    else:
        lo = table[idx]
        v = lo + rshift_round((table[idx + 1] - lo) * (r & ((1 << sh) - 1)), sh)
    return -v if quad & 2 else v


def cos_bam(b: int, table: tuple[int, ...], bits: int) -> int:
    return sin_bam((b + QUARTER) & 0xFFFFFFFF, table, bits)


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
        c = cos_bam(p0.theta, q.sin_table, q.trig_bits)
        s = sin_bam(p0.theta, q.sin_table, q.trig_bits)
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
