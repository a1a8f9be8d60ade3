"""Fixed-point PID: the float law of `pid.py` op for op in integers.

Per wheel, with the explicit integrator I (integ format) and derivative-filter
state F (filt format; F tracks kd e):

    e     = sat32(w_d - w)                                 speed
    x     = sat32(rnd(kd * e))                             filt
    dx    = sat32(x - F)                                   filt
    acc   = kp e + (I << integ_lshift) + N dx              int64, frac acc_frac
    u_raw = rnd(acc >> acc_shift)                          int64, volt
    u     = clamp(u_raw, u_min, u_max)
    di    = sat32(rnd(ki Ts * e))                          integ
    I     = sat32(I + di)   unless u was clamped and di pushes further (clamping anti-windup)
    F     = sat32(F + sat32(rnd(N Ts * dx)))

The float form's D = N (kd e - F) and F += Ts D are the same numbers:
F += (N Ts) (kd e - F). The design step proves the int64 accumulator cannot
overflow for any int32 inputs and sizes I and F so that admissible inputs never
saturate them. In C, `I << integ_lshift` is written `(int64_t)I * ((int64_t)1 << integ_lshift)`:
left-shifting a negative value is undefined behaviour there.
"""
from __future__ import annotations

from .fixed import mul_shift, rshift_round, sat32
from .params import PidQParams
from .wheels import WheelPairQ


class PidWheelQ:
    __slots__ = ("q", "integ", "filt", "saturated")

    def __init__(self, q: PidQParams) -> None:
        self.q = q
        self.integ = 0
        self.filt = 0
        self.saturated = False

    def reset(self) -> None:
        self.integ = 0
        self.filt = 0
        self.saturated = False

    def step(self, e: int) -> int:
        """e: speed error (speed format) -> voltage (volt format)."""
        q = self.q
        x = mul_shift(q.kd, e, q.kd_shift)
        dx = sat32(x - self.filt)
        acc = q.kp * e + (self.integ << q.integ_lshift) + q.n * dx
        u_raw = rshift_round(acc, q.acc_shift)
        u = u_raw
        if u > q.u_max:
            u = q.u_max
        elif u < q.u_min:
            u = q.u_min
        sat = u != u_raw
        self.saturated = sat
        di = mul_shift(q.ki_ts, e, q.ki_ts_shift)
        if not (sat and ((di > 0 and u_raw > 0) or (di < 0 and u_raw < 0))):
            self.integ = sat32(self.integ + di)
        self.filt = sat32(self.filt + mul_shift(q.n_ts, dx, q.n_ts_shift))
        return u


class PidControllerQ(WheelPairQ):
    __slots__ = ()

    def __init__(self, q: PidQParams) -> None:
        super().__init__(q, PidWheelQ(q), PidWheelQ(q))
