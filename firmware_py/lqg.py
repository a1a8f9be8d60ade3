"""LQG wheel-speed controllers: the LQR (`lqg`) or the LQI (`lqgi`) acting on a Kalman estimate.

Per wheel a steady-state Kalman filter on the discretised motor, x = [w, I, tauL] (the load
torque a random walk), driven by the voltage this controller applied last period (after its
own saturation, which is the plant's) and corrected by the measured speed and current:

    x(k) = F x(k-1) + g u(k-1) + M [w_meas(k), I_meas(k)]      (F = (I - M C) A, g = (I - M C) b)

then the law on the estimate, with the estimated load torque in the feedforward:

    I_d = (B w_d + tau^) / km,  U_d = kb w_d + Ra I_d
    U = U_d + K [w_d,r - w^_r, w_d,l - w^_l, I_d,r - I^_r, I_d,l - I^_l (, s_r, s_l)]

each output saturated to +-u_max. With the integral (`lqgi`), s(k+1) = s(k) + Ts (w_d - w^),
held by the LQI's clamping anti-windup and limited to +-s_max. The gains come from
codegen.design_lqg (python-control `dlqe`, `dlqr`). A new state is stored only if finite
(a non-finite measurement leaves the estimate as it was predicted without it).
"""
from __future__ import annotations

from math import isfinite

from .params import LqgParams
from .signals import STATUS_OK, STATUS_SATURATED, Measurement, Voltages, WheelRef


class LqgController:
    __slots__ = ("p", "out", "w_r", "i_r", "t_r", "w_l", "i_l", "t_l", "s_r", "s_l")

    def __init__(self, p: LqgParams) -> None:
        self.p = p
        self.out = Voltages()
        self.reset()

    def reset(self) -> None:
        self.w_r = self.i_r = self.t_r = 0.0
        self.w_l = self.i_l = self.t_l = 0.0
        self.s_r = self.s_l = 0.0
        self.out.v_r = 0.0
        self.out.v_l = 0.0
        self.out.status = STATUS_OK

    def _estimate(self, m: Measurement) -> None:
        e = self.p.est
        f, g, mm = e.f, e.g, e.m
        u, w, i, t = self.out.v_r, self.w_r, self.i_r, self.t_r
        yw, yi = m.w_r, m.i_r
        nw = f[0] * w + f[1] * i + f[2] * t + g[0] * u + mm[0] * yw + mm[1] * yi
        ni = f[3] * w + f[4] * i + f[5] * t + g[1] * u + mm[2] * yw + mm[3] * yi
        nt = f[6] * w + f[7] * i + f[8] * t + g[2] * u + mm[4] * yw + mm[5] * yi
        if isfinite(nw) and isfinite(ni) and isfinite(nt):
            self.w_r, self.i_r, self.t_r = nw, ni, nt
        u, w, i, t = self.out.v_l, self.w_l, self.i_l, self.t_l
        yw, yi = m.w_l, m.i_l
        nw = f[0] * w + f[1] * i + f[2] * t + g[0] * u + mm[0] * yw + mm[1] * yi
        ni = f[3] * w + f[4] * i + f[5] * t + g[1] * u + mm[2] * yw + mm[3] * yi
        nt = f[6] * w + f[7] * i + f[8] * t + g[2] * u + mm[4] * yw + mm[5] * yi
        if isfinite(nw) and isfinite(ni) and isfinite(nt):
            self.w_l, self.i_l, self.t_l = nw, ni, nt

    def step(self, m: Measurement, ref: WheelRef) -> Voltages:
        self._estimate(m)
        p = self.p
        k = p.k
        e0 = ref.w_r - self.w_r
        e1 = ref.w_l - self.w_l
        id_r = p.i_per_w * ref.w_r + p.i_per_tau * self.t_r
        id_l = p.i_per_w * ref.w_l + p.i_per_tau * self.t_l
        e2 = id_r - self.i_r
        e3 = id_l - self.i_l
        ff_r = p.u_per_w * ref.w_r + p.u_per_tau * self.t_r
        ff_l = p.u_per_w * ref.w_l + p.u_per_tau * self.t_l
        if p.integral:
            s_r, s_l = self.s_r, self.s_l
            u_r = ff_r + k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3 + k[4] * s_r + k[5] * s_l
            u_l = ff_l + k[6] * e0 + k[7] * e1 + k[8] * e2 + k[9] * e3 + k[10] * s_r + k[11] * s_l
        else:
            u_r = ff_r + k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3
            u_l = ff_l + k[4] * e0 + k[5] * e1 + k[6] * e2 + k[7] * e3
        lim = p.u_max
        sat_r = 0.0  # +1 / -1: output clamped at the upper / lower limit
        sat_l = 0.0
        if u_r > lim:
            u_r, sat_r = lim, 1.0
        elif u_r < -lim:
            u_r, sat_r = -lim, -1.0
        elif u_r != u_r:  # NaN (a non-finite reference): the safe output
            u_r = 0.0
        if u_l > lim:
            u_l, sat_l = lim, 1.0
        elif u_l < -lim:
            u_l, sat_l = -lim, -1.0
        elif u_l != u_l:
            u_l = 0.0
        if p.integral:
            ds_r = p.ts * e0
            ds_l = p.ts * e1
            if not (sat_r * k[4] * ds_r > 0.0):
                self.s_r = self._integrate(self.s_r, ds_r)
            if not (sat_l * k[11] * ds_l > 0.0):
                self.s_l = self._integrate(self.s_l, ds_l)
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
