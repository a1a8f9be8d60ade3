"""ddtrack firmware: what would run on the MCU, and nothing else.

No plant, no CAN, no plotting, no design tooling is imported here. Every
controller is created once from frozen parameters and offers `reset()` and
`step(measurement, reference) -> Voltages`.
"""
from __future__ import annotations

from .flc import FlcController
from .lqi import LqiController
from .lqr import LqrController
from .params import FirmwareParams
from .pid import PidController
from .refgen import RefGen
from .signals import Measurement, Pose, Voltages, WheelRef

CONTROLLER_KINDS = ("lqr", "pid", "flc", "lqi")  # lqi: the project's own (SPEC section 4)
ARITHMETICS = ("float", "fixed")


def make_controller(kind: str, params: FirmwareParams, arith: str = "float"):
    """The wheel-speed controller `kind` ('lqr', 'pid', 'flc' or 'lqi') in `arith` ('float' or 'fixed')."""
    if arith not in ARITHMETICS:
        raise ValueError(f"arith = {arith!r}: must be one of {', '.join(ARITHMETICS)}")
    if arith == "fixed":
        raise NotImplementedError("fixed-point firmware is not built yet")
    if kind == "lqr":
        return LqrController(params.lqr)
    if kind == "pid":
        return PidController(params.pid)
    if kind == "flc":
        return FlcController(params.flc)
    if kind == "lqi":
        if params.lqi is None:
            raise ValueError("controller = 'lqi': these firmware parameters carry no LQI gains")
        return LqiController(params.lqi)
    raise ValueError(f"controller = {kind!r}: must be one of {', '.join(CONTROLLER_KINDS)}")


__all__ = ["ARITHMETICS", "CONTROLLER_KINDS", "FirmwareParams", "Measurement", "Pose", "RefGen", "Voltages", "WheelRef",
           "make_controller"]
