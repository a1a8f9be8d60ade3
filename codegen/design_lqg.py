"""Offline design of the LQG wheel-speed controllers (`lqg`, `lqgi`; docs/beyond.md section 8).

Per wheel, the motor of SPEC section 1 with the load torque as a third state, a random walk:

    J dw/dt = km I - B w - tauL,   La dI/dt = V - kb w - Ra I,   dtauL/dt = 0 (+ noise)

discretised by exact ZOH (`control.c2d`), observed through y = [w, I] with the measurement noise
of the parameter file. `control.dlqe` gives the steady-state (a priori) covariance P; the
firmware runs the predict-correct filter with the correction gain M = P C' (C P C' + R)^-1,
written as one affine map x(k) = F x(k-1) + g u(k-1) + M y(k), F = (I - M C) A, g = (I - M C) b.
The design refuses an unobservable model, bad covariances, a Riccati solution that fails its
check against scipy, and an estimator that is not stable (spectral radius of F >= 1). The law's
gains are `dlqr` (lqg, on the SPEC's 4-state model) and the LQI's (lqgi, augmented model), with
their own weights, so that by the separation principle the closed loop's poles are the
regulator's and the estimator's.

Nothing here runs on the MCU.
"""
from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg
from ddtrack.codegen.config import BeyondConfig, RobotConfig
from ddtrack.codegen.errors import DesignError
from ddtrack.codegen.lq import check_weight
from ddtrack.firmware.params import LqgParams, WheelEstimatorParams

N_EST = 3  # [w, I, tauL] per wheel


def wheel_model(robot: RobotConfig, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One wheel with the load torque as a state: (A 3x3, b 3x1, C 2x3), discrete (ZOH), input V."""
    J, Bf, Ra, La, km, kb = robot.J, robot.B, robot.Ra, robot.La, robot.km, robot.kb
    a = np.array([[-Bf / J, km / J, -1.0 / J], [-kb / La, -Ra / La, 0.0], [0.0, 0.0, 0.0]])
    b = np.array([[0.0], [1.0 / La], [0.0]])
    c = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    sysd = control.c2d(control.ss(a, b, c, np.zeros((2, 1))), ts, "zoh")
    return np.asarray(sysd.A), np.asarray(sysd.B), c


@dataclass(frozen=True)
class EstimatorDesign:
    """The wheel estimator and the facts the report shows."""

    ad: np.ndarray  # 3x3
    bd: np.ndarray  # 3x1
    c: np.ndarray  # 2x3
    qn: np.ndarray  # process-noise covariance (3x3)
    rn: np.ndarray  # measurement-noise covariance (2x2)
    p_prior: np.ndarray  # a priori steady-state covariance
    p_post: np.ndarray  # a posteriori (after the correction)
    m: np.ndarray  # correction gain, 3x2
    f: np.ndarray  # (I - M C) A
    g: np.ndarray  # (I - M C) b, 3x1
    poles: np.ndarray  # eigenvalues of F
    obsv_rank: int

    @property
    def rho(self) -> float:
        return float(max(abs(self.poles)))

    def params(self) -> WheelEstimatorParams:
        return WheelEstimatorParams(f=tuple(float(x) for x in self.f.reshape(-1)),
                                    g=tuple(float(x) for x in self.g.reshape(-1)),
                                    m=tuple(float(x) for x in self.m.reshape(-1)))


def design_estimator(robot: RobotConfig, ts: float, b: BeyondConfig) -> EstimatorDesign:
    ad, bd, c = wheel_model(robot, ts)
    qn = np.diag([b.kf_q_w ** 2, b.kf_q_i ** 2, b.kf_q_tau ** 2])
    rn = np.diag([b.kf_sigma_w ** 2, b.kf_sigma_i ** 2])
    check_weight("kf_q_w, kf_q_i, kf_q_tau (process noise)", qn, strict=False, section="beyond")
    check_weight("kf_sigma_w, kf_sigma_i (measurement noise)", rn, strict=True, section="beyond")
    rank = int(np.linalg.matrix_rank(control.obsv(ad, c)))
    if rank < N_EST:
        raise DesignError(f"LQG estimator: the wheel model with the load torque is not observable from the "
                          f"measured speed and current (rank {rank} < {N_EST}); check robot.km and robot.J")
    if b.kf_q_tau == 0.0:
        raise DesignError("beyond.kf_q_tau = 0.0: the load torque would be a constant the filter never updates "
                          "(an estimator pole at z = 1); give its random walk a step > 0")
    try:
        _, p, _ = control.dlqe(ad, np.eye(N_EST), c, qn, rn)
    except Exception as exc:  # python-control raises several types for a bad problem
        raise DesignError(f"LQG estimator: the filter Riccati equation has no stabilising solution ({exc})") from None
    p = np.asarray(p)
    p_ref = scipy.linalg.solve_discrete_are(ad.T, c.T, qn, rn)
    scale = max(1.0, float(np.abs(p).max()))
    if not np.allclose(p, p_ref, rtol=1e-8, atol=1e-10 * scale):
        raise DesignError("LQG estimator: the Riccati solution failed its check against scipy")
    m = p @ c.T @ np.linalg.inv(c @ p @ c.T + rn)
    imc = np.eye(N_EST) - m @ c
    f = imc @ ad
    g = imc @ bd
    poles = np.linalg.eigvals(f)
    rho = float(max(abs(poles)))
    if not rho < 1.0:
        raise DesignError(f"LQG estimator is not stable (spectral radius of (I - M C) A = {rho:.6f})")
    return EstimatorDesign(ad=ad, bd=bd, c=c, qn=qn, rn=rn, p_prior=p, p_post=imc @ p, m=m, f=f, g=g, poles=poles,
                           obsv_rank=rank)


def lqg_params(robot: RobotConfig, ts: float, u_max: float, est: EstimatorDesign, k: np.ndarray,
               integral: bool) -> LqgParams:
    s_max = 0.0
    if integral:
        k_s = min(abs(k[0, 4]), abs(k[1, 5]))
        if not k_s > 0.0:
            raise DesignError("beyond.lqgi_Q: the integral states get no gain")
        s_max = u_max / k_s
    return LqgParams(est=est.params(), k=tuple(float(x) for x in k.reshape(-1)), i_per_w=robot.B / robot.km,
                     u_per_w=robot.kb + robot.Ra * robot.B / robot.km, i_per_tau=1.0 / robot.km,
                     u_per_tau=robot.Ra / robot.km, integral=integral, ts=ts, u_max=u_max, s_max=s_max)
