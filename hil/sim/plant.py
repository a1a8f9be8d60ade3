"""The robot the simulator integrates (SPEC section 1): the one plant model.

State [x, y, theta, w_r, w_l, I_r, I_l]. Voltages are held over each control
period (ZOH) and saturated to +-v_sat; the continuous model is integrated with
fixed-step RK4, `substeps` steps a period, load torques evaluated at sub-step
times. Pure scalar Python: one step is cheaper this way than with numpy on a
7-vector, and the same code serves the in-process and the CAN runs.

`batch=True` runs M robots at once with the same equations: the state fields
and, where they differ, the robot parameters are numpy arrays of shape (M,)
(the robustness sweep); only the trigonometry and the saturation switch to
their numpy forms.
"""
from __future__ import annotations

import math
from math import pi, sin
from typing import Callable

import numpy as np
from ddtrack.codegen.config import RobotConfig

TorqueFn = Callable[[float], tuple[float, float]]


def no_torque(t: float) -> tuple[float, float]:
    return 0.0, 0.0


def torque_test2(t: float) -> tuple[float, float]:
    """Paper Test 2: tauL_r = 0.04 sin(2 pi t), tauL_l = 0.2 sin(pi t) [N m]."""
    return 0.04 * sin(2.0 * pi * t), 0.2 * sin(pi * t)


def torque_for_test(test: int) -> TorqueFn:
    return torque_test2 if test == 2 else no_torque


