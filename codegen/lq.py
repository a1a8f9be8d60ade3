"""LQ building blocks shared by the designs (design.py, design_beyond.py) and the scaling (scaling.py)."""
from __future__ import annotations

import numpy as np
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
