"""Offline design of the project's own controllers (SPEC section 4, docs/beyond.md).

- LQI: the wheel-speed model of SPEC section 2 augmented with one integral state
  per wheel, s(k+1) = s(k) + Ts (w_d - w), and an LQR (`control.dlqr`) on it.
  The augmented model is checked for controllability first.
- Outer loop: the Kanayama gains as given, plus the linearised error dynamics
  the report shows; the external-fix correction gains as the steady-state
  Kalman gains (`control.dlqe`) of a random walk driven by the odometry noise
  and observed through the external fix.

Nothing here runs on the MCU.
"""
from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from ddtrack.codegen.config import BeyondConfig, Config, noise_sigma
from ddtrack.codegen.errors import DesignError
from ddtrack.codegen.design_lqg import EstimatorDesign, design_estimator, lqg_params
from ddtrack.codegen.lq import augment, check_weight, design_lqr
from ddtrack.firmware.params import (
    ESTIMATOR_EXTERNAL,
    ESTIMATOR_ODOMETRY,
    LqgParams,
    LqiParams,
    OuterParams,
)

N_AUG = 6  # [w_r, w_l, I_r, I_l, s_r, s_l]
ESTIMATOR_CODES = {"odometry": ESTIMATOR_ODOMETRY, "external": ESTIMATOR_EXTERNAL}


def check_augmented_controllable(aa: np.ndarray, ba: np.ndarray) -> None:
    n = aa.shape[0]
    rank = int(np.linalg.matrix_rank(control.ctrb(aa, ba)))
    if rank < n:
        raise DesignError(f"LQI: the model augmented with integral states is not controllable (rank {rank} < {n}); "
                          "the wheel-speed model has a zero at z = 1 or is itself uncontrollable")


def design_lqi(ad: np.ndarray, bd: np.ndarray, ts: float, q: np.ndarray, r: np.ndarray,
               names: tuple[str, str] = ("lqi_Q", "lqi_R")) -> np.ndarray:
    """K (m x (n+m)) of dU = -K [eps; sigma] minimising sum x'Qx + dU'R dU on the augmented model.

    Raises DesignError for bad weights, an augmented model that is not controllable (a plant
    zero at z = 1 makes the integral states unreachable), or no stabilising Riccati solution.
    """

    check_weight(names[0], q, strict=False, section="beyond")
    check_weight(names[1], r, strict=True, section="beyond")
    aa, ba = augment(ad, bd, ts)
    check_augmented_controllable(aa, ba)
    m = bd.shape[1]
    if q.shape != (bd.shape[0] + m, bd.shape[0] + m):
        raise DesignError(f"beyond.{names[0]} must be {bd.shape[0] + m}x{bd.shape[0] + m}, got {q.shape[0]}x{q.shape[1]}")
    if np.all(np.diag(q)[-m:] == 0.0):
        raise DesignError(f"beyond.{names[0]}: the integral states carry no weight; the LQI would be the LQR")
    try:
        k, _, _ = control.dlqr(aa, ba, q, r)
    except Exception as exc:  # python-control raises several types for a bad problem
        raise DesignError(f"LQI: discrete Riccati equation has no stabilising solution ({exc})") from None
    k = np.asarray(k)
    rho = max(abs(np.linalg.eigvals(aa - ba @ k)))
    if not rho < 1.0:
        raise DesignError(f"LQI closed loop is not stable (spectral radius {rho:.6f})")
    return k


def outer_error_matrix(b: BeyondConfig, v_d: float, omega_d: float) -> np.ndarray:
    """Kanayama error dynamics linearised at e = 0 for constant (v_d, omega_d): de/dt = A e."""
    return np.array([[-b.kx, omega_d, 0.0],
                     [-omega_d, 0.0, v_d],
                     [0.0, -v_d * b.ky, -b.kth]])


def random_walk_gain(q: float, r: float) -> float:
    """Steady-state Kalman gain of x(k+1) = x(k) + w, y = x + v (var w = q, var v = r)."""
    l, _, _ = control.dlqe(np.eye(1), np.eye(1), np.eye(1), np.array([[q]]), np.array([[r]]))
    return float(np.asarray(l)[0, 0])


@dataclass(frozen=True)
class OdometryNoise:
    """Random-walk rates of the odometry driven by the wheel-speed measurement noise, per period."""

    sigma_w: float  # wheel-speed noise [rad/s]
    q_s: float  # variance of the path increment [m^2]
    q_th: float  # variance of the heading increment [rad^2]


def odometry_noise(cfg: Config) -> OdometryNoise:
    robot, ts = cfg.robot, cfg.control.Ts
    sw = noise_sigma(cfg)
    # ds = (r Ts / 2)(w_r + w_l), dth = (r Ts / d)(w_r - w_l), independent noise on each wheel. The
    # trapezoid averages two samples, which leaves the long-run random-walk rate unchanged.
    return OdometryNoise(sigma_w=sw, q_s=2.0 * (0.5 * robot.r * ts * sw) ** 2,
                         q_th=2.0 * (robot.r * ts * sw / robot.d) ** 2)


