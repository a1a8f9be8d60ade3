"""Wheel-speed reference from consecutive desired poses (paper eq. 5-7).

w_d = (g^T g)^-1 g^T (Z_d(k+1) - Z_d(k)), g = H(theta_d(k)) Ts.
g^T g does not depend on theta (Appendix I), so its inverse is folded into two
constants at init; the step is the closed form of the least-squares solution.
"""
from __future__ import annotations

from math import cos, sin

from .params import RefGenParams
from .signals import Pose, WheelRef


class RefGen:
    __slots__ = ("p", "out", "_a_lin", "_a_rot")

    def __init__(self, p: RefGenParams) -> None:
        self.p = p
        self.out = WheelRef()
        # Solving the normal equations by hand: w_r + w_l = 2 s / (r Ts) with
        # s the displacement along the heading, w_r - w_l = d dtheta / (r Ts).
        self._a_lin = 1.0 / (p.r * p.ts)
        self._a_rot = p.d / (2.0 * p.r * p.ts)

    def reset(self) -> None:
        self.out.w_r = 0.0
        self.out.w_l = 0.0

    def step(self, zd_now: Pose, zd_next: Pose) -> WheelRef:
        th = zd_now.theta
        s = cos(th) * (zd_next.x - zd_now.x) + sin(th) * (zd_next.y - zd_now.y)
        lin = self._a_lin * s
        rot = self._a_rot * (zd_next.theta - th)
        self.out.w_r = lin + rot
        self.out.w_l = lin - rot
        return self.out
