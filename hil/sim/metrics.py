"""EM / REM / LEM (paper eq. 25-26), the one metric code path."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap to (-pi, pi]."""
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


@dataclass(frozen=True)
class Metrics:
    em: float
    rem: float
    lem: float

    def as_dict(self) -> dict[str, float]:
        return {"EM": self.em, "REM": self.rem, "LEM": self.lem}


def error_measure(pose: np.ndarray, zd: np.ndarray, ts: float) -> float:
    """EM = sum_k sqrt(ex^2 + ey^2 + etheta^2) Ts, etheta wrapped."""
    ex = zd[:, 0] - pose[:, 0]
    ey = zd[:, 1] - pose[:, 1]
    eth = wrap_angle(zd[:, 2] - pose[:, 2])
    return float(np.sum(np.sqrt(ex * ex + ey * ey + eth * eth)) * ts)


def effort_measure(torque: np.ndarray, ts: float) -> float:
    """sum_k tau^2 Ts for one wheel."""
    return float(np.sum(torque * torque) * ts)


def compute(pose: np.ndarray, zd: np.ndarray, torque: np.ndarray, ts: float) -> Metrics:
    """Metrics over samples k = 0..N-1: pose (N,3), zd (N,3), torque (N,2) [N m]."""
    return Metrics(em=error_measure(pose, zd, ts), rem=effort_measure(torque[:, 0], ts),
                   lem=effort_measure(torque[:, 1], ts))


def chatter(torque: np.ndarray, ts: float) -> float:
    """Torque chattering: mean |tau(k+1) - tau(k)| per second, summed over both wheels [N m/s]."""
    if len(torque) < 2:
        return 0.0
    return float(np.abs(np.diff(torque, axis=0)).sum(axis=1).mean() / ts)


def diverged(pose: np.ndarray, wheel: np.ndarray, wheel_ref: np.ndarray) -> bool:
    """A run diverged: the pose is not finite, or over the last quarter the wheel-speed error
    (true minus reference, (N, 2)) is as large as the reference itself."""
    if not bool(np.all(np.isfinite(pose))):
        return True
    q = wheel.shape[0] * 3 // 4
    err_rms = float(np.sqrt(np.mean((wheel[q:] - wheel_ref[q:]) ** 2)))
    ref_rms = float(np.sqrt(np.mean(wheel_ref[q:] ** 2)))
    return err_rms > ref_rms


# ---- the verdict: did the robot do what was asked? ------------------------------------------------

OK = "OK"
SATURATED = "SATURATED"
CANNOT_FOLLOW = "CANNOT FOLLOW"
DIVERGED = "DIVERGED"
VERDICTS = (OK, SATURATED, CANNOT_FOLLOW, DIVERGED)
# SATURATED: a wheel's voltage sits at the limit on more than this share of the samples. A start-up
# transient stays below it: the paper's rows reach the limit on at most 0.2 % of the samples on the
# calibrated set and 1.2 % with the printed set's LQR (`ddtrack reproduce`).
SATURATED_SHARE = 0.05
_AT_LIMIT = 1e-6  # relative: |v| >= limit (1 - this) counts as saturated (fixed point lands a few LSB short)


def supply_limit(robot, u_max: float) -> float:
    """The largest voltage that reaches a motor: the driver's and the controller's limit [V]."""
    return np.minimum(robot.v_sat, u_max)


def reachable_speed(robot, u_max: float) -> float:
    """No-load steady-state wheel speed at the supply limit [rad/s]: with dI/dt = dw/dt = 0,
    km I = B w and V = kb w + Ra I give w = V km / (kb km + Ra B)."""
    return supply_limit(robot, u_max) * robot.km / (robot.kb * robot.km + robot.Ra * robot.B)


@dataclass(frozen=True)
class Verdict:
    verdict: str
    sat_share_r: float  # share of samples with the right wheel's voltage at the limit
    sat_share_l: float
    peak_ref: float  # max |wheel-speed reference| over the run [rad/s]
    reachable: float  # reachable_speed of the plant that ran [rad/s]

    def as_dict(self) -> dict:
        return {"verdict": self.verdict, "sat_share_r": self.sat_share_r, "sat_share_l": self.sat_share_l,
                "peak_wheel_ref": self.peak_ref, "reachable_speed": self.reachable}

    def text(self) -> str:
        """One line for a console: the verdict and the two figures it stands on."""
        return (f"{self.verdict} (saturated {100 * self.sat_share_r:.1f} % / {100 * self.sat_share_l:.1f} % of "
                f"samples R / L; peak wheel-speed reference {self.peak_ref:.4g} of {self.reachable:.4g} rad/s "
                f"reachable)")


def verdict(pose: np.ndarray, wheel: np.ndarray, wheel_ref: np.ndarray, volt: np.ndarray, limit: float,
            reachable: float) -> Verdict:
    """The verdict of one run from its record (k = 0..N-1): DIVERGED (`diverged`), else CANNOT FOLLOW
    (the wheel-speed reference goes beyond `reachable`), else SATURATED (a wheel's applied voltage
    at +-`limit` on more than SATURATED_SHARE of the samples), else OK."""
    at = np.abs(volt) >= limit * (1.0 - _AT_LIMIT)
    share = at.mean(axis=0) if len(volt) else np.zeros(2)
    peak = float(np.max(np.abs(wheel_ref))) if len(wheel_ref) else 0.0
    if not np.isfinite(peak):
        peak = float("inf")
    if diverged(pose, wheel, wheel_ref):
        v = DIVERGED
    elif peak > reachable:
        v = CANNOT_FOLLOW
    elif float(share.max()) > SATURATED_SHARE:
        v = SATURATED
    else:
        v = OK
    return Verdict(v, float(share[0]), float(share[1]), peak, float(reachable))
