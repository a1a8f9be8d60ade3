"""ddtrack firmware: what would run on the MCU, and nothing else.

No plant, no CAN, no plotting, no design tooling is imported here. Every
controller is created once from frozen parameters and offers `reset()` and
`step(measurement, reference) -> Voltages`.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

# The controllers load on first use (PEP 562): `ddtrack --help` and the CLI's name lists need only the names.
_LAZY = {
    "FlcController": ".flc", "FLC_PATHS": ".flc_fixed", "FlcControllerQ": ".flc_fixed", "LqiController": ".lqi",
    "LqgController": ".lqg", "LqgControllerQ": ".lqg_fixed", "LqiControllerQ": ".lqi_fixed",
    "LqrControllerQ": ".lqr_fixed", "PidControllerQ": ".pid_fixed", "RefGenQ": ".refgen_fixed",
    "LqrController": ".lqr", "FirmwareParams": ".params", "PidController": ".pid", "RefGen": ".refgen",
}
if TYPE_CHECKING:
    from .flc import FlcController
    from .flc_fixed import FLC_PATHS, FlcControllerQ
    from .lqg import LqgController
    from .lqg_fixed import LqgControllerQ
    from .lqi import LqiController
    from .lqi_fixed import LqiControllerQ
    from .lqr import LqrController
    from .lqr_fixed import LqrControllerQ
    from .params import FirmwareParams
    from .pid import PidController
    from .pid_fixed import PidControllerQ
    from .refgen import RefGen
    from .refgen_fixed import RefGenQ


def _load_all() -> None:
    for name in _LAZY:
        __getattr__(name)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


from .signals import Measurement, Pose, Voltages, WheelRef

CONTROLLER_KINDS = ("lqr", "pid", "flc", "lqi", "lqg", "lqgi")  # lqi, lqg, lqgi: the project's own (SPEC section 4)
ARITHMETICS = ("float", "fixed")


def _fixed(params: FirmwareParams):
    if params.fixed is None:
        raise ValueError("arith = 'fixed': these parameters carry no fixed-point scaling "
                         "(build them with codegen.design.design)")
    return params.fixed


def make_controller(kind: str, params: FirmwareParams, arith: str = "float", flc_path: str = "exact"):
    """The wheel-speed controller `kind` (one of CONTROLLER_KINDS) in `arith` ('float' or 'fixed').

    `flc_path` picks the fixed FLC's evaluation: 'exact' (Mamdani inference and
    centroid) or 'lut' (the control-surface table, bilinear); the float FLC is
    always exact. Every controller has `reset()` and `step(meas, ref) -> Voltages`;
    the fixed ones also `step_q(MeasurementQ, WheelRefQ) -> VoltagesQ`.
    """
    _load_all()
    if arith not in ARITHMETICS:
        raise ValueError(f"arith = {arith!r}: must be one of {', '.join(ARITHMETICS)}")
    if flc_path not in FLC_PATHS:
        raise ValueError(f"flc_path = {flc_path!r}: must be one of {', '.join(FLC_PATHS)}")
    if arith == "fixed":
        if kind not in CONTROLLER_KINDS:
            raise ValueError(f"controller = {kind!r}: must be one of {', '.join(CONTROLLER_KINDS)}")
        fx = _fixed(params)
        if kind == "lqi":
            if fx.lqi is None:
                raise ValueError("controller = 'lqi': these fixed-point parameters carry no LQI scaling")
            return LqiControllerQ(fx.lqi)
        if kind in ("lqg", "lqgi"):
            pq = fx.lqg if kind == "lqg" else fx.lqgi
            if pq is None:
                raise ValueError(f"controller = {kind!r}: these fixed-point parameters carry no LQG scaling")
            return LqgControllerQ(pq)
        if kind == "lqr":
            return LqrControllerQ(fx.lqr)
        if kind == "pid":
            return PidControllerQ(fx.pid)
        return FlcControllerQ(fx.flc, flc_path)
    if flc_path != "exact":
        raise ValueError(f"flc_path = {flc_path!r}: the LUT is the fixed-point fast path (arith='fixed')")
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
    if kind in ("lqg", "lqgi"):
        p = params.lqg if kind == "lqg" else params.lqgi
        if p is None:
            raise ValueError(f"controller = {kind!r}: these firmware parameters carry no LQG design")
        return LqgController(p)
    raise ValueError(f"controller = {kind!r}: must be one of {', '.join(CONTROLLER_KINDS)}")


def make_refgen(params: FirmwareParams, arith: str = "float"):
    """The wheel-speed reference generator in `arith`: `step(zd_now, zd_next) -> WheelRef`."""
    _load_all()
    if arith not in ARITHMETICS:
        raise ValueError(f"arith = {arith!r}: must be one of {', '.join(ARITHMETICS)}")
    if arith == "fixed":
        return RefGenQ(_fixed(params).refgen)
    return RefGen(params.refgen)


__all__ = ["ARITHMETICS", "CONTROLLER_KINDS", "FLC_PATHS", "FirmwareParams", "Measurement", "Pose", "RefGen", "Voltages", "WheelRef",
           "make_controller", "make_refgen"]
