"""LQR with integral action on the wheel-speed error (LQI), the project's own (SPEC section 4).

Per period, with e_w = w_d - w_meas, e_i = (B/km) w_d - I_meas and the
integral states s_r, s_l:

    U = U_d + K [e_wr, e_wl, e_ir, e_il, s_r, s_l],  U_d = (kb + Ra B/km) w_d
    s(k+1) = s(k) + Ts e_w(k)

each output saturated to +-u_max. Anti-windup by clamping, per wheel: s_i
holds while output i is saturated and the integrator's own contribution to
output i would push it further; s_i is also limited to +-s_max (the integral
alone never asks for more than u_max). A new integral is stored only if finite.
The design (codegen.design_beyond) computes K for exactly this ordering and sign.
"""
from __future__ import annotations

from math import isfinite

from .params import LqiParams
from .signals import STATUS_OK, STATUS_SATURATED, Measurement, Voltages, WheelRef


class LqiController:
    __slots__ = ("p", "out", "s_r", "s_l", "_k")

    def __init__(self, p: LqiParams) -> None:
        self.p = p
        self.out = Voltages()
        self._k = p.k
        self.s_r = 0.0
        self.s_l = 0.0

    def reset(self) -> None:
        self.s_r = 0.0
        self.s_l = 0.0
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
        s_r = self.s_r
        s_l = self.s_l
        u_r = p.u_per_w * ref.w_r + k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3 + k[4] * s_r + k[5] * s_l
        u_l = p.u_per_w * ref.w_l + k[6] * e0 + k[7] * e1 + k[8] * e2 + k[9] * e3 + k[10] * s_r + k[11] * s_l
        lim = p.u_max
        sat_r = 0.0  # +1 / -1: output clamped at the upper / lower limit
        sat_l = 0.0
        if u_r > lim:
            u_r = lim
            sat_r = 1.0
        elif u_r < -lim:
            u_r = -lim
            sat_r = -1.0
        if u_l > lim:
            u_l = lim
            sat_l = 1.0
        elif u_l < -lim:
            u_l = -lim
            sat_l = -1.0
        ds_r = p.ts * e0
        ds_l = p.ts * e1
        if not (sat_r * k[4] * ds_r > 0.0):
            self.s_r = self._integrate(s_r, ds_r)
        if not (sat_l * k[11] * ds_l > 0.0):
            self.s_l = self._integrate(s_l, ds_l)
        out = self.out
        out.v_r = u_r
        out.v_l = u_l
        out.status = STATUS_SATURATED if (sat_r != 0.0 or sat_l != 0.0) else STATUS_OK
        return out

    def _integrate(self, s: float, ds: float) -> float:
        """s + ds clamped to +-s_max; s unchanged if the sum is not finite."""
        new = s + ds
        if not isfinite(new):
            return s
        lim = self.p.s_max
        return lim if new > lim else (-lim if new < -lim else new)
