"""Offline design: the frozen `FirmwareParams` from a validated `Config`.

Discrete model by exact ZOH (`control.c2d`), a controllability check, the LQR
gain from `control.dlqr` cross-checked against `scipy.linalg.solve_discrete_are`,
and the PID / FLC parameters. Nothing here runs on the MCU.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import control
import numpy as np
from ddtrack.codegen.config import Config, RobotConfig
from ddtrack.codegen.design_beyond import (  # the project's own controllers, SPEC section 4
    BeyondDesign,
    design_beyond,
)
from ddtrack.codegen.guard import check_derived, guarded
from ddtrack.codegen.lq import check_controllable, check_weight, design_lqr  # noqa: F401 (re-exported)
from ddtrack.codegen.scaling import ScalingReport, scale
from ddtrack.firmware.params import (
    FirmwareParams,
    FlcParams,
    LqrParams,
    PidParams,
    RefGenParams,
)

# Table I as printed: rows E, columns dE, both in the order PB PM PS Z NS NM NB.
TABLE_I_PRINTED = (
    ("PB", "PB", "PM", "PM", "PS", "PS", "Z"),
    ("PB", "PM", "PM", "PS", "PS", "Z", "Z"),
    ("PM", "PS", "PS", "Z", "Z", "NS", "NS"),
    ("PS", "PS", "PS", "Z", "NS", "NS", "NM"),
    ("PS", "Z", "Z", "Z", "NS", "NM", "NM"),
    ("PS", "Z", "Z", "NS", "NM", "NB", "NB"),
    ("Z", "Z", "NS", "NS", "NM", "NB", "NB"),
)
_TERMS = ("NB", "NM", "NS", "Z", "PS", "PM", "PB")


def table_i_rules() -> tuple[tuple[int, ...], ...]:
    """Table I re-indexed to rules[iE][idE] with both axes in NB..PB order."""
    printed = [[_TERMS.index(t) for t in row] for row in TABLE_I_PRINTED]
    # Printed order PB..NB is NB..PB reversed, on both axes.
    return tuple(tuple(printed[6 - ie][6 - ide] for ide in range(7)) for ie in range(7))


def motor_matrices(robot: RobotConfig) -> tuple[np.ndarray, np.ndarray]:
    """Continuous A (4x4), B (4x2) of eq. 12-13, X = [w_r, w_l, I_r, I_l]."""
    J, Bf, Ra, La, km, kb = robot.J, robot.B, robot.Ra, robot.La, robot.km, robot.kb
    a = np.array([
        [-Bf / J, 0.0, km / J, 0.0],
        [0.0, -Bf / J, 0.0, km / J],
        [-kb / La, 0.0, -Ra / La, 0.0],
        [0.0, -kb / La, 0.0, -Ra / La],
    ])
    b = np.array([[0.0, 0.0], [0.0, 0.0], [1.0 / La, 0.0], [0.0, 1.0 / La]])
    return a, b


def discretize(robot: RobotConfig, ts: float) -> tuple[np.ndarray, np.ndarray]:
    a, b = motor_matrices(robot)
    sysd = control.c2d(control.ss(a, b, np.eye(4), np.zeros((4, 2))), ts, "zoh")
    return np.asarray(sysd.A), np.asarray(sysd.B)


def pid_transfer(pid: PidParams) -> control.TransferFunction:
    """Discrete PID of eq. 20 as python-control sees it (the test oracle uses this too)."""
    z = control.tf([1, 0], [1], pid.ts)
    return pid.kp + pid.ki * pid.ts / (z - 1) + pid.kd * pid.n / (1 + pid.n * pid.ts / (z - 1))


def wheel_plant_tf(robot: RobotConfig, ts: float) -> control.TransferFunction:
    """One wheel, V -> w, exact ZOH."""
    J, Bf, Ra, La, km, kb = robot.J, robot.B, robot.Ra, robot.La, robot.km, robot.kb
    a = np.array([[-Bf / J, km / J], [-kb / La, -Ra / La]])
    b = np.array([[0.0], [1.0 / La]])
    sysd = control.c2d(control.ss(a, b, [[1.0, 0.0]], [[0.0]]), ts, "zoh")
    return control.ss2tf(sysd)


def pid_closed_loop_poles(robot: RobotConfig, pid: PidParams) -> np.ndarray:
    loop = control.feedback(pid_transfer(pid) * wheel_plant_tf(robot, pid.ts), 1)
    return np.asarray(control.poles(loop))


_STATES = ("w_r", "w_l", "I_r", "I_l")


@dataclass(frozen=True)
class Design:
    """The frozen firmware parameters plus the design facts the report shows."""

    config: Config
    firmware: FirmwareParams
    ad: np.ndarray
    bd: np.ndarray
    k: np.ndarray
    lqr_poles: np.ndarray
    pid_poles: np.ndarray
    scaling: ScalingReport | None = None  # fixed-point design facts (codegen.scaling)
    beyond: BeyondDesign | None = None  # LQI and outer loop (codegen.design_beyond)

    @property
    def pid_stable(self) -> bool:
        return bool(np.max(np.abs(self.pid_poles)) < 1.0)

    def __repr__(self) -> str:  # a summary: the full record (config, firmware, scaling) is tens of kB
        rb = self.config.robot
        return (f"Design(robot: J={rb.J:g}, B={rb.B:g}, Ra={rb.Ra:g}, La={rb.La:g}, km={rb.km:g}, kb={rb.kb:g}; Ts={self.config.control.Ts:g}; LQR K={np.round(self.k, 4).tolist()}, "
                f"max |z| {np.max(np.abs(self.lqr_poles)):.4f}; PID max |z| {np.max(np.abs(self.pid_poles)):.4f})")

    @property
    def wheel_model(self) -> control.StateSpace:
        """The discrete wheel pair (ZOH, Ts): states w_r, w_l, I_r, I_l; inputs V_r, V_l; outputs the states."""
        return control.ss(self.ad, self.bd, np.eye(4), np.zeros((4, 2)), self.config.control.Ts,
                          states=list(_STATES), inputs=["V_r", "V_l"], outputs=list(_STATES), name="wheels")

    @property
    def lqr_closed_loop(self) -> control.StateSpace:
        """The LQR wheel loop without saturation, U = U_d + K (X_d - X) with U_d = kb w_d + Ra I_d:
        inputs X_d = (w_rd, w_ld, I_rd, I_ld), outputs X."""
        rb = self.config.robot
        ff = np.array([[rb.kb, 0.0, rb.Ra, 0.0], [0.0, rb.kb, 0.0, rb.Ra]])
        return control.ss(self.ad - self.bd @ self.k, self.bd @ (self.k + ff), np.eye(4), np.zeros((4, 4)),
                          self.config.control.Ts, states=list(_STATES), inputs=[s + "_d" for s in _STATES],
                          outputs=list(_STATES), name="lqr_loop")

    @property
    def pid_closed_loop(self) -> control.StateSpace:
        """One wheel's PID loop without saturation: w_d -> w (the loop whose poles are `pid_poles`)."""
        loop = control.feedback(pid_transfer(self.firmware.pid) * wheel_plant_tf(self.config.robot,
                                                                                  self.config.control.Ts), 1)
        return control.ss(loop, inputs=["w_d"], outputs=["w"], name="pid_loop")


