"""The one scenario definition (SPEC section 3): trajectory, test, start pose, noise.

A `Scenario` holds everything a run needs, sampled once: the desired poses
Z_d(k) for k = 0..N (N+1 rows, the reference generator reads k and k+1), the
load-torque function, the start pose and the seeded measurement noise.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import pi

import numpy as np
from ddtrack.codegen.config import TRAJECTORIES, Config, noise_sigma
from ddtrack.codegen.errors import ParamError
from ddtrack.hil.sim.plant import TorqueFn, torque_for_test

TRAJECTORY_NAMES = {"circle": "Circle", "s": "S-shape", "eight": "8-shape"}
N_NOISE_CHANNELS = 4  # w_r, w_l, I_r, I_l


def duration(cfg: Config, trajectory: str) -> float:
    sc = cfg.scenario
    return {"circle": sc.circle_period, "s": sc.s_duration, "eight": sc.figure8_period}[trajectory]


def path_xy(cfg: Config, trajectory: str, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Desired x, y and their time derivatives at times t."""
    sc = cfg.scenario
    if trajectory == "circle":
        rad, w = sc.circle_diameter / 2.0, 2.0 * pi / sc.circle_period
        return (rad * np.cos(w * t), rad * np.sin(w * t), -rad * w * np.sin(w * t), rad * w * np.cos(w * t))
    if trajectory == "s":
        # SPEC: the logistic S; the printed 1/e^(-3X) diverges.
        xx = t - sc.s_duration / 2.0
        from scipy.special import expit  # 1 / (1 + e^(-3X)) without overflow far from the middle

        yy = expit(3.0 * xx)
        return xx, yy, np.ones_like(t), 3.0 * yy * (1.0 - yy)
    if trajectory == "eight":
        # SPEC: X = 1.4 + 0.7 sin(pi t/15), Y = 0.6 + 0.7 sin(2 pi t/15); figure8_period is X's period.
        w = 2.0 * pi / sc.figure8_period
        return (1.4 + 0.7 * np.sin(w * t), 0.6 + 0.7 * np.sin(2.0 * w * t),
                0.7 * w * np.cos(w * t), 1.4 * w * np.cos(2.0 * w * t))
    raise ParamError("trajectory", trajectory, f"must be one of {', '.join(TRAJECTORIES)}")


def desired_poses(cfg: Config, trajectory: str, t: np.ndarray) -> np.ndarray:
    """(len(t), 3) array of x_d, y_d, theta_d (tangent heading, unwrapped)."""
    x, y, dx, dy = path_xy(cfg, trajectory, t)
    return np.column_stack([x, y, np.unwrap(np.arctan2(dy, dx))])


@dataclass(frozen=True)
class Scenario:
    trajectory: str
    test: int
    ts: float
    n_steps: int
    zd: np.ndarray  # (n_steps + 1, 3)
    start: tuple[float, float, float]
    noise: np.ndarray  # (n_steps, 4): additive noise on w_r, w_l, I_r, I_l
    substeps: int
    load: TorqueFn
    # (n_steps, 3): additive noise of the external pose fix on x, y, theta (outer loop's 'external' option)
    pose_noise: np.ndarray | None = None

    @property
    def name(self) -> str:
        return f"{TRAJECTORY_NAMES[self.trajectory]} / Test {self.test}"

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.n_steps) * self.ts




def start_pose(spec: str | tuple[float, float, float], zd0: np.ndarray) -> tuple[float, float, float]:
    if spec == "path":
        return float(zd0[0]), float(zd0[1]), float(zd0[2])
    if spec == "origin":
        return 0.0, 0.0, 0.0
    return tuple(float(v) for v in spec)  # type: ignore[return-value]


def build(cfg: Config, trajectory: str, test: int, *, start: str | tuple[float, float, float] | None = None,
          seed: int | None = None) -> Scenario:
    if trajectory not in TRAJECTORIES:
        raise ParamError("trajectory", trajectory, f"must be one of {', '.join(TRAJECTORIES)}")
    if test not in (1, 2):
        raise ParamError("test", test, "must be 1 or 2")
    ts = cfg.control.Ts
    n = int(round(duration(cfg, trajectory) / ts))
    zd = desired_poses(cfg, trajectory, np.arange(n + 1) * ts)
    sc = cfg.scenario
    sigma = noise_sigma(cfg)
    base = sc.noise_seed if seed is None else seed
    # One noise stream per (trajectory, test): every controller sees the same noise.
    rng = np.random.default_rng(np.random.SeedSequence([base, TRAJECTORIES.index(trajectory), test]))
    noise = sigma * rng.standard_normal((n, N_NOISE_CHANNELS))
    # The external fix's noise: its own stream, so the wheel and current noise above stay as they were.
    b = cfg.beyond
    rng_pose = np.random.default_rng(np.random.SeedSequence([base, TRAJECTORIES.index(trajectory), test, 1]))
    pose_noise = rng_pose.standard_normal((n, 3)) * np.array([b.ext_sigma_xy, b.ext_sigma_xy, b.ext_sigma_theta])
    return Scenario(trajectory=trajectory, test=test, ts=ts, n_steps=n, zd=zd,
                    start=start_pose(sc.start if start is None else start, zd[0]),
                    noise=noise, substeps=sc.substeps, load=torque_for_test(test), pose_noise=pose_noise)
