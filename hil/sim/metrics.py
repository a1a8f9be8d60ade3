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
