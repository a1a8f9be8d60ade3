"""Preallocated signal records passed to and returned by `step()`.

One instance of each is created with the controller; `step()` only assigns
fields, mirroring the caller-owned structs of the C firmware.
"""
from __future__ import annotations

STATUS_OK = 0
STATUS_SATURATED = 1  # at least one output was clamped this step
STATUS_FAULT = 2  # safe state: outputs forced to zero


def _repr(obj) -> str:
    """`Name(field=value, ...)` over the record's slots: a repr a user can read and paste back."""
    return f"{type(obj).__name__}({', '.join(f'{n}={getattr(obj, n)!r}' for n in obj.__slots__)})"


class Measurement:
    """Measured wheel speeds [rad/s] and motor currents [A]; optionally an external pose fix.

    `has_pose` says whether x [m], y [m], theta [rad, wrapped] hold a fix this
    period (external localization); only the outer loop's 'external' estimator reads them.
    """

    __slots__ = ("w_r", "w_l", "i_r", "i_l", "x", "y", "theta", "has_pose")
    __repr__ = _repr

    def __init__(self, *, w_r: float = 0.0, w_l: float = 0.0, i_r: float = 0.0, i_l: float = 0.0,
                 x: float = 0.0, y: float = 0.0, theta: float = 0.0, has_pose: bool = False) -> None:
        self.w_r = w_r
        self.w_l = w_l
        self.i_r = i_r
        self.i_l = i_l
        self.x = x
        self.y = y
        self.theta = theta
        self.has_pose = has_pose


class WheelRef:
    """Desired wheel speeds [rad/s]."""

    __slots__ = ("w_r", "w_l")
    __repr__ = _repr

    def __init__(self, *, w_r: float = 0.0, w_l: float = 0.0) -> None:
        self.w_r = w_r
        self.w_l = w_l


class Pose:
    """Planar pose [m, m, rad]."""

    __slots__ = ("x", "y", "theta")
    __repr__ = _repr

    def __init__(self, x: float = 0.0, y: float = 0.0, theta: float = 0.0) -> None:
        self.x = x
        self.y = y
        self.theta = theta

    def set(self, x: float, y: float, theta: float) -> None:
        self.x = x
        self.y = y
        self.theta = theta


class Voltages:
    """Motor voltage command [V] and the step's status (STATUS_OK, STATUS_SATURATED, STATUS_FAULT)."""

    __slots__ = ("v_r", "v_l", "status")
    __repr__ = _repr

    def __init__(self, *, v_r: float = 0.0, v_l: float = 0.0, status: int = STATUS_OK) -> None:
        self.v_r = v_r
        self.v_l = v_l
        self.status = status


# Integer records of the fixed-point firmware (the C structs of the fixed build). Units are the
# Q formats of `params.FixedParams`: speeds in speed_frac, currents in current_frac, volts in
# volt_frac, positions in pos_frac, angles as 32-bit binary angles (2**32 = 2 pi).

class MeasurementQ:
    __slots__ = ("w_r", "w_l", "i_r", "i_l")
    __repr__ = _repr

    def __init__(self) -> None:
        self.w_r = 0
        self.w_l = 0
        self.i_r = 0
        self.i_l = 0


class WheelRefQ:
    __slots__ = ("w_r", "w_l")
    __repr__ = _repr

    def __init__(self) -> None:
        self.w_r = 0
        self.w_l = 0


class PoseQ:
    __slots__ = ("x", "y", "theta")
    __repr__ = _repr

    def __init__(self, x: int = 0, y: int = 0, theta: int = 0) -> None:
        self.x = x  # int64, pos_frac
        self.y = y
        self.theta = theta  # binary angle, 0 .. 2**32 - 1


class VoltagesQ:
    __slots__ = ("v_r", "v_l", "status")
    __repr__ = _repr

    def __init__(self) -> None:
        self.v_r = 0
        self.v_l = 0
        self.status = STATUS_OK
