"""Fixed-point PID: the float law of `pid.py` op for op in integers.

Per wheel, with the explicit integrator I (integ format) and derivative-filter
state F (filt format; F tracks kd e):

    e     = sat32(w_d - w)                                 speed
    x     = sat32(rnd(kd * e))                             filt
    dx    = sat32(x - F)                                   filt
    acc   = kp e + (I << integ_lshift) + N dx              int64, frac acc_frac
    u_raw = rnd(acc >> acc_shift)                          int64, volt
          = rnd((kp e + N dx) >> acc_shift) + (I << (integ_lshift - acc_shift))
                                                           when integ_lshift >= acc_shift (exact: I << integ_lshift
                                                           is a multiple of 2^acc_shift), the form computed
    u     = clamp(u_raw, u_min, u_max)
    di    = sat32(rnd(ki Ts * e))                          integ
    I     = sat32(I + di)   unless u was clamped and di pushes further (clamping anti-windup)
    F     = sat32(F + sat32(rnd(N Ts * dx)))

The float form's D = N (kd e - F) and F += Ts D are the same numbers:
F += (N Ts) (kd e - F). The design step proves the int64 accumulator cannot
overflow for any int32 inputs and sizes I and F so that admissible inputs never
saturate them. In C, `I << integ_lshift` is written `(int64_t)I * ((int64_t)1 << integ_lshift)`:
left-shifting a negative value is undefined behaviour there. The C computes u_raw in the same form on a
64-bit host; on a 32-bit core it starts the multiply-accumulates from I << integ_lshift plus the rounding
constant (c_export/src/ddt_pid.c u_raw_of: the same value).
"""
from __future__ import annotations

from .fixed import INT32_MAX as HI
from .fixed import INT32_MIN as LO
from .fixed import rnd_const
from .params import PidQParams
from .wheels import WheelPairQ


class PidWheelQ:
    __slots__ = ("q", "integ", "filt", "saturated", "_c")

    def __init__(self, q: PidQParams) -> None:
        self.q = q
        # The design's constants as locals of step (attribute lookups cost more than the arithmetic in
        # Python); (x + x_r) >> x_sh is rshift_round(x, x_sh), its rounding constant precomputed.
        self._c = (q.kd, q.kd_shift, rnd_const(q.kd_shift), q.kp, q.integ_lshift, q.n, q.acc_shift,
                   rnd_const(q.acc_shift), q.u_max, q.u_min, q.ki_ts, q.ki_ts_shift, rnd_const(q.ki_ts_shift),
                   q.n_ts, q.n_ts_shift, rnd_const(q.n_ts_shift), LO, HI)
        self.integ = 0
        self.filt = 0
        self.saturated = False

    def reset(self) -> None:
        self.integ = 0
        self.filt = 0
        self.saturated = False

    def step(self, e: int) -> int:
        """e: speed error (speed format) -> voltage (volt format)."""
        kd, kd_sh, kd_r, kp, i_lsh, n, acc_sh, acc_r, u_max, u_min, ki_ts, ki_sh, ki_r, n_ts, nts_sh, nts_r, lo, hi = \
            self._c
        integ, filt = self.integ, self.filt
        # sat32 inline (a call costs more than the test), its bounds as locals (cheaper than globals):
        # x if lo <= x <= hi else (hi if x > 0 else lo)
        x = (kd * e + kd_r) >> kd_sh
        x = x if lo <= x <= hi else (hi if x > 0 else lo)
        dx = x - filt
        dx = dx if lo <= dx <= hi else (hi if dx > 0 else lo)
        if i_lsh >= acc_sh:
            u_raw = ((kp * e + n * dx + acc_r) >> acc_sh) + (integ << (i_lsh - acc_sh))
        else:
            u_raw = (kp * e + (integ << i_lsh) + n * dx + acc_r) >> acc_sh
        u = u_max if u_raw > u_max else (u_min if u_raw < u_min else u_raw)
        sat = u != u_raw
        self.saturated = sat
        di = (ki_ts * e + ki_r) >> ki_sh
        di = di if lo <= di <= hi else (hi if di > 0 else lo)
        if not (sat and ((di > 0 and u_raw > 0) or (di < 0 and u_raw < 0))):
            x = integ + di
            self.integ = x if lo <= x <= hi else (hi if x > 0 else lo)
        x = (n_ts * dx + nts_r) >> nts_sh
        x = filt + (x if lo <= x <= hi else (hi if x > 0 else lo))
        self.filt = x if lo <= x <= hi else (hi if x > 0 else lo)
        return u


class PidControllerQ(WheelPairQ):
    __slots__ = ()

    def __init__(self, q: PidQParams) -> None:
        super().__init__(q, PidWheelQ(q), PidWheelQ(q))
