"""Fixed-point LQR: the float law of `lqr.py` op for op in integers.

    e_w = sat32(w_d - w)                      speed format
    I_d = sat32(rnd(i_per_w * w_d))           current format
    e_i = I_d - I                             current format, exact (int64: no saturation to lose)
    acc = c_ff w_d + K0 e_w,r + K1 e_w,l + K2 e_i,r + K3 e_i,l     int64, frac acc_frac
    u   = clamp(rnd(acc >> acc_shift), -u_max, u_max)             volt format

`rnd` is the Nearest rounding shift of `fixed.py`. The design step proves that
the accumulator cannot overflow int64 for any int32 inputs (|e_i| <= 2^31 + max|I_d|).
"""
from __future__ import annotations

from .fixed import INT32_MAX as HI
from .fixed import INT32_MIN as LO
from .fixed import reset_inputs, reset_outputs, rnd_const
from .params import LqrQParams
from .signals import STATUS_OK, STATUS_SATURATED, MeasurementQ, Voltages, VoltagesQ, WheelRefQ
from .wheels import StateFeedbackQ


class LqrControllerQ(StateFeedbackQ):
    __slots__ = ("q", "out", "out_q", "_m", "_r", "_c")

    def __init__(self, q: LqrQParams) -> None:
        self.q = q
        self.out = Voltages()
        self.out_q = VoltagesQ()
        self._m = MeasurementQ()
        self._r = WheelRefQ()
        # The design's constants as locals of step_q (attribute lookups cost more than the arithmetic
        # in Python); (x + x_r) >> x_sh is rshift_round(x, x_sh), its rounding constant precomputed.
        self._c = (q.c_ff, *q.k, q.i_per_w, q.i_per_w_shift, rnd_const(q.i_per_w_shift), q.acc_shift,
                   rnd_const(q.acc_shift), q.u_max, LO, HI)

    def reset(self) -> None:
        reset_outputs(self.out, self.out_q)
        reset_inputs(self._m, self._r)

    def step_q(self, m: MeasurementQ, r: WheelRefQ) -> VoltagesQ:
        c_ff, k0, k1, k2, k3, k4, k5, k6, k7, ipw, ipw_sh, ipw_r, acc_sh, acc_r, lim, lo, hi = self._c
        w_r, w_l = r.w_r, r.w_l
        # sat32 inline (a call costs more than the test), its bounds as locals (cheaper than globals):
        # x if lo <= x <= hi else (hi if x > 0 else lo)
        e0 = w_r - m.w_r
        e0 = e0 if lo <= e0 <= hi else (hi if e0 > 0 else lo)
        e1 = w_l - m.w_l
        e1 = e1 if lo <= e1 <= hi else (hi if e1 > 0 else lo)
        e2 = (ipw * w_r + ipw_r) >> ipw_sh
        e2 = (e2 if lo <= e2 <= hi else (hi if e2 > 0 else lo)) - m.i_r
        e3 = (ipw * w_l + ipw_r) >> ipw_sh
        e3 = (e3 if lo <= e3 <= hi else (hi if e3 > 0 else lo)) - m.i_l
        u_r = (c_ff * w_r + k0 * e0 + k1 * e1 + k2 * e2 + k3 * e3 + acc_r) >> acc_sh
        u_l = (c_ff * w_l + k4 * e0 + k5 * e1 + k6 * e2 + k7 * e3 + acc_r) >> acc_sh
        status = STATUS_OK
        if u_r > lim:
            u_r = lim
            status = STATUS_SATURATED
        elif u_r < -lim:
            u_r = -lim
            status = STATUS_SATURATED
        if u_l > lim:
            u_l = lim
            status = STATUS_SATURATED
        elif u_l < -lim:
            u_l = -lim
            status = STATUS_SATURATED
        out = self.out_q
        out.v_r = u_r
        out.v_l = u_l
        out.status = status
        return out
