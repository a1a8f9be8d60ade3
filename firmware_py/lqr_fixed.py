"""Fixed-point LQR: the float law of `lqr.py` op for op in integers.

    e_w = sat32(w_d - w)                      speed format
    I_d = sat32(rnd(i_per_w * w_d))           current format
    e_i = sat32(I_d - I)                      current format
    acc = c_ff w_d + K0 e_w,r + K1 e_w,l + K2 e_i,r + K3 e_i,l     int64, frac acc_frac
    u   = clamp(rnd(acc >> acc_shift), -u_max, u_max)             volt format

`rnd` is the Nearest rounding shift of `fixed.py`. The design step proves that
the accumulator cannot overflow int64 for any int32 inputs.
"""
from __future__ import annotations

from .fixed import reset_inputs, reset_outputs, rshift_round, sat32
from .params import LqrQParams
from .signals import STATUS_OK, STATUS_SATURATED, MeasurementQ, Voltages, VoltagesQ, WheelRefQ
from .wheels import StateFeedbackQ


class LqrControllerQ(StateFeedbackQ):
    __slots__ = ("q", "out", "out_q", "_m", "_r")

    def __init__(self, q: LqrQParams) -> None:
        self.q = q
        self.out = Voltages()
        self.out_q = VoltagesQ()
        self._m = MeasurementQ()
        self._r = WheelRefQ()

    def reset(self) -> None:
        reset_outputs(self.out, self.out_q)
        reset_inputs(self._m, self._r)

    def step_q(self, m: MeasurementQ, r: WheelRefQ) -> VoltagesQ:
        q = self.q
        k = q.k
        e0 = sat32(r.w_r - m.w_r)
        e1 = sat32(r.w_l - m.w_l)
        e2 = sat32(sat32(rshift_round(q.i_per_w * r.w_r, q.i_per_w_shift)) - m.i_r)
        e3 = sat32(sat32(rshift_round(q.i_per_w * r.w_l, q.i_per_w_shift)) - m.i_l)
        acc_r = q.c_ff * r.w_r + k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3
        acc_l = q.c_ff * r.w_l + k[4] * e0 + k[5] * e1 + k[6] * e2 + k[7] * e3
        u_r = rshift_round(acc_r, q.acc_shift)
        u_l = rshift_round(acc_l, q.acc_shift)
        lim = q.u_max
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