_DEFAULTS: list[Config] = []


def _reference(cfg: Config) -> Config:
    """The default parameter set (printed or calibrated) nearest `cfg`: what a numerical failure is blamed against."""
    if not _DEFAULTS:
        from ddtrack.codegen.config import load

        base = load()
        _DEFAULTS.extend([base.robot_set("printed"), base.robot_set("calibrated")])
    return min(_DEFAULTS, key=lambda ref: sum(a != b for a, b in zip(vars(ref.robot).values(), vars(cfg.robot).values())))


def design(cfg: Config, options=None) -> Design:
    """The design of `cfg`. Derived quantities are checked first; inside, every numerical warning is an error,
    reported as one DesignError naming the field(s) responsible. `options`: scaling.FixedOptions, the
    generator's table choices (None: the defaults)."""
    check_derived(cfg)
    return guarded(lambda c: _design(c, options), cfg, _reference)


def _design(cfg: Config, options=None) -> Design:
    robot, ts = cfg.robot, cfg.control.Ts
    ad, bd = discretize(robot, ts)
    q = np.array(cfg.lqr.Q, dtype=float)
    r = np.array(cfg.lqr.R, dtype=float)
    k = design_lqr(ad, bd, q, r)
    u_max = cfg.control.u_max
    lqr = LqrParams(
        k=tuple(float(x) for x in k.reshape(-1)),
        i_per_w=robot.B / robot.km,
        u_per_w=robot.kb + robot.Ra * robot.B / robot.km,
        u_max=u_max,
    )
    pid = PidParams(kp=cfg.pid.kp, ki=cfg.pid.ki, kd=cfg.pid.kd, n=cfg.pid.N, ts=ts,
                    u_min=-u_max, u_max=u_max)
    flc = FlcParams(e_max=cfg.flc.e_max, de_max=cfg.flc.de_max, out_max=cfg.flc.out_max,
                    rules=table_i_rules(), resolution=cfg.flc.resolution,
                    incremental=cfg.flc.mode == "incremental", u_max=u_max)

    bey = design_beyond(cfg, ad, bd)
    fw = FirmwareParams(refgen=RefGenParams(ts=ts, r=robot.r, d=robot.d), lqr=lqr, pid=pid, flc=flc,
                        lqi=bey.lqi, outer=bey.outer, lqg=bey.lqg, lqgi=bey.lqgi)
    fixed, scaling = scale(cfg, fw, ad, bd, options=options)
    fw = replace(fw, fixed=fixed)
    return Design(config=cfg, firmware=fw, ad=ad, bd=bd, k=k,
                  lqr_poles=np.linalg.eigvals(ad - bd @ k),
                  pid_poles=pid_closed_loop_poles(robot, pid), scaling=scaling, beyond=bey)
