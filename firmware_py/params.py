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
class FirmwareParams:
    """Everything the firmware uses, one object."""

    refgen: RefGenParams
    lqr: LqrParams
    pid: PidParams
    flc: FlcParams
