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

from .fixed import INT32_MAX as HI
from .fixed import INT32_MIN as LO
from .fixed import dequantize, quantize_pose, rnd_const
from .params import RefGenQParams
from .signals import Pose, PoseQ, WheelRef, WheelRefQ

QUARTER = 1 << 30  # binary angle of pi/2
HALF_TURN = 1 << 31  # ((d + HALF_TURN) mod 2**32) - HALF_TURN is wrap_bam(d)


def trig_constants(q) -> tuple:
    """The sine's constants of `q` (RefGenQParams or OuterQParams), once: what the C has as macros.

    (table, trig_bits, node shift, half an interval, offset mask, index mask, h, h shift, h rounding,
    third, third shift, third rounding, trig_frac, trig_frac rounding). A rounding constant is
    2**(s - 1) for a shift s > 0, else 0: `(x + rounding) >> s` is `rshift_round(x, s)`.
    """
    bits = q.trig_bits
    sh = 30 - bits
    return (q.sin_table, bits, sh, 1 << (sh - 1), (1 << sh) - 1, (1 << bits) - 1, q.trig_h, q.trig_h_shift,
            rnd_const(q.trig_h_shift), q.trig_third, q.trig_third_shift, rnd_const(q.trig_third_shift), q.trig_frac,
            rnd_const(q.trig_frac))


def sincos_fn(tc: tuple):
    """The function b -> (sin, cos) of the binary angle b (0 .. 2**32 - 1), Q1.30 (c_export sincos_q op for
    op), `tc` from `trig_constants` bound once as its locals (a step then unpacks no constants): the nearest
    node of a quarter-wave table of 2**trig_bits intervals, its sin s0 and cos c0, h = the offset from it in
    rad, then Taylor to third order,
        sin = s0 + h (c0 - h/2 (s0 + h/3 c0)),  cos = c0 - h (s0 + h/2 (c0 - h/3 s0)),
    the halving of h/2 in the product's shift (rnd(h x >> (trig_frac + 1)), one rounding)."""
    t, bits, sh, half, off_mask, j_mask, th, th_sh, th_r, third, third_sh, third_r, f, f_r = tc
    top = 1 << bits
    f2, f2_r = f + 1, rnd_const(f + 1)

    def sincos(b: int) -> tuple[int, int]:
        u = (b + half) & 0xFFFFFFFF
        k = u >> sh  # node 0 .. 4 2**bits - 1
        r = (u & off_mask) - half  # -half <= r < half
        j = k & j_mask
        a = t[j]
        bb = t[top - j]
        quad = k >> bits
        if quad == 0:
            s0, c0 = a, bb
        elif quad == 1:
            s0, c0 = bb, -a
        elif quad == 2:
            s0, c0 = -a, -bb
        else:
            s0, c0 = -bb, a
        h = (r * th + th_r) >> th_sh
        h3 = (h * third + third_r) >> third_sh
        x = s0 + ((h3 * c0 + f_r) >> f)
        x = c0 - ((h * x + f2_r) >> f2)
        sn = s0 + ((h * x + f_r) >> f)
        x = c0 - ((h3 * s0 + f_r) >> f)
        x = s0 + ((h * x + f2_r) >> f2)
        return sn, c0 - ((h * x + f_r) >> f)

    return sincos


def sincos_bam(b: int, tc: tuple) -> tuple[int, int]:
    """(sin, cos) of the binary angle b, Q1.30: `sincos_fn(tc)(b)`."""
    return sincos_fn(tc)(b)


def sin_bam(b: int, q) -> int:
    """sin of the binary angle b, Q1.30 (`sincos_bam`). `q`: RefGenQParams or OuterQParams."""
    return sincos_bam(b, trig_constants(q))[0]


def cos_bam(b: int, q) -> int:
    """cos of the binary angle b, Q1.30 (`sincos_bam`)."""
    return sincos_bam(b, trig_constants(q))[1]


class RefGenQ:
    __slots__ = ("q", "out", "out_q", "_p0", "_p1", "_c", "_sincos")

    def __init__(self, q: RefGenQParams) -> None:
        self.q = q
        # The design's constants as locals of step_q (attribute lookups cost more than the arithmetic
        # in Python): shifts with their rounding constants, (x + x_r) >> x_sh == rshift_round(x, x_sh).
        self._c = (q.d_shift, rnd_const(q.d_shift), q.trig_frac, rnd_const(q.trig_frac), q.a_lin, q.a_lin_shift,
                   rnd_const(q.a_lin_shift), q.a_rot, q.a_rot_shift, rnd_const(q.a_rot_shift), LO, HI)
        self._sincos = sincos_fn(trig_constants(q))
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
        d_sh, d_r, f, f_r, a_lin, lin_sh, lin_r, a_rot, rot_sh, rot_r, lo, hi = self._c
        # sat32 inline (a call costs more than the test), its bounds as locals (cheaper than globals):
        # x if lo <= x <= hi else (hi if x > 0 else lo)
        dx = (p1.x - p0.x + d_r) >> d_sh
        dx = dx if lo <= dx <= hi else (hi if dx > 0 else lo)
        dy = (p1.y - p0.y + d_r) >> d_sh
        dy = dy if lo <= dy <= hi else (hi if dy > 0 else lo)
        s, c = self._sincos(p0.theta)
        disp = (c * dx + s * dy + f_r) >> f
        disp = disp if lo <= disp <= hi else (hi if disp > 0 else lo)
        lin = (a_lin * disp + lin_r) >> lin_sh
        lin = lin if lo <= lin <= hi else (hi if lin > 0 else lo)
        dth = ((p1.theta - p0.theta + HALF_TURN) & 0xFFFFFFFF) - HALF_TURN  # wrap_bam
        rot = (a_rot * dth + rot_r) >> rot_sh
        rot = rot if lo <= rot <= hi else (hi if rot > 0 else lo)
        out = self.out_q
        w = lin + rot
        out.w_r = w if lo <= w <= hi else (hi if w > 0 else lo)
        w = lin - rot
        out.w_l = w if lo <= w <= hi else (hi if w > 0 else lo)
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
