"""The paper's published results (Tables III and IV), as SPEC section 3 lists them."""
from __future__ import annotations

# (test, trajectory) -> controller -> (EM, REM, LEM); None where the source lost the value.
PAPER = {
    (1, "circle"): {"lqr": (0.953, 1.33, 0.92), "pid": (0.5134, 0.58, 0.40), "flc": (0.6684, 1.03, 0.83)},
    (2, "circle"): {"lqr": (0.898, 1.41, 1.00), "pid": (1.375, 0.66, 0.48), "flc": (0.6647, 1.14, None)},
    (1, "s"): {"lqr": (13.91, 0.31, 0.31), "pid": (13.90, 0.13, 0.13), "flc": (14.01, 0.77, 0.74)},
    (2, "s"): {"lqr": (13.79, 0.32, 0.51), "pid": (13.93, 0.14, 0.32), "flc": (14.66, 0.74, None)},
    (1, "eight"): {"lqr": (80.63, 0.34, 0.34), "pid": (83.27, 0.03, 0.03), "flc": (82.33, 1.21, 1.16)},
    (2, "eight"): {"lqr": (80.88, 0.35, 0.92), "pid": (83.31, 0.05, 0.66), "flc": (84.97, 1.17, None)},
}

CONTROLLER_NAMES = {"lqr": "Discrete optimal (LQR)", "pid": "Discrete PID", "flc": "Fuzzy (FLC)"}
