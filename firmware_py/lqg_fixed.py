"""Fixed-point LQG (lqg, lqgi): the float law of `lqg.py` op for op in integers.

Per wheel, the estimator state w^ (speed format), I^ (current format), tau^ (torque format) and
the voltage applied last period u (volt format, this controller's own clamped output):

    x_j = sat32(rnd((E_j0 w^ + E_j1 I^ + E_j2 tau^ + E_j3 u + E_j4 w_meas + E_j5 I_meas) >> est_shift_j))

one int64 accumulator per state row j (the affine map F, g, M of the float filter), all three
rows from the old state. Then the law:

    e_w = sat32(w_d - w^)                                     speed format
    I_d = sat32(rnd((i_per_w w_d + i_per_tau tau^) >> id_shift))   current format
    e_i = sat32(I_d - I^)
    acc = c_ff w_d + c_tau tau^ + K [e_w,r, e_w,l, e_i,r, e_i,l (, s_r, s_l)]     int64
    u   = clamp(rnd(acc >> acc_shift), -u_max, u_max)
    (lqgi) ds = rnd(ts e_w >> ts_shift);  s = clamp(s + ds, +-s_max) unless the anti-windup holds it

`rnd` is the Nearest rounding shift of `fixed.py`; the design step (codegen.scaling.design_lqg)
proves that no accumulator can overflow int64 for any int32 inputs and any int32 state.
"""
from __future__ import annotations

from .fixed import reset_inputs, reset_outputs, rshift_round, sat32
from .lqi_fixed import holds
from .params import LqgQParams
from .signals import STATUS_OK, STATUS_SATURATED, MeasurementQ, Voltages, VoltagesQ, WheelRefQ
from .wheels import StateFeedbackQ


class LqgControllerQ(StateFeedbackQ):
    __slots__ = ("q", "out", "out_q", "w_r", "i_r", "t_r", "w_l", "i_l", "t_l", "s_r", "s_l", "_m", "_r")

    def __init__(self, q: LqgQParams) -> None:
        self.q = q
        self.out = Voltages()
        self.out_q = VoltagesQ()
        self._m = MeasurementQ()
        self._r = WheelRefQ()
        LqgControllerQ.reset(self)  # not a subclass's reset (the C binding's needs its own setup first)

    def reset(self) -> None:
        self.w_r = self.i_r = self.t_r = 0
        self.w_l = self.i_l = self.t_l = 0
        self.s_r = self.s_l = 0
        reset_outputs(self.out, self.out_q)
        reset_inputs(self._m, self._r)

    def _estimate(self, m: MeasurementQ) -> None:
        q = self.q
        c, sh = q.est, q.est_shift
        u, w, i, t, yw, yi = self.out_q.v_r, self.w_r, self.i_r, self.t_r, m.w_r, m.i_r
        self.w_r = sat32(rshift_round(c[0] * w + c[1] * i + c[2] * t + c[3] * u + c[4] * yw + c[5] * yi, sh[0]))
        self.i_r = sat32(rshift_round(c[6] * w + c[7] * i + c[8] * t + c[9] * u + c[10] * yw + c[11] * yi, sh[1]))
        self.t_r = sat32(rshift_round(c[12] * w + c[13] * i + c[14] * t + c[15] * u + c[16] * yw + c[17] * yi, sh[2]))
        u, w, i, t, yw, yi = self.out_q.v_l, self.w_l, self.i_l, self.t_l, m.w_l, m.i_l
        self.w_l = sat32(rshift_round(c[0] * w + c[1] * i + c[2] * t + c[3] * u + c[4] * yw + c[5] * yi, sh[0]))
        self.i_l = sat32(rshift_round(c[6] * w + c[7] * i + c[8] * t + c[9] * u + c[10] * yw + c[11] * yi, sh[1]))
        self.t_l = sat32(rshift_round(c[12] * w + c[13] * i + c[14] * t + c[15] * u + c[16] * yw + c[17] * yi, sh[2]))

    def step_q(self, m: MeasurementQ, r: WheelRefQ) -> VoltagesQ:
        self._estimate(m)
        q = self.q
        k = q.k
        e0 = sat32(r.w_r - self.w_r)
        e1 = sat32(r.w_l - self.w_l)
        e2 = sat32(sat32(rshift_round(q.i_per_w * r.w_r + q.i_per_tau * self.t_r, q.id_shift)) - self.i_r)
        e3 = sat32(sat32(rshift_round(q.i_per_w * r.w_l + q.i_per_tau * self.t_l, q.id_shift)) - self.i_l)
        ff_r = q.c_ff * r.w_r + q.c_tau * self.t_r
        ff_l = q.c_ff * r.w_l + q.c_tau * self.t_l
        if q.integral:
            s_r, s_l = self.s_r, self.s_l
            acc_r = ff_r + k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3 + k[4] * s_r + k[5] * s_l
            acc_l = ff_l + k[6] * e0 + k[7] * e1 + k[8] * e2 + k[9] * e3 + k[10] * s_r + k[11] * s_l
        else:
            acc_r = ff_r + k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3
            acc_l = ff_l + k[4] * e0 + k[5] * e1 + k[6] * e2 + k[7] * e3
        u_r = rshift_round(acc_r, q.acc_shift)
        u_l = rshift_round(acc_l, q.acc_shift)
        lim = q.u_max
        sat_r = 0
        sat_l = 0
        if u_r > lim:
            u_r, sat_r = lim, 1
        elif u_r < -lim:
            u_r, sat_r = -lim, -1
        if u_l > lim:
            u_l, sat_l = lim, 1
        elif u_l < -lim:
            u_l, sat_l = -lim, -1
        if q.integral:
            ds_r = rshift_round(q.ts * e0, q.ts_shift)
            ds_l = rshift_round(q.ts * e1, q.ts_shift)
            s_lim = q.s_max
            if not holds(sat_r, k[4], ds_r):
                s = self.s_r + ds_r
                self.s_r = s_lim if s > s_lim else (-s_lim if s < -s_lim else s)
            if not holds(sat_l, k[11], ds_l):
                s = self.s_l + ds_l
                self.s_l = s_lim if s > s_lim else (-s_lim if s < -s_lim else s)
        out = self.out_q
        out.v_r = u_r
        out.v_l = u_l
        out.status = STATUS_SATURATED if (sat_r or sat_l) else STATUS_OK
        return out
