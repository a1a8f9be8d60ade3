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

from codegen.config import RobotConfig

TorqueFn = Callable[[float], tuple[float, float]]


def no_torque(t: float) -> tuple[float, float]:
    return 0.0, 0.0


def test2_torque(t: float) -> tuple[float, float]:
    """Paper Test 2: tauL_r = 0.04 sin(2 pi t), tauL_l = 0.2 sin(pi t) [N m]."""
    return 0.04 * sin(2.0 * pi * t), 0.2 * sin(pi * t)


def torque_for_test(test: int) -> TorqueFn:
    return test2_torque if test == 2 else no_torque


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

    def deriv(self, t: float, s: tuple[float, ...], v_r: float, v_l: float) -> tuple[float, ...]:
        b_j, km_j, inv_j, kb_l, ra_l, inv_l, r2, rd = self._c
        _, _, th, wr, wl, ir, il = s
        tl_r, tl_l = self.load(t)
        v = r2 * (wr + wl)
        return (v * self._cos(th), v * self._sin(th), rd * (wr - wl),
                km_j * ir - b_j * wr - inv_j * tl_r,
                km_j * il - b_j * wl - inv_j * tl_l,
                inv_l * v_r - kb_l * wr - ra_l * ir,
                inv_l * v_l - kb_l * wl - ra_l * il)

    def step(self, v_r: float, v_l: float) -> None:
        """Advance one control period with (saturated) voltages held."""
        v_r = self.saturate(v_r)
        v_l = self.saturate(v_l)
        self.v_r, self.v_l = v_r, v_l
        h = self._h
        s = self.state()
        t = self.t
        f = self.deriv
        for n in range(self.substeps):
            tn = t + n * h
            k1 = f(tn, s, v_r, v_l)
            k2 = f(tn + 0.5 * h, tuple(a + 0.5 * h * b for a, b in zip(s, k1)), v_r, v_l)
            k3 = f(tn + 0.5 * h, tuple(a + 0.5 * h * b for a, b in zip(s, k2)), v_r, v_l)
            k4 = f(tn + h, tuple(a + h * b for a, b in zip(s, k3)), v_r, v_l)
            s = tuple(a + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                      for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4))
        self.x, self.y, self.theta, self.w_r, self.w_l, self.i_r, self.i_l = s
        self.t = t + self.ts
