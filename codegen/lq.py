"""LQ building blocks shared by the designs (design.py, design_beyond.py) and the scaling (scaling.py)."""
from __future__ import annotations

import control
import numpy as np
import scipy.linalg
from ddtrack.codegen.errors import DesignError


def check_weight(name: str, m: np.ndarray, strict: bool, section: str = "lqr") -> None:
    """Refuse a weight matrix that is not finite, symmetric and PSD (PD if `strict`), naming `section.name`."""
    if not np.all(np.isfinite(m)):
        raise DesignError(f"{section}.{name} has non-finite entries")
    if not np.allclose(m, m.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(m).max())):
        raise DesignError(f"{section}.{name} = {m.tolist()} is not symmetric")
    eig = np.linalg.eigvalsh(m)
    lo = eig.min()
    if strict and not lo > 0.0:
        raise DesignError(f"{section}.{name} is not positive definite (smallest eigenvalue {lo:.6g})")
    if not strict and lo < -1e-12 * max(1.0, np.abs(eig).max()):
        raise DesignError(f"{section}.{name} is not positive semidefinite (smallest eigenvalue {lo:.6g})")


def augment(ad: np.ndarray, bd: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Error model with integral states, in the firmware's coordinates.

    With eps = X - X_d (constant reference) and sigma = -s:
    [eps; sigma](k+1) = [[Ad, 0], [Ts C, I]] [eps; sigma](k) + [Bd; 0] dU,
    C = [I2, 0] picks the wheel speeds. dU = -K [eps; sigma] = K [X_d - X; s],
    which is the firmware's law with the same K.
    """
    n, m = bd.shape
    c = np.hstack([np.eye(m), np.zeros((m, n - m))])
    aa = np.block([[ad, np.zeros((n, m))], [ts * c, np.eye(m)]])
    ba = np.vstack([bd, np.zeros((m, m))])
    return aa, ba


def check_controllable(ad: np.ndarray, bd: np.ndarray) -> None:
    n = ad.shape[0]
    ctrb = control.ctrb(ad, bd)
    rank = np.linalg.matrix_rank(ctrb)
    if rank < n:
        raise DesignError(f"discrete model is not controllable: rank [Bd, Ad Bd, ...] = {rank} < {n}; "
                          "no LQR gain exists for it")


def design_lqr(ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: np.ndarray, names: tuple[str, str] = ("Q", "R"),
               section: str = "lqr") -> np.ndarray:
    """K of U = -K X minimising sum X'QX + U'RU; cross-checked against scipy's DARE."""
    check_weight(names[0], q, strict=False, section=section)
    check_weight(names[1], r, strict=True, section=section)
    check_controllable(ad, bd)
    try:
        k, p, _ = control.dlqr(ad, bd, q, r)
    except Exception as exc:  # python-control raises several types for a bad problem
        raise DesignError(f"discrete Riccati equation has no stabilising solution ({exc})") from None
    k = np.asarray(k)
    p_ref = scipy.linalg.solve_discrete_are(ad, bd, q, r)
    resid = ad.T @ p @ ad - p + q - ad.T @ p @ bd @ np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
    scale = max(1.0, np.abs(p).max())
    if np.abs(resid).max() > 1e-8 * scale or not np.allclose(p, p_ref, rtol=1e-8, atol=1e-10 * scale):
        raise DesignError("Riccati solution failed its residual check against scipy")
    rho = max(abs(np.linalg.eigvals(ad - bd @ k)))
    if not rho < 1.0:
        raise DesignError(f"LQR closed loop is not stable (spectral radius {rho:.6f})")
    return k