class Plant:
    """Two DC-motor wheels and unicycle kinematics."""

    __slots__ = ("robot", "ts", "substeps", "load", "t", "x", "y", "theta", "w_r", "w_l", "i_r", "i_l",
                 "v_r", "v_l", "batch", "_h", "_c", "_cos", "_sin")

    def __init__(self, robot: RobotConfig, ts: float, substeps: int = 10, load: TorqueFn = no_torque,
                 batch: bool = False) -> None:
        self.robot = robot
        self.ts = ts
        self.substeps = substeps
        self.load = load
        self.batch = batch
        self._cos, self._sin = (np.cos, np.sin) if batch else (math.cos, math.sin)
        self._h = ts / substeps
        r = robot
        # Coefficients of the derivative, derived once.
        self._c = (r.B / r.J, r.km / r.J, 1.0 / r.J, r.kb / r.La, r.Ra / r.La, 1.0 / r.La, r.r / 2.0, r.r / r.d)
        self.reset()

    def reset(self, x: float = 0.0, y: float = 0.0, theta: float = 0.0, w_r: float = 0.0, w_l: float = 0.0,
              i_r: float = 0.0, i_l: float = 0.0, t: float = 0.0) -> None:
        self.t = t
        if self.batch:  # own copies: step() updates the state arrays in place
            x, y, theta, w_r, w_l, i_r, i_l = (np.array(v, dtype=float) for v in (x, y, theta, w_r, w_l, i_r, i_l))
        self.x, self.y, self.theta = x, y, theta
        self.w_r, self.w_l, self.i_r, self.i_l = w_r, w_l, i_r, i_l
        self.v_r = self.v_l = 0.0

    def state(self) -> tuple[float, ...]:
        return (self.x, self.y, self.theta, self.w_r, self.w_l, self.i_r, self.i_l)

    def torques(self) -> tuple[float, float]:
        """Motor torques km I [N m]."""
        km = self.robot.km
        return km * self.i_r, km * self.i_l

    def saturate(self, v: float) -> float:
        lim = self.robot.v_sat
        if self.batch:
            v = np.asarray(v, dtype=float)
            return np.where(np.isnan(v), 0.0, np.clip(v, -lim, lim))
        if v != v:  # NaN command: the driver applies nothing
            return 0.0
        return lim if v > lim else (-lim if v < -lim else v)

    def step(self, v_r: float, v_l: float) -> None:
        """Advance one control period with (saturated) voltages held.

        RK4 written out on scalars (twice as fast as a loop over tuples); the
        tests check it against solve_ivp on the model written independently.
        """
        v_r = self.saturate(v_r)
        v_l = self.saturate(v_l)
        self.v_r, self.v_l = v_r, v_l
        b_j, km_j, inv_j, kb_l, ra_l, inv_l, r2, rd = self._c
        cos, sin = self._cos, self._sin  # math's, or numpy's in batch mode
        h = self._h
        h2 = 0.5 * h
        h6 = h / 6.0
        load = self.load
        ur = inv_l * v_r
        ul = inv_l * v_l
        x, y, th, wr, wl, ir, il = self.x, self.y, self.theta, self.w_r, self.w_l, self.i_r, self.i_l
        t0 = self.t
        lr2, ll2 = load(t0)
        for n in range(self.substeps):
            t = t0 + n * h
            lr0, ll0 = lr2, ll2  # the previous sub-step's end
            lr1, ll1 = load(t + h2)
            lr2, ll2 = load(t + h)
            # k1
            v1 = r2 * (wr + wl)
            a1 = v1 * cos(th); b1 = v1 * sin(th); c1 = rd * (wr - wl)
            d1 = km_j * ir - b_j * wr - inv_j * lr0; e1 = km_j * il - b_j * wl - inv_j * ll0
            f1 = ur - kb_l * wr - ra_l * ir; g1 = ul - kb_l * wl - ra_l * il
            # k2
            th2 = th + h2 * c1; wr2 = wr + h2 * d1; wl2 = wl + h2 * e1; ir2 = ir + h2 * f1; il2 = il + h2 * g1
            v2 = r2 * (wr2 + wl2)
            a2 = v2 * cos(th2); b2 = v2 * sin(th2); c2 = rd * (wr2 - wl2)
            d2 = km_j * ir2 - b_j * wr2 - inv_j * lr1; e2 = km_j * il2 - b_j * wl2 - inv_j * ll1
            f2 = ur - kb_l * wr2 - ra_l * ir2; g2 = ul - kb_l * wl2 - ra_l * il2
            # k3
            th3 = th + h2 * c2; wr3 = wr + h2 * d2; wl3 = wl + h2 * e2; ir3 = ir + h2 * f2; il3 = il + h2 * g2
            v3 = r2 * (wr3 + wl3)
            a3 = v3 * cos(th3); b3 = v3 * sin(th3); c3 = rd * (wr3 - wl3)
            d3 = km_j * ir3 - b_j * wr3 - inv_j * lr1; e3 = km_j * il3 - b_j * wl3 - inv_j * ll1
            f3 = ur - kb_l * wr3 - ra_l * ir3; g3 = ul - kb_l * wl3 - ra_l * il3
            # k4
            th4 = th + h * c3; wr4 = wr + h * d3; wl4 = wl + h * e3; ir4 = ir + h * f3; il4 = il + h * g3
            v4 = r2 * (wr4 + wl4)
            a4 = v4 * cos(th4); b4 = v4 * sin(th4); c4 = rd * (wr4 - wl4)
            d4 = km_j * ir4 - b_j * wr4 - inv_j * lr2; e4 = km_j * il4 - b_j * wl4 - inv_j * ll2
            f4 = ur - kb_l * wr4 - ra_l * ir4; g4 = ul - kb_l * wl4 - ra_l * il4
            x += h6 * (a1 + 2.0 * (a2 + a3) + a4)
            y += h6 * (b1 + 2.0 * (b2 + b3) + b4)
            th += h6 * (c1 + 2.0 * (c2 + c3) + c4)
            wr += h6 * (d1 + 2.0 * (d2 + d3) + d4)
            wl += h6 * (e1 + 2.0 * (e2 + e3) + e4)
            ir += h6 * (f1 + 2.0 * (f2 + f3) + f4)
            il += h6 * (g1 + 2.0 * (g2 + g3) + g4)
        self.x, self.y, self.theta, self.w_r, self.w_l, self.i_r, self.i_l = x, y, th, wr, wl, ir, il
        self.t = t0 + self.ts
