"""Discrete LQR wheel-speed controller with steady-state feedforward (SPEC section 2).

U = U_d + K (X_d - X_meas), X_d = [w_rd, w_ld, I_rd, I_ld], I_d = (B/km) w_d,
U_d = (kb + Ra B/km) w_d; each output saturated to +-u_max.
"""
from __future__ import annotations

from .params import LqrParams
from .signals import STATUS_OK, STATUS_SATURATED, Measurement, Voltages, WheelRef


class LqrController:
    __slots__ = ("p", "out", "_k")

    def __init__(self, p: LqrParams) -> None:
        self.p = p
        self.out = Voltages()
        self._k = p.k

    def reset(self) -> None:
        self.out.v_r = 0.0
        self.out.v_l = 0.0
        self.out.status = STATUS_OK

    def step(self, m: Measurement, ref: WheelRef) -> Voltages:
        p = self.p
        k = self._k
        e0 = ref.w_r - m.w_r
        e1 = ref.w_l - m.w_l
        e2 = p.i_per_w * ref.w_r - m.i_r
        e3 = p.i_per_w * ref.w_l - m.i_l
        u_r = p.u_per_w * ref.w_r + k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3
        u_l = p.u_per_w * ref.w_l + k[4] * e0 + k[5] * e1 + k[6] * e2 + k[7] * e3
        status = STATUS_OK
        lim = p.u_max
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
        out = self.out
        out.v_r = u_r
        out.v_l = u_l
        out.status = status
        return out
