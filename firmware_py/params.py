"""Frozen firmware parameters: exactly the numbers the C header carries.

Offline design (`codegen.design`) builds these; the firmware only reads them.
Plain floats and tuples, no numpy: this is what an MCU would hold in flash.
"""
from __future__ import annotations

from dataclasses import dataclass

# Term order of every fuzzy universe: NB NM NS Z PS PM PB -> 0..6.
FUZZY_TERMS = ("NB", "NM", "NS", "Z", "PS", "PM", "PB")


@dataclass(frozen=True, slots=True)
class RefGenParams:
    """Least-squares wheel-speed reference (paper eq. 7, SPEC section 2)."""

    ts: float  # control period [s]
    r: float  # wheel radius [m]
    d: float  # wheel separation [m]


@dataclass(frozen=True, slots=True)
class LqrParams:
    """U = U_d + K (X_d - X), X = [w_r, w_l, I_r, I_l] (SPEC eq. 16-18, sign fixed)."""

    k: tuple[float, ...]  # 2x4 gain, row-major
    i_per_w: float  # steady-state current per wheel speed, B / km [A s/rad]
    u_per_w: float  # feedforward voltage per wheel speed, kb + Ra B / km [V s/rad]
    u_max: float  # output limit [V], symmetric


@dataclass(frozen=True, slots=True)
class PidParams:
    """Simulink discrete PID, parallel form, forward-Euler integrator and filter."""

    kp: float
    ki: float
    kd: float
    n: float  # derivative filter coefficient [1/s]
    ts: float
    u_min: float
    u_max: float


@dataclass(frozen=True, slots=True)
class FlcParams:
    """Mamdani FLC, Table I rules, evenly spaced triangular MFs with shoulders."""

    e_max: float  # half-width of the E universe [rad/s]
    de_max: float  # half-width of the dE universe [rad/s per step]
    out_max: float  # half-width of the output universe [V] (or [V per step] if incremental)
    rules: tuple[tuple[int, ...], ...]  # rules[iE][idE] -> output term, all in NB..PB order
    resolution: int  # centroid samples at the midpoints of `resolution` equal cells
    incremental: bool  # True: V(k) = sat(V(k-1) + out) (fuzzy-PI); False: V(k) = sat(out)
    u_max: float  # output voltage limit [V], symmetric


@dataclass(frozen=True, slots=True)
class LqiParams:
    """LQR with an integral state per wheel (the project's own, SPEC section 4).

    s(k+1) = sat(s(k) + Ts (w_d - w_meas), s_max) per wheel (held while that output is
    saturated and the step would push it further); U = U_d + K [X_d - X; s].
    """

    k: tuple[float, ...]  # 2x6 gain, row-major, on [e_wr, e_wl, e_ir, e_il, s_r, s_l]
    i_per_w: float  # B / km [A s/rad]
    u_per_w: float  # kb + Ra B / km [V s/rad]
    ts: float  # control period [s]
    u_max: float  # output limit [V], symmetric
    s_max: float  # integral-state limit [rad], symmetric: the integral alone can ask for at most u_max


# Pose estimator options of the outer loop.
ESTIMATOR_ODOMETRY = 0  # dead reckoning from the measured wheel speeds
ESTIMATOR_EXTERNAL = 1  # odometry corrected by an external pose fix each period


@dataclass(frozen=True, slots=True)
class OuterParams:
    """Pose-tracking outer loop: Kanayama-type law on robot-frame errors plus its pose estimate.

    v = v_d cos e_th + kx e_x,  omega = omega_d + v_d ky e_y + kth sin e_th,
    with the corrections kx e_x and v_d ky e_y + kth sin e_th each clamped, and each
    wheel-speed reference slew-limited.
    """

    ts: float  # control period [s]
    r: float  # wheel radius [m]
    d: float  # wheel separation [m]
    kx: float  # [1/s]
    ky: float  # [1/m^2]
    kth: float  # [1/s]
    dv_max: float  # limit of the speed correction [m/s]
    domega_max: float  # limit of the turn-rate correction [rad/s]
    dw_max: float  # slew limit of each wheel-speed reference per period [rad/s]
    estimator: int  # ESTIMATOR_ODOMETRY or ESTIMATOR_EXTERNAL
    l_xy: float  # external fix: correction gain on x, y per period (0..1]
    l_th: float  # external fix: correction gain on theta per period (0..1]


@dataclass(frozen=True, slots=True)
class FirmwareParams:
    """Everything the firmware uses, one object."""

    refgen: RefGenParams
    lqr: LqrParams
    pid: PidParams
    flc: FlcParams
    lqi: LqiParams | None = None  # the project's own controllers (SPEC section 4)
    outer: OuterParams | None = None
