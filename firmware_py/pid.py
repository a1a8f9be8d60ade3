"""Discrete PID, Simulink "Discrete PID Controller" parallel form (paper eq. 20).

u = kp e + ki Ts/(z-1) e + kd N / (1 + N Ts/(z-1)) e, forward Euler for both
the integrator and the derivative filter:

    D(k)   = N (kd e(k) - F(k))        F(k+1) = F(k) + Ts D(k)
    u(k)   = sat(kp e(k) + I(k) + D(k))
    I(k+1) = I(k) + ki Ts e(k)         unless clamped (anti-windup)

Clamping, as Simulink does it: the integrator holds while the output is
saturated and the integrator input pushes further into saturation.
"""
from __future__ import annotations

from math import isfinite

from .params import PidParams
from .wheels import WheelPair


class PidWheel:
    """One wheel's PID. `step(e) -> u` on the speed error."""

    __slots__ = ("p", "integ", "filt", "saturated", "_ki_ts", "_n_ts")

    def __init__(self, p: PidParams) -> None:
        self.p = p
        self._ki_ts = p.ki * p.ts
        self._n_ts = p.n * p.ts
        self.integ = 0.0
        self.filt = 0.0
        self.saturated = False

    def reset(self) -> None:
        self.integ = 0.0
        self.filt = 0.0
        self.saturated = False

    def step(self, e: float) -> float:
        p = self.p
        d_out = p.n * (p.kd * e - self.filt)
        u_raw = p.kp * e + self.integ + d_out
        u = u_raw
        if u > p.u_max:
            u = p.u_max
        elif u < p.u_min:
            u = p.u_min
        self.saturated = u != u_raw
        di = self._ki_ts * e
        # Clamp: hold the integrator when saturated and di has the sign of u_raw.
        if not (self.saturated and di * u_raw > 0.0):
            new_i = self.integ + di
            if isfinite(new_i):
                self.integ = new_i
        new_f = self.filt + p.ts * d_out
        if isfinite(new_f):
            self.filt = new_f
        return u


class PidController(WheelPair):
    """Two independent wheel PIDs on e = w_d - w_meas."""

    __slots__ = ()

    def __init__(self, p: PidParams) -> None:
        super().__init__(p, PidWheel(p), PidWheel(p))
