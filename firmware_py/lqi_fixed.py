"""Fixed-point LQI: the float law of `lqi.py` op for op in integers.

    e_w = sat32(w_d - w)                      speed format
    I_d = sat32(rnd(i_per_w * w_d))           current format
    e_i = I_d - I                             current format, exact (int64: no saturation to lose)
    acc = c_ff w_d + K0 e_w,r + K1 e_w,l + K2 e_i,r + K3 e_i,l + K4 s_r + K5 s_l   int64, frac acc_frac
    u   = clamp(rnd(acc >> acc_shift), -u_max, u_max)                           volt format
    ds  = rnd(ts * e_w >> ts_shift)                                             int64, integ format
    s   = clamp(s + ds, -s_max, s_max)   unless output i is clamped (sat = +-1) and
                                         sat * K_s * ds > 0 (a sign test: the integral would push further)

`rnd` is the Nearest rounding shift of `fixed.py`. `ds` and `s + ds` stay in int64 (an
admissible Ts e can exceed the integ format: narrowing it first would change the clamp),
and the sum saturates to +-s_max, so the state is always inside its format; the float
version's "store only if finite" has no integer counterpart. The design step proves that
neither the accumulator nor the integral update can overflow int64 for any int32 inputs
and any int32 state (|e_i| <= 2^31 + max|I_d|).
"""
from __future__ import annotations

from .fixed import reset_inputs, reset_outputs, rshift_round, sat32
from .params import LqiQParams
from .signals import STATUS_OK, STATUS_SATURATED, MeasurementQ, Voltages, VoltagesQ, WheelRefQ
from .wheels import StateFeedbackQ


def holds(sat: int, k: int, ds: int) -> bool:
    """Clamping anti-windup in integers: sat * k * ds > 0 (sat in {-1, 0, 1}), by signs only."""
    if sat == 0 or k == 0 or ds == 0:
        return False
    return (sat > 0) == ((k > 0) == (ds > 0))


class LqiControllerQ(StateFeedbackQ):
    __slots__ = ("q", "out", "out_q", "s_r", "s_l", "_m", "_r")

    def __init__(self, q: LqiQParams) -> None:
        self.q = q
        self.out = Voltages()
        self.out_q = VoltagesQ()
        self.s_r = 0
        self.s_l = 0
        self._m = MeasurementQ()
        self._r = WheelRefQ()

    def reset(self) -> None:
        self.s_r = 0
        self.s_l = 0
        reset_outputs(self.out, self.out_q)
        reset_inputs(self._m, self._r)

    def step_q(self, m: MeasurementQ, r: WheelRefQ) -> VoltagesQ:
        q = self.q
        k = q.k
        e0 = sat32(r.w_r - m.w_r)
        e1 = sat32(r.w_l - m.w_l)
        e2 = sat32(rshift_round(q.i_per_w * r.w_r, q.i_per_w_shift)) - m.i_r
        e3 = sat32(rshift_round(q.i_per_w * r.w_l, q.i_per_w_shift)) - m.i_l
        s_r = self.s_r
        s_l = self.s_l
        acc_r = q.c_ff * r.w_r + k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3 + k[4] * s_r + k[5] * s_l
        acc_l = q.c_ff * r.w_l + k[6] * e0 + k[7] * e1 + k[8] * e2 + k[9] * e3 + k[10] * s_r + k[11] * s_l
        u_r = rshift_round(acc_r, q.acc_shift)
        u_l = rshift_round(acc_l, q.acc_shift)
        lim = q.u_max
        sat_r = 0
        sat_l = 0
        if u_r > lim:
            u_r = lim
            sat_r = 1
        elif u_r < -lim:
            u_r = -lim
            sat_r = -1
        if u_l > lim:
            u_l = lim
            sat_l = 1
        elif u_l < -lim:
            u_l = -lim
            sat_l = -1
        ds_r = rshift_round(q.ts * e0, q.ts_shift)
        ds_l = rshift_round(q.ts * e1, q.ts_shift)
        s_lim = q.s_max
        if not holds(sat_r, k[4], ds_r):
            s = s_r + ds_r
            self.s_r = s_lim if s > s_lim else (-s_lim if s < -s_lim else s)
        if not holds(sat_l, k[11], ds_l):
            s = s_l + ds_l
            self.s_l = s_lim if s > s_lim else (-s_lim if s < -s_lim else s)
        out = self.out_q
        out.v_r = u_r
        out.v_l = u_l
        out.status = STATUS_SATURATED if (sat_r or sat_l) else STATUS_OK
        return out