@dataclass(frozen=True)
class BeyondDesign:
    lqi: LqiParams
    outer: OuterParams
    k_lqi: np.ndarray  # 2x6
    aa: np.ndarray  # augmented model
    ba: np.ndarray
    lqi_poles: np.ndarray
    odometry: OdometryNoise
    estimator: EstimatorDesign | None = None  # the LQG wheel estimator (design_lqg)
    lqg: LqgParams | None = None
    lqgi: LqgParams | None = None
    k_lqg: np.ndarray | None = None  # 2x4
    k_lqgi: np.ndarray | None = None  # 2x6

    def outer_poles(self, cfg: Config, v_d: float, omega_d: float) -> np.ndarray:
        return np.linalg.eigvals(outer_error_matrix(cfg.beyond, v_d, omega_d))


def design_beyond(cfg: Config, ad: np.ndarray, bd: np.ndarray) -> BeyondDesign:
    robot, ts, b = cfg.robot, cfg.control.Ts, cfg.beyond
    q = np.array(b.lqi_Q, dtype=float)
    r = np.array(b.lqi_R, dtype=float)
    k = design_lqi(ad, bd, ts, q, r)
    aa, ba = augment(ad, bd, ts)
    k_s = min(abs(k[0, 4]), abs(k[1, 5]))
    lqi = LqiParams(k=tuple(float(x) for x in k.reshape(-1)), i_per_w=robot.B / robot.km,
                    u_per_w=robot.kb + robot.Ra * robot.B / robot.km, ts=ts, u_max=cfg.control.u_max,
                    s_max=cfg.control.u_max / k_s)
    odo = odometry_noise(cfg)
    if odo.q_s > 0.0:
        l_xy = random_walk_gain(odo.q_s, b.ext_sigma_xy ** 2)
        l_th = random_walk_gain(odo.q_th, b.ext_sigma_theta ** 2)
    else:  # noise-free odometry: an external fix adds nothing but its own noise
        l_xy = l_th = 0.0
    outer = OuterParams(ts=ts, r=robot.r, d=robot.d, kx=b.kx, ky=b.ky, kth=b.kth, dv_max=b.dv_max,
                        domega_max=b.domega_max, dw_max=b.wheel_accel_max * ts, estimator=ESTIMATOR_CODES[b.estimator], l_xy=l_xy, l_th=l_th)
    # LQG: the wheel estimator and the two laws on it (design_lqg)
    est = design_estimator(robot, ts, b)
    k_g = design_lqr(ad, bd, np.array(b.lqg_Q, dtype=float), np.array(b.lqg_R, dtype=float),
                     names=("lqg_Q", "lqg_R"), section="beyond")
    k_gi = design_lqi(ad, bd, ts, np.array(b.lqgi_Q, dtype=float), np.array(b.lqgi_R, dtype=float),
                      names=("lqgi_Q", "lqgi_R"))
    u_max = cfg.control.u_max
    return BeyondDesign(lqi=lqi, outer=outer, k_lqi=k, aa=aa, ba=ba, lqi_poles=np.linalg.eigvals(aa - ba @ k),
                        odometry=odo, estimator=est, lqg=lqg_params(robot, ts, u_max, est, k_g, False),
                        lqgi=lqg_params(robot, ts, u_max, est, k_gi, True), k_lqg=k_g, k_lqgi=k_gi)


@dataclass(frozen=True)
class WheelLoopFacts:
    """One wheel's closed loop on the linear model, for the design report."""

    noise_effort_rate: float  # E[tau^2] from the measurement noise [N^2 m^2] = REM or LEM per second
    disturbance_gain: float  # |w error| per N m of load torque at 0.5 Hz (Test 2's left-wheel torque) [rad/s / N m]
    spectral_radius: float


def wheel_loop_facts(cfg: Config, k_w: float, k_i: float, k_s: float | None) -> WheelLoopFacts:
    """Per wheel: V = -k_w w_m - k_i I_m (+ k_s s, s(k+1) = s(k) - Ts w_m) around a zero reference.

    The wheels decouple (Q, R diagonal give a block-diagonal K), so one wheel tells the story.
    Measurement noise: white, the scenario's sigma on w and I.
    """
    import scipy.linalg

    r, ts = cfg.robot, cfg.control.Ts
    a = np.array([[-r.B / r.J, r.km / r.J], [-r.kb / r.La, -r.Ra / r.La]])
    b = np.array([[0.0, -1.0 / r.J], [1.0 / r.La, 0.0]])  # inputs V, tauL
    sysd = control.c2d(control.ss(a, b, np.eye(2), 0), ts, "zoh")
    ad, bv, be = np.asarray(sysd.A), np.asarray(sysd.B)[:, :1], np.asarray(sysd.B)[:, 1:]
    n = 3 if k_s is not None else 2
    acl = np.zeros((n, n))
    acl[:2, :2] = ad - bv @ np.array([[k_w, k_i]])
    bn = np.zeros((n, 2))
    bn[:2, :] = -bv @ np.array([[k_w, k_i]])
    if k_s is not None:
        acl[:2, 2:] = bv * k_s
        acl[2, 0] = -ts
        acl[2, 2] = 1.0
        bn[2, 0] = -ts
    sigma = noise_sigma(cfg)
    p = scipy.linalg.solve_discrete_lyapunov(acl, bn @ bn.T * sigma ** 2)
    bdist = np.zeros((n, 1))
    bdist[:2] = be
    cl = control.ss(acl, bdist, np.eye(n)[:1], 0, ts)
    gain = abs(complex(control.evalfr(cl, np.exp(1j * np.pi * ts))))
    return WheelLoopFacts(noise_effort_rate=float(r.km ** 2 * p[1, 1]), disturbance_gain=gain,
                          spectral_radius=float(max(abs(np.linalg.eigvals(acl)))))
